"""``skinps capture`` (issue 5 §4): the simulated rig end to end, faults and Ctrl-C keep an incomplete file."""

import numpy as np
import pytest

from napari_skinps.reconstruction import pipeline
from napari_skinps.calibration.exposure import ExposureBalance
from napari_skinps.calibration.file import Calibration, write_calibration
from napari_skinps.calibration.scale import PixelScale
from napari_skinps.cli.app import main
from napari_skinps.hardware import rig as rig_module
from napari_skinps.hardware import sequence
from napari_skinps.hardware.capture_records import IncompleteCaptureError
from napari_skinps.hardware.sequence import capture_info, read_capture

#: Requests before the first TRIGGER: ID and STATUS (connect), ALLOFF and 3 × EXPOSE (capture set-up).
BEFORE_FIRST_TRIGGER = 6


def _faulty_server(fault, after):
    class FaultyServer(rig_module.SimulatorServer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.inject(fault, count=None, after=after)

    return FaultyServer


def test_simulated_capture_writes_a_reconstructable_acquisition(tmp_path, capsys):
    out = tmp_path / "S017_forehead"
    code = main(["capture", "--simulate", "--subject-id", "S017", "--body-site", "forehead", "--size", "96",
                 "--exposure", "red=5000", "blue=9000", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "captured 12 frames in" in captured.out and "sequencing overhead" in captured.out
    assert "connected: SKINPS-LED 1.0.0-sim" in captured.err and "[ 92%] LED 3 blue: 9000 µs" in captured.err
    acq = read_capture(tmp_path / "S017_forehead.skinps.tif")
    assert acq.images.shape == (4, 96, 96, 3)
    assert acq.exposure_times_s == {"red": 0.005, "green": 0.008, "blue": 0.009}
    assert acq.metadata.subject_id == "S017" and acq.metadata.body_site == "forehead"
    errors = pipeline.evaluate(pipeline.reconstruct(acq, integrator="dct"))
    # every renderer effect on (interreflection, subsurface, specular): measured 3.53 / 2.57 / 1.99° at 96 px
    assert all(errors[c]["mean_angular_error_deg"] < 5.0 for c in acq.channels), errors


def test_white_and_a_rig_calibration(tmp_path, capsys):
    dirs = [[0.5, 0.0, 0.866], [0.0, 0.5, 0.866], [-0.5, 0.0, 0.866], [0.0, -0.5, 0.866]]
    cal = write_calibration(Calibration(light_dirs=np.asarray(dirs), pixel_scale=PixelScale(0.05, 0, 0, "ruler", {}),
                                        exposure=ExposureBalance(("red", "white"), np.ones(2),
                                                                 {"red": 0.004, "white": 0.002}, "red", 0.0)),
                            tmp_path / "rig.json")
    assert main(["capture", "--simulate", "--subject-id", "S2", "--white", "--size", "32", "-q",
                 "--calibration", str(cal), "-o", str(tmp_path / "w.skinps.tif")]) == 0
    acq = read_capture(tmp_path / "w.skinps.tif")
    assert acq.channels == ("red", "green", "blue", "white") and acq.pixel_size_mm == 0.05
    assert acq.exposure_times_s["red"] == 0.004 and acq.exposure_times_s["white"] == 0.002
    assert acq.exposure_times_s["green"] == 0.008  # not in the calibration: the default
    np.testing.assert_allclose(acq.light_dirs, np.asarray(dirs) / np.linalg.norm(dirs, axis=1)[:, None])
    assert acq.metadata.calibration == str(cal)
    # a calibration of another rig (12 light directions for 4 LEDs) is refused before any frame is taken
    twelve = write_calibration(Calibration(light_dirs=np.tile(np.asarray(dirs), (3, 1))), tmp_path / "uw.json")
    assert main(["capture", "--simulate", "--subject-id", "S3", "--size", "32", "-q", "--calibration", str(twelve),
                 "-o", str(tmp_path / "x.skinps.tif")]) == 1
    assert "12 light directions but the LED controller has 4 LEDs" in capsys.readouterr().err
    assert not (tmp_path / "x.skinps.tif").exists()


def test_fault_exits_1_and_says_where_the_incomplete_file_went(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(rig_module, "SimulatorServer", _faulty_server("garbled_reply", BEFORE_FIRST_TRIGGER + 7))
    out = tmp_path / "s.skinps.tif"
    assert main(["capture", "--simulate", "--subject-id", "S3", "--size", "32", "-q", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    kept = tmp_path / "s.incomplete.skinps.tif"
    assert "skinps: error: capture failed: LED controller on socket://" in err and "garbled reply" in err
    assert f"7 of 12 frames taken; they were kept in {kept}" in err
    assert not out.exists()
    with pytest.raises(IncompleteCaptureError):
        read_capture(kept)
    assert capture_info(read_capture(kept, allow_incomplete=True))["frames_taken"] == 7


def test_ctrl_c_exits_130_and_keeps_the_frames(tmp_path, capsys, monkeypatch):
    take = sequence._Sequence.take

    def interrupted(self, index, *args):
        if index == 3:
            raise KeyboardInterrupt
        return take(self, index, *args)

    monkeypatch.setattr(sequence._Sequence, "take", interrupted)
    assert main(["capture", "--simulate", "--subject-id", "S4", "--size", "32", "-q",
                 "-o", str(tmp_path / "c")]) == 130
    err = capsys.readouterr().err
    assert "interrupted: capture aborted (3 of 12 frames taken; they were kept in" in err
    assert capture_info(read_capture(tmp_path / "c.incomplete.skinps.tif", allow_incomplete=True))["reason"] \
        == "aborted"


def test_bad_input_writes_nothing(tmp_path, capsys):
    existing = tmp_path / "e.skinps.tif"
    existing.write_bytes(b"raw")
    assert main(["capture", "--simulate", "--subject-id", "S5", "-o", str(existing)]) == 1
    assert "refusing to overwrite" in capsys.readouterr().err and existing.read_bytes() == b"raw"
    for name in ("Jane Doe", "Doe, J.", "O'Brien", "", "-S1", "S" * 33):  # refused before the rig is opened
        assert main(["capture", "--simulate", f"--subject-id={name}", "-o", str(tmp_path / "n")]) == 1
        err = capsys.readouterr().err
        assert "subject" in err and "pseudonymous code" in err and "connecting" not in err, (name, err)
    assert main(["capture", "--port", str(tmp_path / "ttyNONE"), "--subject-id", "S6", "-q",
                 "-o", str(tmp_path / "p")]) == 1
    assert "cannot open port" in capsys.readouterr().err
    assert main(["capture", "--port", "/dev/null", "--camera", "sim", "--subject-id", "S7",
                 "-o", str(tmp_path / "q")]) == 1
    assert "needs the simulated controller" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["capture", "--simulate", "--subject-id", "S8", "--exposure", "red=-3", "-o", str(tmp_path / "r")])
    assert exit_info.value.code == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.skinps.tif"]


def _without_analyser(monkeypatch):
    """The simulated rig with the firmware's default build: no motorised analyser."""
    plain = rig_module.DeviceSimulator
    monkeypatch.setattr(rig_module, "DeviceSimulator", lambda **kw: plain(**{**kw, "analyser": False}))


def _no_operator(monkeypatch):
    def nobody(*_):
        raise AssertionError("the operator was asked to turn the analyser")

    monkeypatch.setattr("builtins.input", nobody)


@pytest.mark.parametrize("fitted, analyser, how", [(True, "motor", "motor"), (True, "auto", "motor"),
                                                   (False, "auto", "operator")],
                         ids=["motor", "auto-motor", "camera-turns-its-own"])
def test_polarised_simulated_capture_separates_the_true_specular_light(tmp_path, monkeypatch, fitted, analyser,
                                                                       how):
    """The rig's motorised analyser (or, without one, the simulated camera's own) is turned for each state with no
    prompt; eq. 5.1 on the capture recovers the renderer's own specular part."""
    from napari_skinps.hardware.camera_sim import SimulatedCamera
    from napari_skinps.polarisation.separation import separate_acquisition
    from napari_skinps.synthetic.rendering import SkinSampleSettings

    _no_operator(monkeypatch)
    if not fitted:
        _without_analyser(monkeypatch)
    out = tmp_path / "p.skinps.tif"
    assert main(["capture", "--simulate", "--polarised", "--analyser", analyser, "--subject-id", "S3",
                 "--size", "64", "-q", "-o", str(out)]) == 0
    acq = read_capture(out)
    assert acq.polariser == ("parallel",) * 4 + ("crossed",) * 4
    assert capture_info(acq)["analyser"] == how
    sep = separate_acquisition(acq)
    cam = SimulatedCamera(SkinSampleSettings(shape=(64, 64)), noise=False)
    true = {}
    for state in ("none", "parallel", "crossed"):
        cam.set_polariser(state)
        true[state] = np.stack([cam.radiance(k, "green") for k in range(4)])
    # the two analyser states add up to the unpolarised image (measured 0.77 % mean difference: the
    # Fresnel s/p split of the microfacet reflection is not exactly energy-neutral per light)
    assert np.mean(np.abs(true["parallel"] + true["crossed"] - true["none"])) < 0.01 * true["none"].mean()
    s_true = true["parallel"] - true["crossed"]
    s_meas = sep.specular[..., acq.channels.index("green")]
    r = np.corrcoef(s_meas.ravel(), s_true.ravel())[0, 1]
    assert r > 0.9, r  # measured 0.955 with 12-bit shot + read noise at 64 px (motor and camera paths alike)
    assert 0 < np.nanmean(sep.dop[..., 0]) < 0.5


def test_analyser_motor_without_one_fails_before_any_frame(tmp_path, capsys, monkeypatch):
    _no_operator(monkeypatch)
    _without_analyser(monkeypatch)
    triggers = []
    take = sequence._Sequence.take
    monkeypatch.setattr(sequence._Sequence, "take", lambda self, *a: triggers.append(a) or take(self, *a))
    assert main(["capture", "--simulate", "--polarised", "--analyser", "motor", "--subject-id", "S9",
                 "--size", "32", "-q", "-o", str(tmp_path / "m")]) == 1
    err = capsys.readouterr().err
    assert "analyser 'motor' but the LED controller on socket://" in err and "has no motorised analyser" in err
    assert triggers == [] and list(tmp_path.iterdir()) == []


def test_analyser_manual_never_uses_the_motor(tmp_path, monkeypatch):
    from napari_skinps.hardware.led_controller import LedController

    def no_motor(self, state):
        raise AssertionError(f"the motor was turned to {state} in manual mode")

    monkeypatch.setattr(LedController, "set_analyser", no_motor)
    assert main(["capture", "--simulate", "--polarised", "--analyser", "manual", "--subject-id", "S9",
                 "--size", "32", "-q", "-o", str(tmp_path / "h")]) == 0
    acq = read_capture(tmp_path / "h.skinps.tif")
    assert capture_info(acq)["analyser"] == "operator"
    # turned by hand (the simulated camera turns the device's analyser): parallel passes the specular light,
    # crossed blocks it; measured 1.08× the crossed green mean at 32 px
    green = acq.images[..., acq.channels.index("green")].astype(float)
    assert green[:4].mean() > 1.04 * green[4:].mean(), (green[:4].mean(), green[4:].mean())


def test_analyser_option_needs_a_polarised_capture(tmp_path, capsys):
    assert main(["capture", "--simulate", "--subject-id", "S9", "--analyser", "motor", "-q",
                 "-o", str(tmp_path / "a")]) == 1
    assert "add --polarised" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_old_site_spelling_and_registry_choices(tmp_path, capsys):
    from napari_skinps.hardware.camera import camera_backends
    from napari_skinps.hardware.sequence import ANALYSER_MODES

    assert main(["capture", "--simulate", "--subject-id", "S_01.b-2", "--site", "cheek", "--size", "32", "-q",
                 "-o", str(tmp_path / "c")]) == 0
    assert read_capture(tmp_path / "c.skinps.tif").metadata.body_site == "cheek"
    with pytest.raises(SystemExit):
        main(["capture", "--help"])
    usage = " ".join(capsys.readouterr().out.split())
    assert "--body-site" in usage and "--site " not in usage  # the old spelling works but is not listed
    assert "{" + ",".join(ANALYSER_MODES) + "}" in usage and ", ".join(camera_backends()) in usage
    with pytest.raises(SystemExit) as exit_info:  # an unknown camera backend is a usage error (exit 2)
        main(["capture", "--simulate", "--subject-id", "S1", "--camera", "vimba:0", "-o", str(tmp_path / "v")])
    assert exit_info.value.code == 2 and "backend must be one of" in capsys.readouterr().err
