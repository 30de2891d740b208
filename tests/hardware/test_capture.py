"""Capture sequence (issue 5 §3): the simulated rig end to end, every injected fault, abort, the checks.

Every fault test captures from a noise-free simulated rig, so each frame must equal the camera's own exposure
of that LED and colour exactly: a shifted, doubled or missing frame cannot pass.
"""

import threading

import numpy as np
import pytest

from napari_skinps.reconstruction import pipeline
from napari_skinps.calibration.exposure import ExposureBalance
from napari_skinps.calibration.file import Calibration, calibration_id, write_calibration
from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.scale import PixelScale
from napari_skinps.hardware import ConnectionLost, ControllerTimeout, ProtocolError
from napari_skinps.hardware.capture_records import CaptureAborted, CaptureError, CapturePlan, IncompleteCaptureError
from napari_skinps.hardware.rig import SIMULATOR, load_capture_calibration, open_rig, parse_camera_spec
from napari_skinps.hardware.sequence import capture, capture_info, incomplete_path_for, read_capture
from napari_skinps.io.native import read_acquisition
from napari_skinps.acquisition import AcquisitionMetadata
from napari_skinps.synthetic.rendering import SkinSampleSettings

FAST = {"timeout_s": 0.2, "retries": 2, "reconnect_timeout_s": 1.0, "open_timeout_s": 1.0}
LAMBERT = SkinSampleSettings(shape=(128, 128), interreflection=False, subsurface=False, specular=False)
TINY = SkinSampleSettings(shape=(48, 48), interreflection=False, subsurface=False, specular=False)
META = AcquisitionMetadata(subject_id="S001", body_site="forehead")
#: Requests of a capture before its first TRIGGER: ALLOFF and EXPOSE for red, green, blue.
SETUP_REQUESTS = 4


def _rig(settings=TINY, *, noise=False, **options):
    return open_rig(SIMULATOR, camera="sim", sim_settings=settings, time_scale=0, controller_options=FAST,
                    camera_options={"noise": noise}, **options)


def _expected(rig, plan, frames):
    """The noise-free image each frame record must hold."""
    return [rig.camera.expose({(f.light, f.colour)}, plan.exposures_us[f.colour]) for f in frames]


def _assert_frames_exact(rig, plan, acq, frames):
    for f, want in zip(frames, _expected(rig, plan, frames)):
        np.testing.assert_array_equal(acq.images[f.light_image, ..., plan.colours.index(f.colour)], want,
                                      err_msg=f"frame {f.index} (LED {f.light} {f.colour})")


def test_full_sequence_reconstructs_within_the_measured_error(tmp_path):
    """12 frames, noise on, Lambertian skin with cast shadows → reconstruct (dct) → mean angular error vs the
    renderer's ground truth. Measured 0.52 / 0.55 / 0.55° (R/G/B); bound 1.0°."""
    with _rig(LAMBERT, noise=True) as rig:
        result = rig.capture(CapturePlan(), output=tmp_path / "s001", metadata=META)
    assert result.path == tmp_path / "s001.skinps.tif" and result.path.is_file()
    acq = read_capture(result.path)
    assert acq.images.shape == (4, 128, 128, 3) and acq.channels == ("red", "green", "blue")
    assert acq.exposure_times_s == {"red": 0.006, "green": 0.008, "blue": 0.010}
    assert acq.pixel_size_mm == LAMBERT.pixel_size_mm and acq.saturation_level == 4095
    assert acq.metadata.subject_id == "S001" and "SKINPS-LED 1.0.0-sim" in acq.metadata.device
    info = capture_info(acq)
    assert info["complete"] and info["frames_taken"] == 12 and len(info["frames"]) == 12
    assert [f["trigger_count"] for f in info["frames"]] == list(range(1, 13))
    assert info["controller"]["version"] == "1.0.0-sim" and info["camera"]["bit_depth"] == 12
    assert result.warnings == () and all(f.flags == () for f in result.frames)
    errors = pipeline.evaluate(pipeline.reconstruct(acq, integrator="dct"))
    measured = {c: errors[c]["mean_angular_error_deg"] for c in acq.channels}
    print("mean angular error, deg:", measured)
    assert all(v < 1.0 for v in measured.values()), measured


