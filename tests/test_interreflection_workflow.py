"""The Qt-free orchestration of the interreflection stage (interreflection.workflow): what `skinps correct` and the
dock both call."""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.interreflection.correction import InterreflectionError
from napari_skinps.interreflection.workflow import (CorrectionSettings, WeightReference, check_correction_output,
                                               run_correction, write_correction)
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

PS = 0.065
RGB = ("red", "green", "blue")


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    s = SkinSampleSettings(shape=(128, 128), pixel_size_mm=PS, seed=2, channels=RGB)
    rec = reconstruct(render_skin_sample(s), channels=RGB, integrator="dct")
    return skin_surface_for(s), rec, write_reconstruction(rec, tmp_path_factory.mktemp("r") / "recon")


def _no_nan_tokens(text):
    def refuse(token):
        raise AssertionError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_folder_and_memory_give_the_same_correction_and_it_deepens_red(sample):
    surf, rec, folder = sample
    settings = CorrectionSettings(method="segmentation", params={"mask_growth": 0.0})
    a = run_correction(rec, settings, labels=surf.wrinkle_labels)
    b = run_correction(folder, settings, labels=surf.wrinkle_labels)
    assert a.source is None and b.source == str(folder.resolve()) and a.integrator == "dct"
    np.testing.assert_allclose(a.result.height_mm, b.result.height_mm, atol=1e-6)
    # γ = 0: exactly the given wrinkle pixels change, and only deeper (the min rule)
    assert np.array_equal(a.result.wrinkle_mask, surf.wrinkle_mask)
    d = a.result.difference_mm
    assert np.nanmax(np.abs(d[~surf.wrinkle_mask])) < 1e-6 and np.nanmax(d) < 1e-6 and np.nanmin(d) < -1e-3


def test_settings_refuse_bad_options_before_any_work():
    with pytest.raises(InterreflectionError, match="unknown correction method 'bogus'; valid methods: "
                                                   "albedo_extrapolation, auto, diffusion_deconvolution, "
                                                   "gradient_spread, nayar1991, segmentation"):
        CorrectionSettings(method="bogus")
    with pytest.raises(InterreflectionError, match="unknown integrator 'poisson'"):
        CorrectionSettings(integrator="poisson")
    with pytest.raises(InterreflectionError, match="closeness must be > 0"):
        CorrectionSettings(method="gradient_spread", params={"closeness": -1})
    with pytest.raises(InterreflectionError, match="segmentation"):
        CorrectionSettings(method="gradient_spread", weight_from="x")
    with pytest.raises(InterreflectionError, match="conflicts"):
        CorrectionSettings(method="segmentation", params={"weight": 0.2}, weight_from="x")


def test_reference_only_for_segmentation_without_a_given_weight(sample):
    surf, rec, _ = sample
    ref = WeightReference(height_mm=surf.height_mm, pixel_size_mm=PS)
    with pytest.raises(InterreflectionError, match="segmentation method's weight"):
        run_correction(rec, CorrectionSettings(), reference=ref)
    with pytest.raises(InterreflectionError, match="conflicts"):
        run_correction(rec, CorrectionSettings(method="segmentation", params={"weight": 0.3}), reference=ref)


