"""Near point-light (LED) photometric stereo: light model against hand values, leds.txt, the solver on
independent renders (synthetic/near_light computes its shading from the true surface points), the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import ndimage

from napari_skinps.cli.app import main
from napari_skinps.errors import InputNotFoundError, OutputExistsError
from napari_skinps.io.native import write_acquisition
from napari_skinps.reconstruction.near_light import (LED, NearLightError, led_ring, light_fields, near_light_ps,
                                                     read_leds_txt, write_leds_txt)
from napari_skinps.reconstruction.pipeline import RELIEF_SIGMA_MM, ReconstructionSettings, evaluate, reconstruct
from napari_skinps.synthetic.near_light import curved_wrinkled_patch, render_near_light

N, FIELD_MM = 256, 20.0
PS = FIELD_MM / N


@pytest.fixture(scope="module")
def patch():
    return curved_wrinkled_patch(N, field_mm=FIELD_MM)


# ------------------------------------------------------------------------------------------ light model
def test_light_vector_and_inverse_square_falloff_by_hand():
    led = LED((0.0, 0.0, 40.0), intensity=(2.0, 2.0, 2.0))
    dirs, att = light_fields([led], [[0, 0, 0], [30, 0, 0], [0, 0, 20]])
    # s = S − P: (0,0,40) → ẑ, r = 40; (−30, 0, 40) → r = 50; (0, 0, 20) → r = 20
    np.testing.assert_allclose(dirs[0], [[0, 0, 1], [-0.6, 0, 0.8], [0, 0, 1]], atol=1e-6)
    np.testing.assert_allclose(att[0], [2 / 1600, 2 / 2500, 2 / 400], rtol=1e-6)
    assert att[0, 2] / att[0, 0] == pytest.approx(4.0)  # half the distance: 4× the irradiance


@pytest.mark.parametrize("mu, point, expected_profile", [
    (1.0, (40 * np.tan(np.deg2rad(60)), 0, 0), 0.5),           # 60° off the axis: cos 60°
    (2.0, (30, 0, 0), 0.64),                                      # cos = 0.8 → 0.8²
    (3.0, (0, 40 * np.tan(np.deg2rad(45)), 0), 0.5 ** 1.5),       # cos 45° cubed
    (0.0, (30, 0, 0), 1.0),                                       # isotropic
])
def test_emission_profile_by_hand(mu, point, expected_profile):
    led = LED((0.0, 0.0, 40.0), direction=(0, 0, -3), mu=mu)  # aimed straight down; direction normalised
    _, att = light_fields([led], [point])
    r2 = 40 ** 2 + point[0] ** 2 + point[1] ** 2
    assert att[0, 0] * r2 == pytest.approx(expected_profile, rel=1e-5)


def test_no_light_behind_the_emitter_and_default_aim_at_the_centre():
    sideways = LED((0.0, 0.0, 40.0), direction=(1, 0, 0), mu=1.0)
    _, att = light_fields([sideways], [[0, 0, 0], [-10, 0, 0]])  # 90° and more off its axis
    assert att[0, 0] == 0 and att[0, 1] == 0
    aimed = LED((30.0, 0.0, 40.0), mu=1.0)
    np.testing.assert_allclose(aimed.direction, [-0.6, 0, -0.8], atol=1e-12)
    _, att = light_fields([aimed], [[0, 0, 0]])
    assert att[0, 0] == pytest.approx(1 / 2500)  # on its axis: profile 1


def test_rgb_intensity_per_channel():
    led = LED((0.0, 0.0, 10.0), intensity=(1.0, 2.0, 4.0))
    got = [light_fields([led], [[0, 0, 0]], channel=c)[1][0, 0] * 100 for c in ("red", "green", "blue", "white")]
    np.testing.assert_allclose(got, [1, 2, 4, 7 / 3], rtol=1e-6)


@pytest.mark.parametrize("kwargs, word", [
    ({"position_mm": (0, 0, -5)}, "z must be > 0"), ({"position_mm": (0, 0)}, "position"),
    ({"position_mm": (0, 0, 5), "mu": -1}, "mu"), ({"position_mm": (0, 0, 5), "direction": (0, 0, 0)}, "direction"),
    ({"position_mm": (0, 0, 5), "intensity": (1, 0, 1)}, "intensity"),
])
def test_bad_led_is_refused(kwargs, word):
    with pytest.raises(NearLightError, match=word):
        LED(**kwargs)


# ------------------------------------------------------------------------------------------ leds.txt
def test_leds_txt_round_trip(tmp_path):
    leds = (LED((10.0, -5.5, 40.0)), LED((-12.25, 3.0, 35.0), direction=(0.3, -0.1, -1.0), mu=1.7),
            *led_ring(2, distance_mm=60.0, mu=2.0))
    path = write_leds_txt(tmp_path / "leds.txt", leds)
    back = read_leds_txt(path, n_images=4)
    assert len(back) == 4
    for a, b in zip(leds, back):
        np.testing.assert_allclose(b.position_mm, a.position_mm, rtol=1e-9)
        assert b.mu == pytest.approx(a.mu)
        if a.mu:
            np.testing.assert_allclose(b.direction, a.direction, atol=1e-9)
    assert back[0].mu == 0 and len(path.read_text().splitlines()[1].split()) == 3  # isotropic rows: x y z
    with pytest.raises(OutputExistsError):
        write_leds_txt(path, leds)


@pytest.mark.parametrize("text, n, match", [
    ("0 0 40\n1 0 40\n", 3, "2 row.*3 image"),
    ("0 0 40\nabc 0 40\n", None, "line 2.*not numeric"),
    ("0 0 40 1 0\n", None, "line 1: 5 values"),
    ("# only a comment\n\n", None, "no LED row"),
    ("0 0 -40\n", None, "line 1.*z must be > 0"),
])
def test_bad_leds_txt(tmp_path, text, n, match):
    path = tmp_path / "leds.txt"
    path.write_text(text)
    with pytest.raises(NearLightError, match=match) as info:
        read_leds_txt(path, n_images=n)
    assert str(path) in str(info.value)


def test_missing_leds_txt(tmp_path):
    with pytest.raises(InputNotFoundError, match="nope.txt"):
        read_leds_txt(tmp_path / "nope.txt")


def test_pixel_size_is_required(patch):
    leds = led_ring(4, distance_mm=40.0)
    acq = render_near_light(patch[:32, :32], pixel_size_mm=PS, leds=leds, channels=("red",))
    acq = dataclasses.replace(acq, pixel_size_mm=None, ground_truth=None)
    with pytest.raises(NearLightError, match="pixel size"):
        reconstruct(acq, near_light=leds)
    with pytest.raises(NearLightError, match="pixel size"):
        near_light_ps(acq.normalised_stack("red"), leds, pixel_size_mm=None)
    with pytest.raises(NearLightError, match="3 LED.*4 image"):
        reconstruct(dataclasses.replace(acq, pixel_size_mm=PS), near_light=leds[:3])
    with pytest.raises(NearLightError, match="sequence of LED"):
        ReconstructionSettings(near_light=[(0, 0, 40)])


# ------------------------------------------------------------------------------------------ solver
def _form_error_rms(height, truth, pixel_size_mm):
    """RMS of the Gaussian-smoothed (σ = RELIEF_SIGMA_MM) height error, piston removed: the error in the form."""
    err = np.asarray(height, np.float64) - truth
    err -= err.mean()
    return float(np.sqrt(np.mean(ndimage.gaussian_filter(err, RELIEF_SIGMA_MM / pixel_size_mm, mode="nearest") ** 2)))


@pytest.mark.parametrize("distance_mm, directional_min_deg", [(40.0, 15.0), (80.0, 8.0)])
def test_near_light_beats_directional_on_the_render(patch, distance_mm, directional_min_deg):
    """4 Lambertian LEDs (µ = 1) aimed at the centre, 40° slant; 20 mm curved wrinkled patch; R/G/B; noise σ 0.001.

    Measured at 40 / 80 mm: directional 19.9° / 11.2° mean angular error, form error 986 / 525 µm; near light
    0.16-0.28° / 0.15-0.27° (R-B; 0.005° / 0.001° without noise), form error < 0.1 µm, against a relief of
    106 µm RMS (form above σ = 2 mm removed) and 1.92 mm peak to valley; height RMS 4.5 µm in both, the
    integration's discretisation floor (the same with far lights). 4 coarse iterations.
    """
    leds = led_ring(4, distance_mm=distance_mm, mu=1.0)
    acq = render_near_light(patch, pixel_size_mm=PS, leds=leds, noise_sigma=0.001, seed=1)
    directional_rec = reconstruct(acq)
    directional = evaluate(directional_rec)
    rec = reconstruct(acq, near_light=leds)
    near = evaluate(rec)
    for ch in ("red", "green", "blue"):
        relief = near[ch]["relief_rms_truth"]
        assert directional[ch]["mean_angular_error_deg"] > directional_min_deg
        assert _form_error_rms(directional_rec[ch].height, patch, PS) > relief
        assert near[ch]["mean_angular_error_deg"] <= 0.5, (ch, near[ch])
        assert _form_error_rms(rec[ch].height, patch, PS) <= 0.02 * relief
        assert near[ch]["height_rms"] <= 0.02 * np.ptp(patch), (ch, near[ch])
        conv = rec.parameters["near_light"]["channels"][ch]
        assert conv["iterations"] <= 6 and conv["height_change_mm"] < 1e-4


@pytest.mark.parametrize("interpolated", [True, False])
def test_noise_free_render_exact_and_interpolated_lights(patch, monkeypatch, interpolated):
    """Without noise the only errors are the solver's: measured 0.010° (interpolated light fields), 0.005° (exact)."""
    from napari_skinps.reconstruction import near_light_solver

    if not interpolated:
        monkeypatch.setattr(near_light_solver, "NODES_MAX_LIGHTS", 0)  # every pixel with its own exact lights
    leds = led_ring(4, distance_mm=40.0, mu=1.0)
    acq = render_near_light(patch[::2, ::2], pixel_size_mm=2 * PS, leds=leds, channels=("green",))
    r = near_light_ps(acq.normalised_stack("green"), leds, pixel_size_mm=2 * PS, channel="green")
    err = evaluate_normals(r.normal_map, acq.ground_truth.normals)
    assert err <= 0.05
    assert np.median(r.normal_map.albedo) == pytest.approx(0.38, rel=2e-3)  # led_ring: Φ = d², so albedo = ρ