def test_frames_are_the_commanded_led_colour_and_exposure(tmp_path):
    plan = CapturePlan(exposures_us={"red": 3000, "green": 5000, "blue": 7000, "white": 1000},
                       colours=("red", "green", "blue", "white"))
    with _rig() as rig:
        result = rig.capture(plan, output=tmp_path / "w")
        _assert_frames_exact(rig, plan, result.acquisition, result.frames)
        triggers = rig.server.device.triggers
    assert [(t.index, t.colour, t.exposure_us) for t in triggers] == \
        [(i, c, plan.exposures_us[c]) for i in range(4) for c in plan.colours]
    assert result.acquisition.channels == ("red", "green", "blue", "white")
    assert [f.exposure_us for f in result.frames] == [plan.exposures_us[c] for _ in range(4) for c in plan.colours]
    # the record holds the pulse the device measured (ACT=), not the commanded time: with time_scale=0 the
    # simulator does not wait, so the two differ (no wall-clock bound: the machine may be busy)
    assert all(f.exposure_s != f.exposure_us * 1e-6 for f in result.frames)


@pytest.mark.parametrize(("fault", "error"), [("no_reply", ControllerTimeout), ("garbled_reply", ProtocolError),
                                              ("wrong_checksum", ProtocolError)])
def test_persistent_fault_keeps_exactly_the_frames_taken(tmp_path, fault, error):
    """The 6th TRIGGER never gets a valid reply (every retry hit): clear error, 5 frames kept, nothing else."""
    out = tmp_path / "s.skinps.tif"
    plan = CapturePlan()
    with _rig() as rig:
        rig.server.inject(fault, count=None, after=SETUP_REQUESTS + 5)
        with pytest.raises(CaptureError, match=r"capture failed: .*5 of 12 frames taken; they were kept in") as ei:
            rig.capture(plan, output=out)
        rig.server.clear_faults()
        assert isinstance(ei.value.cause, error) and "TRIGGER 1 B" in str(ei.value)
        kept = ei.value.incomplete_path
        assert kept == tmp_path / "s.incomplete.skinps.tif" and not out.exists()
        with pytest.raises(IncompleteCaptureError, match="5 of 12 frames"):
            read_capture(kept)
        from napari_skinps.io.native import load_acquisition

        with pytest.raises(ValueError, match="incomplete capture.*5 of 12 frames.*allow_incomplete"):
            load_acquisition(kept)  # the general reader (CLI, napari) refuses it too
        acq = read_capture(kept, allow_incomplete=True)
        info = capture_info(acq)
        assert not info["complete"] and info["frames_taken"] == 5
        assert info["taken"] == [[0, "red"], [0, "green"], [0, "blue"], [1, "red"], [1, "green"]]
        assert "INCOMPLETE" in acq.metadata.notes and error.__name__ in info["reason"]
        _assert_frames_exact(rig, plan, acq, ei.value.frames)
        assert not acq.images[1, ..., 2].any() and not acq.images[2:].any()  # not taken: zero
        assert rig.server.device.lit == frozenset()  # LEDs left off


def test_fault_before_the_first_frame_writes_nothing(tmp_path):
    with _rig() as rig:
        rig.server.inject("garbled_reply", count=None, after=SETUP_REQUESTS)
        with pytest.raises(CaptureError, match="0 of 12 frames taken; nothing was saved") as ei:
            rig.capture(CapturePlan(), output=tmp_path / "none")
    assert ei.value.incomplete_path is None and list(tmp_path.iterdir()) == []


