"""Spectral multiplexing on the simulated rig: 4 RGB frames instead of 12, unmixed and regrouped for
reconstruction; the rig's modelled time; near LEDs and motion in the simulated rig."""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.cli.app import main
from napari_skinps.hardware.capture_records import CapturePlan
from napari_skinps.hardware.rig import SIMULATOR, RigGeometry, leds_txt_for, open_rig
from napari_skinps.hardware.sequence import read_capture
from napari_skinps.io.header import validate_header
from napari_skinps.reconstruction.multiplex import MultiplexError, demultiplexed, is_multiplexed
from napari_skinps.reconstruction.near_light import read_leds_txt
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.motion import MotionModel
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_height_field, skin_surface_for
from napari_skinps.validation.metrics import angular_error_deg

SETTINGS = SkinSampleSettings(shape=(64, 64))
RGB = ("red", "green", "blue")
#: Drift, tremor, breathing and sway of a forehead held against the rig (a few px and < 1° over 0.5 s).
MOTION = MotionModel(drift_px_per_s=6.0, tremor_px=0.3, breathing_px=1.0, rotation_deg=0.5, seed=1)


def _rig(**camera_options):
    return open_rig(SIMULATOR, time_scale=0, sim_settings=SETTINGS, camera_options={"sensor": "rgb",
                                                                                     **camera_options})


def _mean_error(acq, **options) -> float:
    rec = reconstruct(acq, **options)
    gt = acq.ground_truth
    return float(np.mean([np.nanmean(angular_error_deg(r.normal_map.normals, gt.normals, r.normal_map.mask))
                          for r in rec.results.values()]))


def test_multiplexed_capture_has_four_frames_and_records_the_lit_dies():
    with _rig() as rig:
        result = rig.capture(CapturePlan(multiplexed=True))
    acq = result.acquisition
    assert len(result.frames) == 4 and acq.images.shape == (4, 64, 64, 3)
    record = acq.metadata.extra["multiplex"]
    assert record["frames"][1] == [[1, "red", 0.6], [2, "green", 0.8], [3, "blue", 1.0]]
    assert record["exposure_us"] == 10_000 and record["crosstalk"]["matrix"][2][1] == 0.3
    assert is_multiplexed(acq)
    # the device lit what the record says, at the drive it says
    lit = [dict(t.drive) for t in rig.server.device.triggers[-4:]]
    assert lit == [{(i, c): round(p * 1000) for i, c, p in f} for f in record["frames"]]


def test_multiplexed_capture_takes_at_most_40_percent_of_the_sequential_time():
    """The rig's modelled time (serial link, settling, exposure, read-out; hardware.timing), not wall time."""
    with _rig() as rig:
        times = {m: rig.capture(CapturePlan(multiplexed=m)).acquisition.metadata.extra["capture"]["modelled_total_s"]
                 for m in (False, True)}
    assert times[True] <= 0.40 * times[False]
    assert 0.4 < times[False] < 0.7  # the thesis rig: about 0.6 s for 12 frames (§2.5.6)


