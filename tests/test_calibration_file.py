"""Calibration file: round trip, versioning, integrity, atomic refusal; and applying a calibration to an
acquisition of an analytic sphere distorted by crosstalk, uneven LEDs and wrong lights (PS against the truth)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from analytic import ring_lights, sphere

from napari_skinps.acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from napari_skinps.calibration.exposure import balance_exposures, crosstalk_matrix, unmix
from napari_skinps.calibration.file import (
    Calibration,
    apply_calibration,
    calibration_id,
    ensure_calibrated,
    read_calibration,
    write_calibration,
)
from napari_skinps.calibration.flatfield import flat_field
from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.scale import pixel_size_from_ruler
from napari_skinps.calibration.colour_checker import reference_srgb_linear
from napari_skinps.calibration.colour_correction import fit_colour_correction
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.metrics import angular_error_deg

SHAPE = (64, 80)
LIGHTS = np.vstack([ring_lights(4, 25.0), ring_lights(4, 45.0, 45.0)])
MIXING = np.array([[1.0, 0.15, 0.03], [0.10, 1.0, 0.12], [0.02, 0.10, 1.0]])  # [channel, LED colour]


def led_gain(shape=SHAPE):
    """(K, H, W): each LED's irradiance falls off linearly across the field toward the side away from it."""
    rr, cc = np.indices(shape, dtype=np.float64)
    x, y = (cc - (shape[1] - 1) / 2) / shape[1], -(rr - (shape[0] - 1) / 2) / shape[0]  # mean 0: gain mean 1
    return np.stack([1 + 0.5 * (l[0] * x + l[1] * y) / np.hypot(l[0], l[1]) for l in LIGHTS])


def distorted_sphere(level=60000.0):
    """uint16 RGB sphere with crosstalk and uneven LEDs; the acquisition carries lights 6° off and no pixel size."""
    normals, height, mask = sphere(SHAPE, pixel_size_mm=0.1)
    shading = np.clip(np.einsum("hwc,kc->khw", normals, LIGHTS), 0, None)
    albedo = np.array([0.7, 0.5, 0.35])
    true = shading[..., None] * albedo * led_gain()[..., None]  # (K, H, W, LED colour)
    raw = np.einsum("khwj,cj->khwc", true, MIXING) * level
    raw[0] *= 1.6  # LED 0 is 1.6 × brighter (its calibrated intensity): its brightest pixels saturate
    raw = np.clip(np.round(raw), 0, 65535).astype(np.uint16)
    rng = np.random.default_rng(0)
    wrong = LIGHTS + rng.normal(0, 0.08, LIGHTS.shape)
    acq = Acquisition(raw, ("red", "green", "blue"), wrong, mask=mask,
                      metadata=AcquisitionMetadata(subject_id="TEST-CAL", device="rig-A"),
                      ground_truth=GroundTruth(normals=normals, height_mm=height / 0.1, mask=mask))
    return acq


def rig_calibration():
    """Calibration from synthetic targets of the same rig: white target per LED colour and per light."""
    white_leds = np.stack([np.broadcast_to(MIXING[:, j] * 0.8, SHAPE + (3,)) for j in range(3)])
    xt = crosstalk_matrix(white_leds)
    flat_raw = np.einsum("khwj,cj->khwc", led_gain()[..., None] * np.array([0.6, 0.6, 0.6]), MIXING)
    ff = flat_field(unmix(flat_raw, xt), degree=2)
    measured = reference_srgb_linear() @ (np.diag([0.6, 0.8, 0.5]) @ MIXING).T
    ccm = fit_colour_correction(measured)
    ex = balance_exposures(measured[18:24], exposure_times_s={"red": 0.02, "green": 0.02, "blue": 0.02})
    cal = Calibration(device="rig-A", channels=("red", "green", "blue"))
    cal = cal.updated("crosstalk", "white target under each LED colour", crosstalk=xt)
    cal = cal.updated("flat_field", {"from": "white target", "images": 8}, flat_field=ff)
    cal = cal.updated("chart", "chart.tif", colour_correction=ccm, exposure=ex)
    intensities = np.ones((8, 3))
    intensities[0] = 1.6
    cal = cal.updated("lights", "chrome and matte spheres", light_dirs=LIGHTS, light_intensities=intensities)
    return cal.updated("scale", "ruler", pixel_scale=pixel_size_from_ruler((0, 0), (0, 100), 10.0))