def test_output_appearing_during_the_capture_is_not_overwritten(tmp_path):
    """Another program creates the output while the frames are taken: the complete capture is kept under the
    incomplete name (metadata says why) and the other file is left alone."""
    out = tmp_path / "race.skinps.tif"

    def progress(message, fraction):
        if message.startswith("LED 3 blue"):
            out.write_bytes(b"someone else's file")

    with _rig() as rig:
        with pytest.raises(CaptureError, match="capture complete but saving .* failed") as ei:
            rig.capture(CapturePlan(), output=out, progress=progress)
    assert out.read_bytes() == b"someone else's file"
    info = capture_info(read_capture(ei.value.incomplete_path, allow_incomplete=True))
    assert info["frames_taken"] == 12 and info["reason"].startswith("saving failed")


def test_disconnect_without_return_is_connection_lost_and_keeps_the_frames(tmp_path):
    with open_rig(SIMULATOR, camera="sim", sim_settings=TINY, time_scale=0, controller_options=FAST,
                  camera_options={"noise": False}) as rig:
        rig.server.reconnectable = False
        rig.server.inject("disconnect", after=SETUP_REQUESTS + 7)
        with pytest.raises(CaptureError, match="7 of 12 frames taken") as ei:
            rig.capture(CapturePlan(), output=tmp_path / "gone")
        assert isinstance(ei.value.cause, ConnectionLost) and "check the cable" in str(ei.value)
        assert capture_info(read_capture(ei.value.incomplete_path, allow_incomplete=True))["frames_taken"] == 7


@pytest.mark.parametrize(("fault", "discarded"), [("disconnect", 1), ("disconnect_after", 2)])
def test_reconnect_mid_sequence_discards_and_retakes_the_frame(tmp_path, fault, discarded):
    """The link drops during the 4th TRIGGER (``disconnect_after``: after the device exposed, so the resend
    exposes again — the double exposure of docs/protocol.md). The queued frames are discarded, the state is
    sent again and the frame retaken: the capture completes with every frame exact."""
    plan = CapturePlan()
    with _rig() as rig:
        rig.server.inject(fault, after=SETUP_REQUESTS + 3)
        result = rig.capture(plan, output=tmp_path / "r")
        _assert_frames_exact(rig, plan, result.acquisition, result.frames)
        assert rig.controller.reconnect_count == 1 and rig.camera.pending == 0
    assert [f.discarded for f in result.frames] == [0, 0, 0, discarded] + [0] * 8
    assert any("re-opened during LED 1 red" in w for w in result.warnings)
    assert capture_info(result.acquisition)["controller"]["reconnects"] == 1


def test_abort_mid_way_keeps_the_frames_and_never_overwrites(tmp_path):
    out = tmp_path / "a.skinps.tif"
    incomplete_path_for(out).write_bytes(b"an earlier incomplete capture")
    abort = threading.Event()
    messages = []

    def progress(message, fraction):
        messages.append(message)
        if len(messages) == 6:  # reported before frame 5 is taken
            abort.set()

    with _rig() as rig:
        with pytest.raises(CaptureAborted, match=r"capture aborted \(5 of 12 frames taken") as ei:
            rig.capture(CapturePlan(), output=out, abort=abort, progress=progress)
        assert len(rig.server.device.triggers) == 5 and rig.server.device.lit == frozenset()
    assert ei.value.incomplete_path == tmp_path / "a.incomplete-2.skinps.tif"
    assert (tmp_path / "a.incomplete.skinps.tif").read_bytes() == b"an earlier incomplete capture"
    assert capture_info(read_capture(ei.value.incomplete_path, allow_incomplete=True))["reason"] == "aborted"
    assert not out.exists()


def test_existing_output_is_refused_before_any_frame(tmp_path):
    out = tmp_path / "x.skinps.tif"
    out.write_bytes(b"raw data")
    with _rig() as rig:
        with pytest.raises(FileExistsError, match="refusing to overwrite"):
            rig.capture(CapturePlan(), output=out)
        assert rig.server.device.triggers == []
    assert out.read_bytes() == b"raw data"


