"""Near-LED calibration against known LEDs: chrome-sphere and plane images rendered by synthetic/near_light (its
own shading code, not the calibration's model), the calibration file's LED section, automatic use in
reconstruct, ``skinps calibrate leds`` end to end."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition
from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.file import Calibration, read_calibration, write_calibration
from napari_skinps.calibration.leds import (PlaneTarget, SpherePose, fit_leds_to_plane, intersect_rays,
                                            leds_from_spheres)
from napari_skinps.calibration.workflow import calibrated_copy
from napari_skinps.calibration.workflow_leds import LEDSettings, run_leds
from napari_skinps.calibration.workflow_stacks import StackSource
from napari_skinps.cli.app import main
from napari_skinps.io.native import write_acquisition
from napari_skinps.reconstruction.near_light import LED, leds_from_acquisition, read_leds_txt
from napari_skinps.reconstruction.pipeline import evaluate, reconstruct
from napari_skinps.synthetic.near_light import (curved_wrinkled_patch, plane_height, render_chrome_sphere,
                                                render_near_light)

#: A ½-inch ball bearing, 85 px radius (0.075 mm/px, a skin camera's scale), under the renderer's sharp highlight
#: (1.5° half width). Not coarser: at 160 px over 30 mm the spot is sub-pixel and the positions are 2–6 mm off.
SPHERE_PX, SPHERE_FIELD_MM, RADIUS_MM = 400, 30.0, 6.35
PLANE_PX, PLANE_FIELD_MM = 128, 40.0
POSES = (SpherePose((-6.0, -5.0, 0.0), RADIUS_MM), SpherePose((6.0, 5.0, 12.0), RADIUS_MM),
         SpherePose((5.0, -6.0, 5.0), RADIUS_MM))


def _rig():
    """4 LEDs about 60 mm away, aimed a little off the centre, µ 0.6–2.5, unequal RGB intensities."""
    pos = [(38.0, 12.0, 45.0), (-14.0, 40.0, 44.0), (-36.0, -16.0, 47.0), (10.0, -41.0, 42.0)]
    mus, aims = (0.6, 1.0, 1.7, 2.5), ((2, 0, 0), (0, -3, 0), (-2, 2, 0), (1, 1, 0))
    return tuple(LED(p, tuple(np.subtract(a, p)), mu, (3600.0 * (1 + 0.1 * k), 3000.0, 2400.0 * (1 - 0.1 * k)))
                 for k, (p, mu, a) in enumerate(zip(pos, mus, aims)))


RIG = _rig()


@functools.lru_cache(maxsize=None)
def _sphere_render(pose):
    return render_chrome_sphere(RIG, centre_mm=pose.centre_mm, radius_mm=pose.radius_mm, shape=(SPHERE_PX,) * 2,
                                pixel_size_mm=SPHERE_FIELD_MM / SPHERE_PX)


def _sphere_stacks(poses=POSES):
    """Renders of the sphere at ``poses`` (each rendered once per session: ~2 s apiece)."""
    return [_sphere_render(p) for p in poses], SPHERE_FIELD_MM / SPHERE_PX


def _plane(normal=(0.0, 0.0, 1.0), noise=0.002, seed=2):
    ps = PLANE_FIELD_MM / PLANE_PX
    h = plane_height((PLANE_PX,) * 2, pixel_size_mm=ps, normal=normal)
    acq = render_near_light(h, pixel_size_mm=ps, leds=RIG)
    sigma = noise * float(acq.images.mean())
    return render_near_light(h, pixel_size_mm=ps, leds=RIG, noise_sigma=sigma, seed=seed), ps


def _position_errors(leds, truth=RIG):
    return np.array([np.linalg.norm(np.subtract(a.position_mm, b.position_mm)) for a, b in zip(leds, truth)])


# ------------------------------------------------------------------------------------------ rays
def test_intersect_rays_by_hand():
    s, miss = intersect_rays([[0, 0, 0], [10, 0, 0]], [[0, 0, 1], [-1, 0, 1]])  # meet at (0, 0, 10)
    np.testing.assert_allclose(s, [0, 0, 10], atol=1e-12)
    np.testing.assert_allclose(miss, 0, atol=1e-12)
    s, miss = intersect_rays([[0, 0, 0], [0, 2, 0]], [[1, 0, 0], [0, 0, 1]])  # skew: 2 mm apart → midpoint
    np.testing.assert_allclose(s, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(miss, [1, 1], atol=1e-12)
    with pytest.raises(CalibrationError, match="parallel"):
        intersect_rays([[0, 0, 0], [1, 0, 0]], [[0, 0, 1], [0, 0, 1]])


def test_positions_from_the_chrome_sphere_within_1_mm():
    """3 sphere positions: measured 0.01–0.06 mm position error, rays missing by ≤ 0.010 mm; 2 positions ≤ 0.12 mm."""
    stacks, ps = _sphere_stacks()
    cal = leds_from_spheres([s for s, _ in stacks], [m for _, m in stacks], POSES, ps)
    err = _position_errors(cal.leds)
    assert err.max() < 0.25, err
    assert cal.ray_miss_mm.shape == (4, 3) and cal.ray_miss_mm.max() < 0.1
    two = leds_from_spheres([s for s, _ in stacks[:2]], [m for _, m in stacks[:2]], POSES[:2], ps)
    assert _position_errors(two.leds).max() < 1.0
    assert all(led.mu == 0 for led in cal.leds)  # the sphere gives positions only


def test_sphere_inputs_are_checked():
    stacks, ps = _sphere_stacks(poses=POSES[:2])
    with pytest.raises(CalibrationError, match="2 or more positions"):
        leds_from_spheres([stacks[0][0]], [stacks[0][1]], POSES[:1], ps)
    wrong = (POSES[0], dataclasses.replace(POSES[1], centre_mm=(9.0, 5.0, 12.0)))
    with pytest.raises(CalibrationError, match="sphere position 2.*3.00 mm away"):
        leds_from_spheres([s for s, _ in stacks], [m for _, m in stacks], wrong, ps)
    with pytest.raises(CalibrationError, match="radius 8 mm"):
        leds_from_spheres([s for s, _ in stacks], [m for _, m in stacks],
                          [dataclasses.replace(p, radius_mm=8.0) for p in POSES[:2]], ps)


@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.15, -0.1, 1.0)])
def test_plane_fit_from_the_sphere_positions(normal):
    """Flat (or tilted) diffuse target, 0.2 % noise, started from the sphere's positions with µ = 1 aimed at the
    centre: measured position ≤ 0.08 mm, µ within 0.010, direction within 0.3°, intensity ratios within 0.34 %,
    shading rms 0.12–0.13 % (the noise)."""
    stacks, ps = _sphere_stacks()
    start = leds_from_spheres([s for s, _ in stacks], [m for _, m in stacks], POSES, ps).leds
    acq, pps = _plane(normal)
    cal = fit_leds_to_plane(acq.images, pps, [LED(led.position_mm, None, 1.0) for led in start],
                            plane=PlaneTarget(0.0, normal))
    assert _position_errors(cal.leds).max() < 1.0
    for got, true in zip(cal.leds, RIG):
        assert got.mu == pytest.approx(true.mu, abs=0.1)
        assert np.degrees(np.arccos(min(1.0, float(np.dot(got.direction, true.direction))))) < 1.0
    # Φ is relative (× the target's albedo per channel): per channel, the same ratio to the truth for every LED
    ratio = np.array([got.intensity for got in cal.leds]) / np.array([true.intensity for true in RIG])
    assert (np.ptp(ratio, axis=0) / ratio.mean(axis=0)).max() < 0.01
    assert cal.shading_rms.max() < 0.01  # the 0.2 % noise, nothing systematic


def test_run_leds_plane_alone_from_light_directions():
    """No sphere: starts along the light directions at 30, 60, 120 mm; measured ≤ 0.08 mm, µ within 0.01."""
    acq, ps = _plane()
    src = StackSource.from_acquisition(acq, "plane")
    res = run_leds((), [(src, PlaneTarget())], LEDSettings())
    assert res.step == "leds" and res.result.method == "plane"
    assert _position_errors(res.result.leds).max() < 1.0
    assert max(abs(a.mu - b.mu) for a, b in zip(res.result.leds, RIG)) < 0.1
    assert "shading rms" in res.summary and res.calibration.leds == res.result.leds
    with pytest.raises(CalibrationError, match="chrome sphere.*flat diffuse"):
        run_leds((), (), LEDSettings(pixel_size_mm=0.1))


# ------------------------------------------------------------------------------------------ file, reconstruct
def test_calibration_file_led_section_round_trip_and_old_files(tmp_path):
    cal = Calibration(device="rig").updated("leds", "test", leds=RIG)
    path = write_calibration(cal, tmp_path / "cal.json")
    back = read_calibration(path)
    for a, b in zip(back.leds, RIG):
        np.testing.assert_allclose(a.position_mm, b.position_mm, rtol=1e-12)
        np.testing.assert_allclose(a.intensity, b.intensity, rtol=1e-12)
        assert a.mu == b.mu
    assert "LEDs: 4 near LEDs" in back.summary() and "leds" in back.steps
    d = json.loads(path.read_text())
    old = {k: v for k, v in d.items() if k != "leds"}  # a file written before the LED section existed
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert read_calibration(tmp_path / "old.json").leds is None
    d["leds"]["version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="new.json.*LED section version 99 is not supported"):
        read_calibration(tmp_path / "new.json")


@pytest.fixture(scope="module")
def patch_acq():
    patch = curved_wrinkled_patch(128, field_mm=20.0)
    acq = render_near_light(patch, pixel_size_mm=20.0 / 128, leds=RIG, channels=("green",))
    return dataclasses.replace(acq, metadata=dataclasses.replace(acq.metadata, extra={}))  # no LED hint


def test_reconstruct_uses_the_calibrations_leds(tmp_path, patch_acq):
    """Attached calibration with LEDs: reconstruct (no near_light given) uses them — measured 0.01° vs 17°."""
    path = write_calibration(Calibration().updated("leds", "test", leds=RIG), tmp_path / "cal.json")
    attached = calibrated_copy(patch_acq, path, apply=False)
    assert leds_from_acquisition(patch_acq) is None and len(leds_from_acquisition(attached)) == 4
    rec = reconstruct(attached)
    assert rec.parameters["near_light"]["leds_x_y_z_dx_dy_dz_mu"][3][6] == pytest.approx(2.5)
    assert evaluate(rec)["green"]["mean_angular_error_deg"] < 0.5
    assert evaluate(reconstruct(patch_acq))["green"]["mean_angular_error_deg"] > 5  # without: directional
    applied = calibrated_copy(patch_acq, path, apply=True)
    assert "leds" in applied.metadata.extra["calibration_applied"]["steps"]
    assert [led.position_mm for led in leds_from_acquisition(applied)] == [led.position_mm for led in RIG]
    with pytest.raises(CalibrationError, match="4 LEDs.*3 images"):
        calibrated_copy(dataclasses.replace(patch_acq, images=patch_acq.images[:3], light_dirs=patch_acq.light_dirs[:3],
                                            ground_truth=None), path, apply=False)


# ------------------------------------------------------------------------------------------ CLI
def _sphere_file(tmp_path, i, images, mask, ps):
    acq = Acquisition(images[..., None].astype(np.float32), ("white",), np.tile([0.0, 0.0, 1.0], (len(images), 1)),
                      pixel_size_mm=ps, mask=mask > 0.5)
    return write_acquisition(acq, tmp_path / f"sphere{i}.skinps.tif")


def test_cli_calibrate_leds_end_to_end(tmp_path, capsys, patch_acq):
    stacks, ps = _sphere_stacks(poses=POSES[:2])
    files = [_sphere_file(tmp_path, i, im, m, ps) for i, (im, m) in enumerate(stacks)]
    plane, pps = _plane(noise=0.0)
    plane_file = write_acquisition(plane, tmp_path / "plane.skinps.tif")
    cal = tmp_path / "cal.json"
    args = ["calibrate", "leds", "-c", str(cal), "--sphere-radius-mm", str(RADIUS_MM), "--plane", str(plane_file),
            "--leds-txt", str(tmp_path / "leds.txt")]
    for f, p in zip(files, POSES):
        args += ["--sphere", str(f), "--sphere-centre-mm=" + ",".join(map(str, p.centre_mm))]  # = : "-6,…"
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "ray miss distance" in out and "shading rms" in out and "updated" in out
    leds = read_calibration(cal).leds
    assert _position_errors(leds).max() < 1.0 and max(abs(a.mu - b.mu) for a, b in zip(leds, RIG)) < 0.1
    assert len(read_leds_txt(tmp_path / "leds.txt", n_images=4)) == 4
    assert main(args) == 1  # leds.txt exists: refused before any work
    assert "exists" in capsys.readouterr().err
    # attach it to a patch; reconstruct picks the LEDs up
    src = write_acquisition(patch_acq, tmp_path / "patch.skinps.tif")
    att = tmp_path / "att.skinps.tif"
    assert main(["calibrate", "attach", str(src), "-c", str(cal), "-o", str(att)]) == 0
    assert main(["reconstruct", str(att), "-o", str(tmp_path / "rec"), "--no-figures", "-q"]) == 0
    report = json.loads((tmp_path / "rec" / "report.json").read_text())
    assert "near_light" in report["parameters"]
    assert report["errors_vs_ground_truth"]["green"]["mean_angular_error_deg"] < 0.5
    # a centre missing for a sphere: usage error (exit 1), named
    capsys.readouterr()
    assert main(["calibrate", "leds", "-c", str(tmp_path / "c2.json"), "--sphere", str(files[0]),
                 "--sphere-radius-mm", "6"]) == 1
    assert "--sphere-centre-mm" in capsys.readouterr().err


def test_cli_refuses_inputs_that_are_not_what_they_claim(tmp_path, capsys):
    """A sphere image given as the flat target used to be stored with a shading rms of 360 %; a wrong centre is
    named by its file."""
    stacks, ps = _sphere_stacks(poses=POSES[:2])
    files = [_sphere_file(tmp_path, i, im, m, ps) for i, (im, m) in enumerate(stacks)]
    cal = tmp_path / "cal.json"
    assert main(["calibrate", "leds", "-c", str(cal), "--plane", str(files[0]), "--pixel-size-mm", str(ps)]) == 1
    err = capsys.readouterr().err
    assert "sphere0.skinps.tif does not fit a flat diffuse target" in err and "shading rms" in err
    assert not cal.exists()
    wrong = ["--sphere", str(files[0]), "--sphere-centre-mm=-6,-5,0", "--sphere", str(files[1]),
             "--sphere-centre-mm=9,5,12"]
    assert main(["calibrate", "leds", "-c", str(cal), "--sphere-radius-mm", str(RADIUS_MM), *wrong]) == 1
    assert "sphere position 2 (" in (err := capsys.readouterr().err) and "sphere1.skinps.tif" in err, err
    assert not cal.exists()