@pytest.fixture(scope="module")
def cal():
    return rig_calibration()


# ------------------------------------------------------------------------------------------------ file
def test_round_trip(tmp_path, cal):
    path = write_calibration(cal, tmp_path / "rig.json")
    d = json.loads(path.read_text())
    assert d["format"] == "napari-skinps calibration" and d["version"] == 1 and d["device"] == "rig-A"
    assert set(d["sources"]) == {"crosstalk", "flat_field", "chart", "lights", "scale"}
    assert (tmp_path / d["flat_field"]["file"]).is_file() and len(list(tmp_path.iterdir())) == 2
    back = read_calibration(path)
    assert np.array_equal(back.flat_field.gain, cal.flat_field.gain)
    assert np.allclose(back.crosstalk.matrix, cal.crosstalk.matrix)
    assert np.allclose(back.colour_correction.matrix, cal.colour_correction.matrix)
    assert back.colour_correction.summary() == pytest.approx(cal.colour_correction.summary())
    assert back.exposure.exposure_times_s == pytest.approx(cal.exposure.exposure_times_s)
    assert np.allclose(back.light_dirs, LIGHTS) and back.pixel_size_mm == pytest.approx(0.1)
    assert back.steps == cal.steps and "ΔE2000" in back.summary()


def test_refuses_overwrite_and_leaves_nothing(tmp_path, cal):
    path = write_calibration(cal, tmp_path / "rig.json")
    before = sorted(p.name for p in tmp_path.iterdir())
    changed = cal.updated("flat_field", "another target", flat_field=flat_field(cal.flat_field.gain * 1.01, degree=1))
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        write_calibration(changed, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no new flat-field file either
    write_calibration(changed, path, overwrite=True)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert len(names) == 3  # the old flat field is kept (content-addressed) beside the new one
    assert not any(n.endswith(".part") for n in names)


def test_version_and_integrity_checks(tmp_path, cal):
    path = write_calibration(cal, tmp_path / "rig.json")
    d = json.loads(path.read_text())
    newer = tmp_path / "newer.json"
    newer.write_text(json.dumps({**d, "version": 2}))
    with pytest.raises(CalibrationError, match="version 2 is not supported .* update napari-skinps"):
        read_calibration(newer)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hello": 1}))
    with pytest.raises(CalibrationError, match="not a napari-skinps calibration file"):
        read_calibration(other)
    npz = tmp_path / d["flat_field"]["file"]
    np.savez_compressed(npz, gain=cal.flat_field.gain * 1.5)
    with pytest.raises(CalibrationError, match="does not match its checksum"):
        read_calibration(path)
    npz.unlink()
    with pytest.raises(CalibrationError, match="is missing beside it"):
        read_calibration(path)
    with pytest.raises(CalibrationError, match="must end in .json"):
        write_calibration(cal, tmp_path / "rig.yaml")


# ------------------------------------------------------------------------------------------------ apply
def _mean_error(acq):
    rec = reconstruct(acq, channels="green", integrator="dct")
    truth = acq.ground_truth
    return float(np.nanmean(angular_error_deg(rec["green"].normals, truth.normals, truth.mask & rec["green"].mask)))


def test_apply_calibration_restores_ps_accuracy(cal):
    acq = distorted_sphere()
    raw_err = _mean_error(acq)
    out = apply_calibration(acq, cal, reference="rig.json")
    assert out.images.dtype == np.float32 and out.pixel_size_mm == pytest.approx(0.1)
    assert np.allclose(out.light_dirs, LIGHTS)
    rec = out.metadata.extra["calibration_applied"]
    assert rec["steps"] == ["crosstalk", "flat_field", "lights", "pixel_size"] and rec["device"] == "rig-A"
    assert out.metadata.calibration == "rig.json"
    # saturated observations of light 0 are still recognised after the corrections (in every unmixed channel)
    raw_sat = np.any([acq.saturated(c) for c in acq.channels], axis=0)
    assert np.array_equal(out.saturated("green"), raw_sat) and raw_sat.sum() > acq.saturated("green").sum() > 20
    cal_err = _mean_error(out)
    # Measured mean angular error (green): raw 6.53°, calibrated 0.0006° (0.06° if saturation in one mixed
    # channel is not spread to the others).
    assert raw_err > 4.0 and cal_err < 0.05, (raw_err, cal_err)
    # crosstalk unmixed: the channels' albedo ratios are the true 0.7 : 0.5 : 0.35 (raw: 1.283, 0.676)
    r = reconstruct(out, channels=("red", "green", "blue"), integrator="dct")
    m = r["red"].mask & r["green"].mask & r["blue"].mask
    assert np.median(r["red"].albedo[m] / r["green"].albedo[m]) == pytest.approx(1.4, rel=0.005)
    assert np.median(r["blue"].albedo[m] / r["green"].albedo[m]) == pytest.approx(0.7, rel=0.005)


def test_colour_correction_step_is_optional(cal):
    acq = distorted_sphere()
    out = apply_calibration(acq, cal, steps=("crosstalk", "flat_field", "colour_correction"))
    assert out.metadata.extra["calibration_applied"]["steps"] == ["crosstalk", "flat_field", "colour_correction"]
    assert out.pixel_size_mm is None and np.allclose(out.light_dirs, acq.light_dirs)


def test_ensure_calibrated_applies_the_referenced_file_once(tmp_path, cal):
    path = write_calibration(cal, tmp_path / "rig.json")
    acq = distorted_sphere()
    assert ensure_calibrated(acq) is acq  # no calibration named
    named = acq.replace(metadata=AcquisitionMetadata(device="rig-A", calibration="rig.json"))
    out = ensure_calibrated(named, base_dir=tmp_path)
    rec = out.metadata.extra["calibration_applied"]
    assert rec["id"] == calibration_id(path) and rec["reference"] == str(path)
    assert ensure_calibrated(out, base_dir=tmp_path) is out  # already applied: untouched
    with pytest.raises(CalibrationError, match="already calibrated"):
        apply_calibration(out, cal)
    with pytest.raises(FileNotFoundError, match="calibration .*missing.json was not found"):
        ensure_calibrated(acq.replace(metadata=AcquisitionMetadata(calibration="missing.json")), base_dir=tmp_path)
    # a file that is not the one the capture used (changed since, or another rig's of that name) is refused
    captured = acq.replace(metadata=AcquisitionMetadata(calibration=str(path),
                                                        extra={"capture_calibration": {"id": "0123456789ab"}}))
    with pytest.raises(CalibrationError, match="captured with calibration 0123456789ab but .*rig.json is now"):
        ensure_calibrated(captured)
    same = captured.replace(metadata=AcquisitionMetadata(
        calibration=str(path), extra={"capture_calibration": {"id": calibration_id(path)}}))
    assert ensure_calibrated(same).metadata.extra["calibration_applied"]["id"] == calibration_id(path)


def test_apply_mismatches(cal):
    acq = distorted_sphere()
    with pytest.raises(CalibrationError, match=r"flat field is \(8, 64, 80\) .* acquisition is \(4, 64, 80\)"):
        apply_calibration(acq.replace(images=acq.images[:4], light_dirs=acq.light_dirs[:4]), cal)
    with pytest.raises(CalibrationError, match="calibration has 8 light directions but the acquisition has 4"):
        apply_calibration(acq.replace(images=acq.images[:4], light_dirs=acq.light_dirs[:4]), cal, steps=("lights",))
    grey = acq.replace(images=acq.images[..., :1], channels=("white",))
    with pytest.raises(CalibrationError, match=r"crosstalk matrix is for channels \('red', 'green', 'blue'\)"):
        apply_calibration(grey, cal)
    with pytest.raises(CalibrationError, match=r"unknown calibration step\(s\) \['ccm'\]"):
        apply_calibration(acq, cal, steps=("ccm",))


def test_calibrated_reconstruction_records_the_calibration_in_report_json(tmp_path, cal):
    from napari_skinps.reconstruction.pipeline import write_reconstruction

    path = write_calibration(cal, tmp_path / "rig.json")
    acq = distorted_sphere()
    named = acq.replace(metadata=AcquisitionMetadata(device="rig-A", calibration=str(path)))
    rec = reconstruct(ensure_calibrated(named), channels="green", integrator="dct")  # what pipeline should do
    out = write_reconstruction(rec, tmp_path / "out")
    report = json.loads((out / "report.json").read_text())
    applied = report["calibration"]  # the applied record, its path reduced to the file name (io.privacy)
    assert applied["id"] == calibration_id(path) and applied["steps"][-1] == "pixel_size"
    assert report["input"]["pixel_size_mm"] == pytest.approx(0.1) and report["height_unit"] == "mm"


def test_merged_with_keeps_the_steps_the_other_did_not_compute(cal):
    disk = Calibration(device="rig-A").updated("pixel_size", "ruler", pixel_scale=cal.pixel_scale)
    session = Calibration().updated("lights", "chrome.txt", light_dirs=cal.light_dirs)
    merged = disk.merged_with(session)
    assert set(merged.steps) == {"pixel_size", "lights"} and merged.device == "rig-A"
    assert merged.pixel_size_mm == cal.pixel_size_mm
    np.testing.assert_array_equal(merged.light_dirs, cal.light_dirs)
    assert set(merged.sources) == {"pixel_size", "lights"} and merged.date == session.date
    assert disk.merged_with(session, device="rig-B").device == "rig-B"


def test_an_old_file_with_a_name_as_subject_id_is_calibrated_and_reconstructed(tmp_path, cal):
    # a file written before the subject-ID rule: read as stored, and its attached / applied calibrated copies
    # keep the ID instead of failing the check again (regression of the rule's enforcement)
    import warnings

    from napari_skinps.acquisition import AcquisitionWarning
    from napari_skinps.calibration.workflow import calibrated_copy

    path = write_calibration(cal, tmp_path / "rig.json")
    with pytest.warns(AcquisitionWarning, match="Jane Doe"):
        old = distorted_sphere().replace(metadata=AcquisitionMetadata.from_dict(
            {"subject_id": "Jane Doe", "device": "rig-A"}, stored_in="old.skinps.tif"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", AcquisitionWarning)  # the copies warn no more: only reading does
        attached = calibrated_copy(old, path, apply=False)
        applied = calibrated_copy(old, path, apply=True)
        out = ensure_calibrated(attached)
    assert attached.metadata.subject_id == applied.metadata.subject_id == out.metadata.subject_id == "Jane Doe"
    assert out.metadata.extra["calibration_applied"]["id"] == calibration_id(path)
    assert _mean_error(out) < 0.05 and _mean_error(applied) < 0.05  # as for a new file (0.0006°)


def test_a_nan_residual_is_written_as_strict_json_and_read_back_as_nan(tmp_path, cal):
    import dataclasses

    residual = cal.flat_field.residual.copy()
    residual[2, 1] = np.nan  # e.g. a light whose flat-field image had no valid pixel in one channel
    nan_cal = dataclasses.replace(cal, flat_field=dataclasses.replace(cal.flat_field, residual=residual))
    path = write_calibration(nan_cal, tmp_path / "rig.json")

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    d = json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)  # no NaN / Infinity tokens
    assert d["flat_field"]["residual"][2][1] is None and set(d) == set(json.loads(
        write_calibration(cal, tmp_path / "plain.json").read_text()))  # the same keys as without a NaN
    back = read_calibration(path).flat_field.residual
    finite = np.isfinite(residual)
    assert np.array_equal(np.isnan(back), ~finite) and np.allclose(back[finite], residual[finite])