def test_saturated_and_dark_frames_are_flagged(tmp_path):
    """Full scale is reached at 4 ms for a white surface; skin red (albedo 0.55) at 40 ms saturates almost every
    lit pixel, blue at 20 µs stays below 2 % of full scale."""
    plan = CapturePlan(exposures_us={"red": 40_000, "green": 8000, "blue": 20})
    with _rig() as rig:
        result = rig.capture(plan, output=tmp_path / "f")
    flags = {(f.light, f.colour): f.flags for f in result.frames}
    assert all(flags[i, "red"] == ("saturated",) for i in range(4))
    assert all(flags[i, "blue"] == ("dark",) for i in range(4))
    assert all(flags[i, "green"] == () for i in range(4))
    red = [f for f in result.frames if f.colour == "red"]
    assert all(f.saturated_fraction > 0.5 for f in red)
    assert any("shorten the red exposure" in w for w in result.warnings)
    assert any("lengthen the blue exposure" in w for w in result.warnings)
    assert capture_info(read_acquisition(result.path))["frames"][0]["flags"] == ["saturated"]


def test_polarised_capture_calls_the_hook_per_state(tmp_path):
    states = []
    plan = CapturePlan(polariser_states=("parallel", "crossed"))
    with _rig() as rig:
        result = rig.capture(plan, output=tmp_path / "p", set_polariser=states.append)
    acq = result.acquisition
    assert states == ["parallel", "crossed"] and acq.n_lights == 8
    assert acq.polariser == ("parallel",) * 4 + ("crossed",) * 4
    np.testing.assert_allclose(acq.light_dirs[:4], acq.light_dirs[4:])
    with pytest.raises(ValueError, match="need set_polariser"):
        with _rig() as rig:
            rig.capture(plan)


def test_simulated_analyser_is_reset_after_a_polarised_capture(tmp_path):
    with _rig() as rig:
        plain = rig.capture(CapturePlan()).acquisition.images
        pol = rig.capture(CapturePlan(polariser_states=("parallel", "crossed")),
                          set_polariser=rig.camera.set_polariser).acquisition.images
        assert rig.camera.polariser == "none"
        again = rig.capture(CapturePlan()).acquisition.images
    np.testing.assert_array_equal(again, plain)  # not rendered through a left-over crossed analyser
    # no specular light in TINY: each analyser state passes half of the depolarised light
    np.testing.assert_allclose(pol[:4].astype(float), plain / 2, atol=1)
    np.testing.assert_array_equal(pol[:4], pol[4:])


def _rig_calibration(tmp_path, dirs):
    """A rig calibration file (issue 6 format): lights + intensities, exposure balance, pixel size."""
    cal = Calibration(device="rig-A", channels=("red", "green", "blue"), light_dirs=np.asarray(dirs, float),
                      light_intensities=np.array([[1.0] * 3, [0.9] * 3, [1.1] * 3, [1.0] * 3]),
                      exposure=ExposureBalance(("red", "green", "blue"), np.array([1.0, 1.2, 1.5]),
                                               {"red": 0.004, "green": 0.0048, "blue": 0.006}, "red", 0.0),
                      pixel_scale=PixelScale(0.05, 0.0, 0.0, "ruler", {}))
    return write_calibration(cal, tmp_path / "rig.json")