def test_unmixing_recovers_each_led_image_rendered_alone():
    """Demultiplexed image (LED k, colour c) against the renderer's image of LED k alone (independent render,
    no crosstalk): within quantisation."""
    with _rig(noise=False) as rig:
        acq = rig.capture(CapturePlan(multiplexed=True)).acquisition
        dirs, top, full = rig.camera.light_dirs, 2 ** rig.camera.bit_depth - 1, rig.camera.full_scale_exposure_us
    out = demultiplexed(acq)
    assert out.images.shape == (4, 64, 64, 3) and not is_multiplexed(out)
    h = skin_surface_for(SETTINGS).height_mm
    exposures = CapturePlan().exposures_us
    for k in range(4):
        alone = render_height_field(h, pixel_size_mm=SETTINGS.pixel_size_mm, light_dirs=dirs[k:k + 1],
                                    albedo=SETTINGS.albedo, channels=RGB, noise=False, bit_depth=None,
                                    seed=SETTINGS.seed).images[0]
        for c, colour in enumerate(RGB):
            truth = alone[..., c] * exposures[colour] / full * top
            got = out.images[k, ..., c]
            ok = got < 0.98 * acq.saturation_level  # specular glints saturate in some frames
            assert ok.mean() > 0.95
            err = np.abs(got[ok] - truth[ok])
            assert np.percentile(err, 99) < 3.0 and err.mean() < 1.0, (k, colour, err.mean())
            # without unmixing the crosstalk would be tens of counts
            raw = acq.images[[f for f, dies in enumerate(acq.metadata.extra["multiplex"]["frames"])
                              if [k, colour] in [d[:2] for d in dies]][0], ..., c].astype(float)
            assert np.abs(raw[ok] - truth[ok]).mean() > 20


def test_multiplexed_reconstructs_as_well_as_sequential_without_motion():
    with _rig() as rig:
        seq = rig.capture(CapturePlan()).acquisition
        mux = rig.capture(CapturePlan(multiplexed=True)).acquisition
    e_seq, e_mux = _mean_error(seq), _mean_error(mux)
    assert e_mux <= 1.5 * e_seq, (e_mux, e_seq)


def test_multiplexed_beats_sequential_under_the_same_motion():
    with _rig(motion=MOTION) as rig:
        seq = rig.capture(CapturePlan()).acquisition
        mux = rig.capture(CapturePlan(multiplexed=True)).acquisition
    with _rig() as rig:
        still = _mean_error(rig.capture(CapturePlan()).acquisition)
    e_seq, e_mux = _mean_error(seq), _mean_error(mux)
    assert e_seq > still + 1.0  # the motion does hurt the 12-frame capture
    assert e_mux < e_seq, (e_mux, e_seq)


def test_missing_crosstalk_is_a_clear_error():
    with _rig() as rig:
        acq = rig.capture(CapturePlan(multiplexed=True)).acquisition
    record = {**acq.metadata.extra["multiplex"], "crosstalk": None}
    bare = acq.replace(metadata=acq.metadata.__class__(**{**acq.metadata.__dict__,
                                                          "extra": {**acq.metadata.extra, "multiplex": record}}))
    with pytest.raises(MultiplexError, match="without a crosstalk matrix"):
        demultiplexed(bare)


def test_header_schema_checks_the_multiplex_record():
    header = {"format": "napari-skinps acquisition", "format_version": 1, "channels": list(RGB),
              "light_dirs": [[0, 0, 1]], "metadata": {"extra": {"multiplex": {"frames": [[[0, "red", 1.0]]]}}}}
    assert validate_header(header) is header
    header["metadata"]["extra"]["multiplex"]["frames"] = [[[0, "red"]]]
    with pytest.raises(ValueError, match="extra.multiplex.frames"):
        validate_header(header)


def test_near_led_rig_records_its_leds_and_near_light_reconstruction_uses_them(tmp_path):
    with open_rig(SIMULATOR, time_scale=0, sim_settings=SETTINGS, camera_options={"sensor": "rgb"},
                  sim_geometry=RigGeometry(ring_radius_mm=40.0, height_mm=50.0)) as rig:
        result = rig.capture(CapturePlan(multiplexed=True), output=tmp_path / "near")
    leds = read_leds_txt(leds_txt_for(result.path), n_images=4)
    assert leds[0].position_mm == pytest.approx((40.0, 0.0, 50.0)) and leds[1].position_mm == \
        pytest.approx((0.0, 40.0, 50.0), abs=1e-9)
    acq = read_capture(result.path)
    assert acq.metadata.extra["near_light_leds"][2][:3] == pytest.approx([-40.0, 0.0, 50.0], abs=1e-9)
    directional, near = _mean_error(acq), _mean_error(acq, near_light=leds)
    assert near < 1.5 and directional > 2 * near, (near, directional)