def test_saturated_observations_use_the_exact_lights(patch):
    """Clipping the brightest 10 % of observations: 40 % of the pixels keep 3 lights, solved with their own exact
    lights; measured 0.010° mean angular error."""
    leds = led_ring(4, distance_mm=40.0, mu=1.0)
    acq = render_near_light(patch[::2, ::2], pixel_size_mm=2 * PS, leds=leds, channels=("red",))
    level = float(np.quantile(acq.images, 0.9))
    acq = dataclasses.replace(acq, images=np.minimum(acq.images, level), saturation_level=level / 0.98)
    rec = reconstruct(acq, near_light=leds)
    lost = rec["red"].normal_map.n_lights < 4
    assert 0.2 < lost.mean() < 0.6 and rec["red"].mask.all()
    e = evaluate(rec)["red"]
    assert e["mean_angular_error_deg"] <= 0.1


def evaluate_normals(nmap, truth) -> float:
    from napari_skinps.validation.metrics import angular_error_deg

    return float(np.nanmean(angular_error_deg(nmap.normals, truth, nmap.mask)))


def test_robust_rejects_outliers_with_many_leds(patch):
    """8 LEDs at 40 mm, 3 % of the observations made bright outliers: lsq 8.5°, robust 0.7° (measured)."""
    leds = led_ring(8, distance_mm=40.0, mu=1.0)
    acq = render_near_light(patch[::2, ::2], pixel_size_mm=2 * PS, leds=leds, channels=("red",))
    out = np.random.default_rng(1).random(acq.images.shape) < 0.03
    acq = dataclasses.replace(acq, images=np.where(out, acq.images * 4 + 0.5, acq.images).astype(np.float32))
    lsq = evaluate(reconstruct(acq, near_light=leds))["red"]["mean_angular_error_deg"]
    robust = evaluate(reconstruct(acq, near_light=leds, robust=True))["red"]["mean_angular_error_deg"]
    assert robust < 1.5 and lsq > 3 * robust


