"""Calibration of the segmentation method's weight against a reference height: chosen on one rendered field,
it must also help on another (held out), on our grid and through a registered PRIMOS-like reference; CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps import cli
from napari_skinps.interreflection.correction import InterreflectionError, correct_interreflection, gradients_from_reconstruction
from napari_skinps.interreflection.weight_calibration import calibrate_weight, read_calibrated_params, register_reference
from napari_skinps.io.native import write_height_tiff
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.validation.reference import simulate_reference
from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

PS = 0.065
RGB = ("red", "green", "blue")


def _field(seed, size=256):
    s = SkinSampleSettings(shape=(size, size), pixel_size_mm=PS, seed=seed, channels=RGB)
    return skin_surface_for(s), reconstruct(render_skin_sample(s), channels=RGB, integrator="dct")


@pytest.fixture(scope="module")
def fields():
    return {seed: _field(seed) for seed in (0, 1, 3)}


def _depth_error_um(h, surf):
    """Mean absolute wrinkle depth error of the evidence script (docs/interreflection-evidence.md)."""
    cmp = compare_wrinkle_depths(h, surf.height_mm, surf.wrinkle_labels, pixel_size_mm=PS,
                                 n_wrinkles=surf.n_wrinkles)
    return 1e3 * cmp.mean_abs_error_mm


def test_weight_chosen_on_one_field_helps_on_held_out_fields(fields):
    surf, rec = fields[0]
    g, mask, ps = gradients_from_reconstruction(rec)
    cal = calibrate_weight(g, surf.height_mm, pixel_size_mm=ps, mask=mask)
    # measured at 256², seed 0, with the subsurface default derived from Jensen et al. 2001 (issue 13): w = 1.0;
    # wrinkle RMS error 34.5 µm (w = ½: 39.7 µm, red alone: 45.0 µm); 12.1 / 22.4 / 36.7 µm with the former one
    assert 0.6 <= cal.weight <= 1.0
    assert cal.rms_at(cal.weight) < 0.92 * cal.rms_at(0.5) < 0.92 * cal.rms_at(0.0)
    assert cal.weights[0] == 0 and cal.weights[-1] == 1 and len(cal.rms_mm) == 21 and cal.n_pixels > 500
    for seed in (1, 3):  # held out, each with its own automatic segmentation
        surf2, rec2 = fields[seed]
        g2, mask2, _ = gradients_from_reconstruction(rec2)
        run = lambda w: correct_interreflection(g2, method="segmentation", pixel_size_mm=ps,  # noqa: E731
                                                mask=mask2, params={"weight": w}).height_mm
        tuned, half = _depth_error_um(run(cal.weight), surf2), _depth_error_um(run(0.5), surf2)
        # measured: seed 1 51.8 µm (w = ½: 62.1, green 57.8, blue 43.4); seed 3 64.4 µm (w = ½: 78.7, green 75.3,
        # blue 55.0): better than green, not than blue — the method moves red toward green/blue, never past them
        assert tuned < 0.9 * half
        assert tuned < 0.95 * _depth_error_um(rec2["green"].height, surf2)


def test_registered_reference_on_its_own_grid_gives_the_same_weight(fields):
    surf, rec = fields[0]
    g, mask, ps = gradients_from_reconstruction(rec)
    same_grid = calibrate_weight(g, surf.height_mm, pixel_size_mm=ps, mask=mask).weight
    rps = 0.05
    ref, _ = simulate_reference(surf.height_mm, pixel_size_mm=ps, reference_pixel_size_mm=rps, shape=(190, 190),
                                rotation_deg=4.0, origin_mm=(2.0, -2.5), tilt=(0.01, -0.02), piston_mm=0.3,
                                noise_mm=0.002)
    resample, reg = register_reference(rec["red"].height, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps)
    assert reg.converged and abs(reg.rotation_deg - 4.0) < 0.3
    cal = calibrate_weight(g, ref, pixel_size_mm=ps, mask=mask, resample=resample)
    assert abs(cal.weight - same_grid) <= 0.1 and cal.rms_at(cal.weight) < cal.rms_at(0.5)


def test_bad_input(fields):
    surf, rec = fields[0]
    g, mask, ps = gradients_from_reconstruction(rec)
    with pytest.raises(InterreflectionError, match="weights must be"):
        calibrate_weight(g, surf.height_mm, pixel_size_mm=ps, weights=[0.5, 1.5])
    with pytest.raises(InterreflectionError, match="pass resample="):
        calibrate_weight(g, surf.height_mm[:100], pixel_size_mm=ps)
    ref = surf.height_mm.copy()
    ref[:, :] = np.nan
    ref[:12, :12] = surf.height_mm[:12, :12]        # valid only in a corner without wrinkles
    with pytest.raises(InterreflectionError, match="no corrected"):
        calibrate_weight(g, ref, pixel_size_mm=ps, labels=np.pad(np.ones((20, 20), int), ((100, 136), (100, 136))))
    with pytest.raises(InterreflectionError, match="red.*green.*blue|missing"):
        calibrate_weight({"red": g["red"]}, surf.height_mm, pixel_size_mm=ps)


def test_bad_references(fields):
    surf, rec = fields[0]
    g, mask, ps = gradients_from_reconstruction(rec)
    with pytest.raises(InterreflectionError, match="finite heights"):
        calibrate_weight(g, np.full_like(surf.height_mm, np.nan), pixel_size_mm=ps)
    with pytest.raises(InterreflectionError, match="flat"):
        calibrate_weight(g, np.zeros_like(surf.height_mm), pixel_size_mm=ps)
    with pytest.raises(InterreflectionError, match="params for 'segmentation'.*foo"):
        calibrate_weight(g, surf.height_mm, pixel_size_mm=ps, params={"foo": 1})


def test_read_calibrated_params_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="correction.json"):
        read_calibrated_params(tmp_path)
    (tmp_path / "correction.json").write_text(json.dumps({"method": "gradient_spread"}))
    with pytest.raises(ValueError, match="not a segmentation correction"):
        read_calibrated_params(tmp_path)
    seg = {"weight": 2, "mask_growth": 1.0, "segmentation_method": "watershed", "segmentation_params": None}
    (tmp_path / "correction.json").write_text(json.dumps({"segmentation": seg}))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        read_calibrated_params(tmp_path)


def test_cli_calibrate_then_reuse_the_weight(fields, tmp_path):
    surf, rec = fields[0]
    src = write_reconstruction(rec, tmp_path / "recon")
    ref = tmp_path / "primos.tif"
    primos, _ = simulate_reference(surf.height_mm, pixel_size_mm=PS, reference_pixel_size_mm=0.05, shape=(190, 190),
                                   rotation_deg=-3.0, origin_mm=(2.0, -2.0), piston_mm=0.1, noise_mm=0.002)
    write_height_tiff(ref, primos.astype(np.float32), pixel_size_mm=0.05, unit="mm")
    out = tmp_path / "cal"
    assert cli.main(["correct", str(src), "--method", "segmentation", "--calibrate", str(ref), "-o", str(out)]) == 0
    record = json.loads((out / "correction.json").read_text())
    w = record["segmentation"]["weight"]
    assert record["calibration"]["weight"] == w and 0.6 <= w <= 1.0
    lines = (out / "weight_calibration.csv").read_text().splitlines()
    assert lines[0] == "weight,rms_wrinkle_error_um" and len(lines) == 22
    # the weight of the calibration run is reused for another subject
    other = write_reconstruction(fields[1][1], tmp_path / "recon2")
    out2 = tmp_path / "subject2"
    assert cli.main(["correct", str(other), "--method", "segmentation", "--weight-from", str(out), "-o",
                     str(out2)]) == 0
    rec2 = json.loads((out2 / "correction.json").read_text())
    assert rec2["segmentation"]["weight"] == w and rec2["weight_from"] == out.name
    assert rec2["diagnostics"]["slope_ratio"]["green"] > 1
    assert record["calibration"]["registration"]["converged"] is True       # the registration is recorded
    # the weight goes with the mask growth it was chosen for: a contradicting --param is refused
    assert cli.main(["correct", str(other), "--method", "segmentation", "--weight-from", str(out), "--param",
                     "mask_growth=0", "-o", str(tmp_path / "contradiction")]) == 1
    assert not (tmp_path / "contradiction").exists()
    grown0 = tmp_path / "cal_g0"
    assert cli.main(["correct", str(src), "--method", "segmentation", "--calibrate", str(ref), "--param",
                     "mask_growth=0", "-o", str(grown0)]) == 0
    out3 = tmp_path / "subject2_g0"
    assert cli.main(["correct", str(other), "--method", "segmentation", "--weight-from", str(grown0), "-o",
                     str(out3)]) == 0
    seg3 = json.loads((out3 / "correction.json").read_text())["segmentation"]
    assert seg3["mask_growth"] == 0 and seg3["weight"] == json.loads(
        (grown0 / "correction.json").read_text())["segmentation"]["weight"]


def test_cli_calibrate_refuses_other_methods_and_conflicts(fields, tmp_path, capsys):
    src = write_reconstruction(fields[0][1], tmp_path / "recon")
    ref = tmp_path / "ref.tif"
    write_height_tiff(ref, fields[0][0].height_mm.astype(np.float32), pixel_size_mm=PS, unit="mm")
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--calibrate", str(ref), "-o",
                     str(tmp_path / "a")]) != 0
    assert "--method segmentation" in capsys.readouterr().err
    assert cli.main(["correct", str(src), "--method", "segmentation", "--calibrate", str(ref), "--param",
                     "weight=0.3", "-o", str(tmp_path / "b")]) != 0
    assert "conflicts" in capsys.readouterr().err
    assert cli.main(["correct", str(src), "--method", "segmentation", "--reference-pixel-size", "0.1", "-o",
                     str(tmp_path / "c")]) != 0
    assert "add --calibrate" in capsys.readouterr().err
    # --register: a same-shape reference is registered instead of being taken as on our grid
    e = tmp_path / "e"
    assert cli.main(["correct", str(src), "--method", "segmentation", "--calibrate", str(ref), "--register",
                     "-o", str(e)]) == 0
    assert "reference registered" in capsys.readouterr().err
    assert json.loads((e / "correction.json").read_text())["calibration"]["registration"]["converged"] is True
    assert cli.main(["correct", str(src), "--method", "segmentation", "--calibrate", str(ref), "--param", "foo=1",
                     "-o", str(tmp_path / "d")]) != 0
    assert "params for 'segmentation'" in capsys.readouterr().err
    assert not any((tmp_path / x).exists() for x in "abcd")