def test_cli_capture_multiplexed_end_to_end(tmp_path, capsys):
    out = tmp_path / "S017_mx"
    assert main(["capture", "--simulate", "--multiplexed", "--subject-id", "S017", "--size", "32", "-o",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert "captured 4 frames" in printed and "modelled rig time: 0.20" in printed
    acq = read_capture(tmp_path / "S017_mx.skinps.tif")
    assert acq.images.shape == (4, 32, 32, 3) and len(acq.metadata.extra["multiplex"]["frames"]) == 4
    assert main(["reconstruct", str(tmp_path / "S017_mx.skinps.tif"), "-o", str(tmp_path / "rec"), "--no-figures",
                 "-q"]) == 0
    report = json.loads((tmp_path / "rec" / "report.json").read_text())
    assert report["input"]["n_lights"] == 4 and report["input"]["channels"] == list(RGB)
    # a moving simulated skin on a small image (was refused: "margin_px must be in 1 … 15; got 16")
    assert main(["capture", "--simulate", "--multiplexed", "--subject-id", "S017", "--size", "32", "--sim-motion",
                 "6", "0.3", "1", "0.5", "-o", str(tmp_path / "moving")]) == 0
    assert read_capture(tmp_path / "moving.skinps.tif").metadata.extra["simulated_motion"]["model"]["seed"] is not None
    assert main(["capture", "--simulate", "--multiplexed", "--white", "--subject-id", "S017", "-o",
                 str(tmp_path / "x")]) != 0
    assert "cannot be combined with --white" in capsys.readouterr().err


def test_moving_rig_records_the_true_pose_of_every_frame():
    """The recorded poses are those the frames were rendered in (the camera's own per-frame report), the tremor
    drawn per frame."""
    with _rig(motion=MOTION) as rig:
        poses = []
        grab = rig.camera.grab
        rig.camera.grab = lambda *a, **k: poses.append(grab(*a, **k)) or poses[-1]
        acq = rig.capture(CapturePlan(multiplexed=True)).acquisition
    record = acq.metadata.extra["simulated_motion"]
    assert len(record["track_dx_dy_rot"]) == 4 and record["model"]["seed"] == 1
    shown = np.array([f.meta["pose_dx_dy_rot"] for f in poses])
    np.testing.assert_allclose(record["track_dx_dy_rot"], shown, atol=1e-3)
    assert np.abs(shown[-1, :2]).max() > 0.5  # it did move, by about 6 px/s × 0.15 s plus breathing


def test_unmixing_with_a_calibrated_crosstalk_matrix():
    """What a real rig does: the matrix measured from frames under each colour alone (as ``skinps calibrate
    crosstalk``), not the one the simulated camera records; measured: equal to the camera's to 3 decimals, 3.67° against
    3.63° sequential."""
    from napari_skinps.calibration.exposure import crosstalk_matrix
    from napari_skinps.hardware.camera_sim import DEFAULT_SIM_CROSSTALK

    with _rig() as rig:
        seq = rig.capture(CapturePlan()).acquisition
        mux = rig.capture(CapturePlan(multiplexed=True)).acquisition
        alone = np.stack([rig.camera.expose({(0, c)}, 10_000) for c in RGB]).astype(np.float64)
        top = 2 ** rig.camera.bit_depth - 1
    X = crosstalk_matrix(alone, mask=(alone < 0.95 * top).all(axis=(0, -1)))
    np.testing.assert_allclose(X.matrix, DEFAULT_SIM_CROSSTALK.matrix, atol=0.01)
    unmixed = demultiplexed(mux, crosstalk=X)
    assert unmixed.metadata.extra["demultiplexed"]["crosstalk_from"] == "given"
    e_seq, e_mux = _mean_error(seq), _mean_error(unmixed)
    assert e_mux <= 1.5 * e_seq, (e_mux, e_seq)
