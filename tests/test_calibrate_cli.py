"""``skinps calibrate``: every step on files, each alone, updating one calibration file; apply and attach;
errors as one line and exit code 1 with nothing written."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import tifffile
from test_calibration_scale import checkerboard
from test_colour_checker import CAMERA, SHAPE, camera_view, rotated

from napari_skinps.calibration import colour_checker as cc
from napari_skinps.io import native as io
from napari_skinps.acquisition import Acquisition
from napari_skinps.calibration.file import Calibration, ensure_calibrated, read_calibration, write_calibration
from napari_skinps.cli.app import main


CORNERS = rotated(8.0)


def _tif16(path, img):
    tifffile.imwrite(path, np.round(np.clip(img, 0, 1) * 65535).astype(np.uint16))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    chart = camera_view(cc.render_chart(SHAPE, CORNERS), vignette=False)
    out = {"chart": _tif16(d / "chart.tif", chart)}
    for j, name in enumerate(("red", "green", "blue")):  # white target under one LED colour
        out[name] = _tif16(d / f"white_{name}.tif", np.broadcast_to(CAMERA[:, j] * 1.2, (32, 40, 3)))
    rr, cc_ = np.indices((48, 64))
    gain = np.stack([1 + 0.3 * s * (cc_ / 64 - 0.5) for s in (1, -1, 0.5, -0.5)])
    white = Acquisition((gain[..., None] * np.array([0.5, 0.6, 0.4]) * 50000).astype(np.uint16),
                        ("red", "green", "blue"), np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1.0]]))
    out["white"] = io.write_acquisition(white, d / "white.skinps.tif")
    out["board"] = d / "board.png"
    cv2.imwrite(str(out["board"]), np.round(np.clip(checkerboard(), 0, 1) * 255).astype(np.uint8))
    sample = Acquisition(white.images, white.channels, white.light_dirs)
    out["acq"] = io.write_acquisition(sample, d / "sample.skinps.tif")
    return out


def test_each_step_updates_one_file(files, tmp_path, capsys, shared_data):
    cal = tmp_path / "rig.json"
    base = ["calibrate"]
    assert main([*base, "chart", str(files["chart"]), "-c", str(cal), "--device", "rig-7"]) == 0
    table = capsys.readouterr().out
    assert "white 9.5" in table and "ΔE2000 before" in table
    c1 = read_calibration(cal)
    assert c1.device == "rig-7" and c1.sources["chart"]["detected"] is True
    assert np.abs(np.array(c1.sources["chart"]["corners_rc"]) - CORNERS).max() < 1.5
    # Measured: mean ΔE2000 before 15.8, after 0.17 (max 0.85: dark skin; 16-bit chart, detected corners).
    assert c1.colour_correction.summary()["delta_e_after_mean"] < 1.0
    corners = [f"{r},{c}" for r, c in CORNERS]
    assert main([*base, "exposure", str(files["chart"]), "--corners", *corners, "--exposure-ms", "10", "10", "10",
                 "-c", str(cal)]) == 0
    assert main([*base, "crosstalk", str(files["red"]), str(files["green"]), str(files["blue"]), "-c", str(cal)]) == 0
    assert main([*base, "flatfield", str(files["white"]), "--degree", "2", "-c", str(cal)]) == 0
    assert main([*base, "scale", str(files["board"]), "--checkerboard", "9x6", "--square-mm", "2", "-c", str(cal)]) == 0
    chrome = shared_data / "uw_psmimages" / "chrome.txt"
    assert main([*base, "lights", str(chrome), "-c", str(cal)]) == 0
    capsys.readouterr()
    cal_all = read_calibration(cal)
    assert set(cal_all.sources) == {"chart", "exposure", "crosstalk", "flat_field", "scale", "lights"}
    assert cal_all.device == "rig-7" and cal_all.colour_correction is not None  # earlier steps kept
    # exposures: the chart's neutral row under the camera's channel gains (0.55, 0.8, 0.35) → green reference
    t = cal_all.exposure.exposure_times_s
    assert cal_all.exposure.reference_channel == "green" and t["green"] == pytest.approx(0.010)
    assert t["blue"] / t["red"] == pytest.approx(0.55 / 0.35, rel=0.1)  # crosstalk blurs it a little
    expected = CAMERA / np.diag(CAMERA)[None, :]
    assert np.abs(cal_all.crosstalk.matrix - expected).max() < 1e-3
    assert cal_all.pixel_size_mm == pytest.approx(2.0 / 17.3, rel=0.003)
    assert cal_all.light_dirs.shape == (12, 3) and cal_all.flat_field.gain.shape == (4, 48, 64, 3)
    assert main([*base, "show", "-c", str(cal)]) == 0
    shown = capsys.readouterr().out
    assert "ΔE2000" in shown and "rig-7" in shown and "pixel size" in shown


def test_apply_and_attach(files, tmp_path, capsys):
    cal = tmp_path / "rig.json"
    assert main(["calibrate", "flatfield", str(files["white"]), "--degree", "2", "-c", str(cal)]) == 0
    assert main(["calibrate", "scale", str(files["board"]), "--ruler", "0,0", "0,100", "--distance-mm", "6.5",
                 "-c", str(cal)]) == 0
    out = tmp_path / "calibrated.skinps.tif"
    assert main(["calibrate", "apply", str(files["acq"]), "-c", str(cal), "-o", str(out)]) == 0
    acq = io.read_acquisition(out)
    assert acq.pixel_size_mm == pytest.approx(0.065)
    assert acq.metadata.extra["calibration_applied"]["steps"] == ["flat_field", "pixel_size"]
    # the flat white target, flat-fielded by its own gain maps, is flat (polynomial degree 2 fits the ramp)
    g = acq.images[..., 1]
    assert (g.std(axis=(1, 2)) / g.mean(axis=(1, 2))).max() < 1e-3
    att = tmp_path / "attached.skinps.tif"
    assert main(["calibrate", "attach", str(files["acq"]), "-c", str(cal), "-o", str(att)]) == 0
    attached = io.read_acquisition(att)
    assert attached.metadata.calibration == str(cal.resolve())
    assert ensure_calibrated(attached).pixel_size_mm == pytest.approx(0.065)
    # the raw input is never the output, not even with --overwrite
    raw = files["acq"].read_bytes()
    for step in ("attach", "apply"):
        assert main(["calibrate", step, str(files["acq"]), "-c", str(cal), "-o", str(files["acq"]),
                     "--overwrite"]) == 1
        assert "an output would replace the input" in capsys.readouterr().err
    assert files["acq"].read_bytes() == raw
    # a calibration made for another number of lights cannot be attached (it would fail only at reconstruction)
    foreign = write_calibration(Calibration(light_dirs=np.tile([[0.0, 0.0, 1.0]], (12, 1))), tmp_path / "uw.json")
    assert main(["calibrate", "attach", str(files["acq"]), "-c", str(foreign), "-o",
                 str(tmp_path / "foreign.skinps.tif")]) == 1
    assert "12 light directions but the acquisition has" in capsys.readouterr().err
    assert not (tmp_path / "foreign.skinps.tif").exists()


def test_errors_are_one_line_and_write_nothing(files, tmp_path, capsys):
    cal = tmp_path / "rig.json"
    blank = _tif16(tmp_path / "blank.tif", np.full((64, 96, 3), 0.4))
    assert main(["calibrate", "chart", str(blank), "-c", str(cal)]) == 1
    err = capsys.readouterr().err
    assert "no ColorChecker found" in err and "corners" in err and len(err.strip().splitlines()) == 1
    assert not cal.exists()
    assert main(["calibrate", "scale", str(files["board"]), "--checkerboard", "8x6", "--square-mm", "2",
                 "-c", str(cal)]) == 1
    assert "no checkerboard with 8×6" in capsys.readouterr().err and not cal.exists()
    assert main(["calibrate", "show", "-c", str(cal)]) == 1
    assert "calibration file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "napari-skinps calibration", "version": 99}))
    assert main(["calibrate", "show", "-c", str(bad)]) == 1
    assert "version 99 is not supported" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "chart", str(files["chart"]), "-c", str(cal), "--corners", "1,2", "3"])
    assert e.value.code == 2