def test_rig_calibration_gives_lights_intensities_exposures_and_is_referenced(tmp_path):
    dirs = [[0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [-0.6, 0.0, 0.8], [0.0, -0.6, 0.8]]
    path = _rig_calibration(tmp_path, dirs)
    with _rig(calibration=path) as rig:
        assert rig.exposures_us == {"red": 4000, "green": 4800, "blue": 6000}
        result = rig.capture(CapturePlan(exposures_us=rig.exposures_us), output=tmp_path / "c")
        # the scene follows the calibrated lights, so the frames are the camera's own exposures under them
        _assert_frames_exact(rig, CapturePlan(exposures_us=rig.exposures_us), result.acquisition, result.frames)
    acq = read_capture(result.path)
    assert acq.metadata.calibration == str(path)  # ensure_calibrated applies it (flat field, lights) later
    assert acq.metadata.extra["capture_calibration"]["id"] == calibration_id(path)
    assert acq.pixel_size_mm == 0.05 and acq.exposure_times_s == {"red": 0.004, "green": 0.0048, "blue": 0.006}
    np.testing.assert_allclose(acq.light_intensities[:, 0], [1.0, 0.9, 1.1, 1.0])
    np.testing.assert_allclose(acq.light_dirs, dirs)


def test_lights_from_an_earlier_acquisition_and_bad_calibrations(tmp_path):
    with _rig() as rig:
        first = rig.capture(CapturePlan(exposures_us={"red": 5000, "green": 6000, "blue": 7000}),
                            output=tmp_path / "first")
    cal = load_capture_calibration(first.path)
    assert cal.exposures_us == {"red": 5000, "green": 6000, "blue": 7000} and cal.reference == ""
    with _rig(calibration=first.path) as rig:
        acq = rig.capture(CapturePlan(exposures_us=rig.exposures_us)).acquisition
    assert acq.metadata.calibration == ""  # not a rig calibration file: only recorded as the source
    assert acq.metadata.extra["capture_calibration"]["source"] == str(first.path)
    np.testing.assert_allclose(acq.light_dirs, first.acquisition.light_dirs)
    bad = tmp_path / "bad.json"
    bad.write_text('{"light_dirs": [[0, 0, 1]]}')
    with pytest.raises(CalibrationError, match="not a napari-skinps calibration file"):
        load_capture_calibration(bad)
    other = tmp_path / "lights.txt"
    other.write_text("4\n")
    with pytest.raises(ValueError, match="expected a rig calibration .json"):
        load_capture_calibration(other)


def test_camera_specs_and_rig_errors():
    assert parse_camera_spec("sim") == ("simulated", {})
    assert parse_camera_spec("opencv:1") == ("opencv", {"device": 1})
    assert parse_camera_spec("replay:/data/run1") == ("replay", {"source": "/data/run1"})
    with pytest.raises(ValueError, match="backend must be one of"):
        parse_camera_spec("vimba9:0")
    with pytest.raises(ValueError, match="needs the simulated controller"):
        open_rig("/dev/ttyACM9", camera="sim")


def test_replay_of_a_capture_through_the_controller_reproduces_it(tmp_path):
    """The replay backend re-runs a saved capture through the (simulated) controller frame by frame."""
    with _rig() as rig:
        first = rig.capture(CapturePlan(), output=tmp_path / "orig")
    with open_rig(SIMULATOR, camera=f"replay:{first.path}", time_scale=0, controller_options=FAST) as rig:
        again = rig.capture(CapturePlan(), output=tmp_path / "again")
    np.testing.assert_array_equal(again.acquisition.images, first.acquisition.images)


#: Specular light on, so that the parallel and crossed analyser states give different images.
GLOSSY = SkinSampleSettings(shape=(48, 48), interreflection=False, subsurface=False, specular=True)


def test_motorised_analyser_turns_without_the_hook_and_is_recorded(tmp_path):
    from napari_skinps.hardware.protocol import decode_frame

    hook = []
    plan = CapturePlan(polariser_states=("parallel", "crossed"))
    with _rig(GLOSSY, sim_analyser=True) as rig:
        assert rig.controller.has_analyser and "motorised analyser" in rig.description
        result = rig.capture(plan, output=tmp_path / "m", set_polariser=hook.append)  # auto: the motor
        assert hook == []
        pol = [decode_frame(e.request).args for e in rig.server.device.log if decode_frame(e.request).verb == "POL"]
        assert pol == [("PAR",), ("CROSS",)]
        assert rig.camera.polariser == "none" and rig.server.device.analyser_state == "none"  # reset after
        acq = result.acquisition
        for f in result.frames:  # each frame: the noise-free exposure through the state the device had then
            got = acq.images[f.light_image, ..., plan.colours.index(f.colour)]
            want = rig.camera.expose({(f.light, f.colour)}, plan.exposures_us[f.colour], polariser=f.polariser)
            np.testing.assert_array_equal(got, want, err_msg=f"frame {f.index}")
        manual = rig.capture(plan, set_polariser=hook.append, analyser="manual")
        assert hook == ["parallel", "crossed"]
    par, cross = acq.images[:4].astype(float), acq.images[4:].astype(float)
    # the analyser passes the specular reflection when parallel and blocks it when crossed: measured 8.6 % more
    # green light parallel than crossed (1248 vs 1149 counts, 48 px GLOSSY)
    assert par[..., 1].mean() > 1.05 * cross[..., 1].mean(), (par[..., 1].mean(), cross[..., 1].mean())
    assert capture_info(read_acquisition(result.path))["analyser"] == "motor"
    assert capture_info(manual.acquisition)["analyser"] == "operator"


def test_an_unidentified_controller_is_identified_before_the_analyser_choice(tmp_path):
    """capture() on a controller nobody has identified yet still finds its motorised analyser (the choice used
    to read has_analyser before the ID exchange: the operator hook was called and the motor never turned)."""
    plan = CapturePlan(polariser_states=("parallel", "crossed"))
    with _rig(GLOSSY, sim_analyser=True) as rig:
        rig.controller.info = None  # as a controller constructed on a link and never identified
        hook = []
        moves = rig.server.device.analyser_moves
        result = capture(rig.controller, rig.camera, plan, light_dirs=rig.light_dirs, set_polariser=hook.append)
        assert hook == [] and rig.server.device.analyser_moves - moves >= 2
        assert rig.controller.info is not None and capture_info(result.acquisition)["analyser"] == "motor"


def test_motor_required_without_an_analyser_fails_before_any_frame(tmp_path):
    from napari_skinps.hardware import ControllerError

    plan = CapturePlan(polariser_states=("parallel", "crossed"))
    with _rig() as rig:
        with pytest.raises(ControllerError, match=r"analyser 'motor' but the LED controller .* has no motorised"):
            rig.capture(plan, output=tmp_path / "x", set_polariser=print, analyser="motor")
        with pytest.raises(ValueError, match="analyser must be one of auto, motor, manual"):
            rig.capture(plan, set_polariser=print, analyser="servo")
        assert rig.server.device.triggers == []
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fault", ["reset", "reset_unannounced"])
def test_a_device_reset_during_trigger_is_noticed_and_the_frame_retaken(tmp_path, fault):
    """Issue 15 item 3: the device restarts when the 4th TRIGGER (LED 1 red) arrives; its retry runs with the
    default 10 ms exposure and a trigger count back at 1. The whole state (exposure per colour, dies) is
    re-established and verified, the wrong frame discarded and retaken: every frame is exact and every
    frame's reported exposure is the commanded one."""
    plan = CapturePlan()
    with _rig() as rig:
        rig.server.inject(fault, after=SETUP_REQUESTS + 3)
        result = rig.capture(plan, output=tmp_path / "r")
        _assert_frames_exact(rig, plan, result.acquisition, result.frames)
        assert rig.server.device.resets >= 2 and rig.camera.pending == 0  # the connect's reset and the fault's
        red = [t.exposure_us for t in rig.server.device.triggers if t.colour == "red"]
    assert plan.exposures_us["red"] != 10_000 and red.count(10_000) <= 1  # the one default exposure: discarded
    assert [f.exposure_us for f in result.frames] == [plan.exposures_us[f.colour] for f in result.frames]
    assert any("LED 1 red" in w and ("restarted" in w or "trigger count" in w or "exposure" in w)
               for w in result.warnings), result.warnings
    assert capture_info(result.acquisition)["complete"] is True


def test_a_reset_that_keeps_coming_back_fails_into_the_incomplete_file(tmp_path):
    with _rig() as rig:
        rig.server.inject("reset_unannounced", count=None, after=SETUP_REQUESTS + 3)
        with pytest.raises(CaptureError, match="3 of 12 frames taken") as ei:
            rig.capture(CapturePlan(), output=tmp_path / "r")
        assert not (tmp_path / "r.skinps.tif").exists()
        assert capture_info(read_capture(ei.value.incomplete_path, allow_incomplete=True))["frames_taken"] == 3