def test_calibrated_run_written_and_reused(sample, tmp_path):
    surf, rec, folder = sample
    ref = WeightReference(height_mm=surf.height_mm, pixel_size_mm=PS, source="truth")
    cal_run = run_correction(folder, CorrectionSettings(method="segmentation"), labels=surf.wrinkle_labels,
                             reference=ref)
    cal = cal_run.calibration
    # the truth is on our grid: no registration; the chosen w beats the thesis's ½ and red alone
    assert cal_run.registration is None and cal.rms_at(cal.weight) <= cal.rms_at(0.5) < cal.rms_at(0.0)
    assert cal_run.result.params["segmentation"]["weight"] == cal.weight
    out = write_correction(cal_run, tmp_path / "cal")
    record = _no_nan_tokens((out / "correction.json").read_text())
    assert record["calibration"]["reference"] == "truth" and record["input"] == folder.name
    assert sorted(p.name for p in out.iterdir()) == ["correction.json", "difference.tif", "height_corrected.tif",
                                                       "weight_calibration.csv", "wrinkle_mask.png"]
    # another run takes the weight (and mask growth) from the folder; a calibrated weight needs no note
    reuse = run_correction(rec, CorrectionSettings(method="segmentation", weight_from=out))
    assert reuse.result.params["segmentation"]["weight"] == cal.weight and reuse.notes == ()
    by_hand = write_correction(run_correction(rec, CorrectionSettings(method="segmentation",
                                                                      params={"weight": 0.7})), tmp_path / "hand")
    again = run_correction(rec, CorrectionSettings(method="segmentation", weight_from=by_hand))
    assert again.result.params["segmentation"]["weight"] == 0.7 and "set by hand" in again.notes[0]
    with pytest.raises(InterreflectionError, match="differs from"):
        run_correction(rec, CorrectionSettings(method="segmentation", params={"mask_growth": 0.0}, weight_from=out))
    # outputs: never over another folder, never inside the input, a previous output with overwrite only
    with pytest.raises(FileExistsError, match="not empty"):
        write_correction(cal_run, out)
    with pytest.raises(InterreflectionError, match="inside the input"):
        check_correction_output(folder / "sub", source=folder)
    write_correction(reuse, out, overwrite=True)
    assert "weight_calibration.csv" not in {p.name for p in out.iterdir()}
    assert not list(tmp_path.glob(".cal*"))


def test_no_pixel_size_is_refused(tmp_path):
    s = SkinSampleSettings(shape=(48, 48), pixel_size_mm=PS, seed=1, channels=RGB)
    rec = reconstruct(render_skin_sample(s), channels=RGB)
    object.__setattr__(rec, "pixel_size_mm", None)  # an uncalibrated reconstruction
    with pytest.raises(InterreflectionError, match="no pixel size"):
        run_correction(rec)


def test_corrected_height_is_aligned_to_red_outside_the_wrinkles(sample, tmp_path):
    """Issue 16 item 5: with segmentation the whole corrected profile sat below red's (both zero mean); now it
    equals red outside the acted pixels, and inside them the method's formula (the min rule) is unchanged."""
    surf, rec, folder = sample
    run = run_correction(rec, CorrectionSettings(method="segmentation"), labels=surf.wrinkle_labels)
    res, red = run.result, run.result.diagnostics["height_red_mm"]
    calm = ~res.wrinkle_mask
    assert np.nanmax(np.abs(res.height_mm[calm] - red[calm])) < 1e-6          # red kept, not shifted
    assert np.nanmax(res.height_mm - red) < 1e-6 and np.nanmin(res.height_mm - red) < -1e-3
    # before the alignment both heights had zero mean, so the corrected one was off by the mean depth the method
    # added over the patch (measured −0.60 µm at 128², seed 2); the alignment removed exactly that
    align = res.params["alignment"]
    assert align["statistic"] == "median" and "outside" in align["where"] and align["offset_mm"] < -1e-4
    assert align["offset_mm"] == pytest.approx(float(np.nanmean(res.height_mm - red)), rel=1e-3)
    record = _no_nan_tokens((write_correction(run, tmp_path / "seg") / "correction.json").read_text())
    assert record["alignment"]["offset_mm"] == pytest.approx(align["offset_mm"])


def test_auto_is_the_default_and_says_what_it_chose(sample, tmp_path):
    surf, rec, folder = sample
    assert CorrectionSettings().method == "auto"
    run = run_correction(folder, CorrectionSettings())
    record = _no_nan_tokens((write_correction(run, tmp_path / "auto") / "correction.json").read_text())
    assert record["method"] == "auto" and record["auto"]["chosen"] in (
        "red", "green", "blue", "albedo_extrapolation", "diffusion_deconvolution")
    assert record["auto"]["reason"] and record["auto"]["evidence"]["albedos"]["red"] > 0
    if record["auto"]["chosen"] not in RGB:
        assert record[record["auto"]["chosen"]]                                # the chosen method's parameters