# ------------------------------------------------------------------------------------------ CLI
def test_cli_reconstruct_near_light_end_to_end(tmp_path, patch, capsys):
    leds = led_ring(4, distance_mm=40.0, mu=1.0)
    acq = render_near_light(patch[::2, ::2], pixel_size_mm=2 * PS, leds=leds)
    src = write_acquisition(acq, tmp_path / "patch.skinps.tif")
    txt = write_leds_txt(tmp_path / "leds.txt", leds)
    out = tmp_path / "out"
    assert main(["reconstruct", str(src), "-o", str(out), "--near-light", str(txt), "--no-figures", "-q"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"]["near_light"]["leds_x_y_z_dx_dy_dz_mu"][0][2] == pytest.approx(40 * np.cos(np.deg2rad(40)))
    for ch in ("red", "green", "blue"):
        assert (out / ch / "height.tif").is_file() and (out / ch / "normals.npy").is_file()
        assert report["errors_vs_ground_truth"][ch]["mean_angular_error_deg"] < 0.5
    # the same without --near-light: the directional error the option removes
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "dir"), "--no-figures", "-q"]) == 0
    rep = json.loads((tmp_path / "dir" / "report.json").read_text())
    assert "near_light" not in rep["parameters"] and rep["errors_vs_ground_truth"]["red"]["mean_angular_error_deg"] > 10
    # one row too few: exit 1, message names the file and the counts, no output
    txt.write_text("\n".join(txt.read_text().splitlines()[:-1]) + "\n")
    capsys.readouterr()
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "bad"), "--near-light", str(txt), "-q"]) == 1
    err = capsys.readouterr().err
    assert "leds.txt" in err and "3 row(s)" in err and "4 image(s)" in err
    assert not (tmp_path / "bad").exists()
