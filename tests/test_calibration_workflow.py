"""The calibration workflow that ``skinps calibrate`` and the "Calibration" dock both run: on synthetic spheres and a
white target whose lights, per-channel intensities and gain maps are known, the command (files → calibration
file) and the dock's worker jobs (Qt-free) each recover that truth; plus the workflow's own rules."""

from __future__ import annotations

import numpy as np
import pytest
from test_calibration_lights import LIGHTS, _angles_deg, _coverage_mask, _mirror_sphere, _true_normals

from napari_skinps._widgets._calibration_jobs import chrome_job, flat_job, matte_job
from napari_skinps.acquisition import Acquisition
from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.file import Calibration, read_calibration
from napari_skinps.calibration.workflow import ScaleSettings, linear_rgb, run_scale, save_calibration
from napari_skinps.calibration.workflow_stacks import FlatFieldSettings, LightsSettings, StackSource, run_lights
from napari_skinps.cli.app import main
from napari_skinps.io import native as io

RGB = ("red", "green", "blue")
#: true relative intensity of light k in channel c (the rig's LEDs differ per colour), before normalising
S_TRUE = 1 + 0.25 * np.sin(np.arange(len(LIGHTS))[:, None] * 1.7 + np.arange(3)[None, :])
NOMINAL = np.tile([[0.0, 0.0, 1.0]], (len(LIGHTS), 1))  # what the files claim: wrong on purpose


@pytest.fixture(scope="module")
def spheres(tmp_path_factory):
    d = tmp_path_factory.mktemp("spheres")
    mask = _coverage_mask() > 0.5
    mirror = _mirror_sphere(LIGHTS).astype(np.float32)
    chrome = Acquisition(np.repeat(mirror[..., None], 3, axis=-1), RGB, NOMINAL, mask=mask)
    n, inside = _true_normals()
    shading = np.clip(np.einsum("hwc,kc->khw", n, LIGHTS), 0, None) * inside
    albedo = np.array([0.55, 0.6, 0.4])
    matte = Acquisition((shading[..., None] * S_TRUE[:, None, None, :] * albedo).astype(np.float32), RGB, NOMINAL,
                        mask=mask)
    return io.write_acquisition(chrome, d / "chrome.skinps.tif"), io.write_acquisition(matte, d / "matte.skinps.tif")


def _file(path):
    return "file", str(path), None, None, None, None  # a StackInput spec naming a file


def _check_lights(cal):
    err = _angles_deg(cal.light_dirs, LIGHTS)
    truth = S_TRUE / S_TRUE.mean(axis=0)
    rel = cal.light_intensities / truth - 1
    # measured: directions 0.12° max from the truth; intensities within 0.11 % of it (both paths)
    assert err.max() < 0.5, err
    assert cal.channels == RGB and np.abs(rel).max() < 0.01, rel
    assert cal.sources["lights"]["matte"].endswith("matte.skinps.tif")


def test_lights_command_and_dock_jobs_recover_the_true_lights(spheres, tmp_path, capsys):
    chrome, matte = spheres
    path = tmp_path / "rig.json"
    assert main(["calibrate", "lights", str(chrome), "--matte", str(matte), "-c", str(path)]) == 0
    assert "13 directions" in capsys.readouterr().out
    _check_lights(read_calibration(path))

    res = chrome_job(_file(chrome), LightsSettings(), Calibration())  # the dock: 5a, then 5b
    assert res.result[1] is None and res.calibration.light_intensities is None
    res = matte_job(_file(matte), LightsSettings(), res.calibration)
    _check_lights(res.calibration)
    _check_lights(save_calibration(res.calibration, tmp_path / "dock.json"))


def test_new_directions_drop_old_intensities(spheres, tmp_path):
    chrome, matte = spheres
    both = run_lights(StackSource.from_acquisition(io.load_acquisition(chrome), "chrome"),
                      StackSource.from_acquisition(io.load_acquisition(matte), "matte"))
    path = tmp_path / "rig.json"
    save_calibration(both.calibration, path)
    again = run_lights(StackSource.from_acquisition(io.load_acquisition(chrome), "chrome"),
                       calibration=read_calibration(path))
    assert again.calibration.light_intensities is None  # fitted with the old directions: stale
    assert read_calibration(path).light_intensities is not None
    assert save_calibration(again.calibration, path).light_intensities is None  # also when merged into the file
    assert read_calibration(path).light_intensities is None


def test_flat_field_command_and_dock_job_recover_the_ramp(tmp_path, capsys):
    rr, cc = np.indices((40, 48))
    gain = np.stack([1 + 0.3 * s * (cc / 48 - 0.5) + 0.1 * s * (rr / 40 - 0.5) for s in (1, -1, 0.5)])
    white = Acquisition((gain[..., None] * np.array([0.5, 0.6, 0.4]) * 50000).astype(np.uint16), RGB,
                        np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1.0]]))
    path = io.write_acquisition(white, tmp_path / "white.skinps.tif")
    truth = (gain / gain.mean(axis=(1, 2), keepdims=True))[..., None]
    assert main(["calibrate", "flatfield", str(path), "--degree", "1", "-c", str(tmp_path / "rig.json")]) == 0
    capsys.readouterr()
    for ff in (read_calibration(tmp_path / "rig.json").flat_field,
               flat_job(_file(path), FlatFieldSettings(degree=1), Calibration()).result):
        assert ff.gain.shape == (3, 40, 48, 3)
        assert np.abs(ff.gain / truth - 1).max() < 2e-4  # a plane: degree 1 is exact up to 16-bit rounding


def test_workflow_refusals(spheres):
    chrome, matte = spheres
    acq = io.load_acquisition(matte)
    with pytest.raises(CalibrationError, match="no mask of the chrome sphere"):
        run_lights(StackSource.from_array(acq.normalised_stack("red"), "stack"))
    with pytest.raises(CalibrationError, match=r"matte sphere channels \('red', 'green', 'blue'\) differ"):
        run_lights(None, StackSource.from_acquisition(acq, "matte"), calibration=Calibration(channels=("green",)))
    with pytest.raises(CalibrationError, match="give the chrome sphere"):
        run_lights()
    with pytest.raises(CalibrationError, match="gaussian' needs sigma_mm"):
        flat_job(_file(matte), FlatFieldSettings(method="gaussian"), Calibration())
    with pytest.raises(CalibrationError, match="needs two"):
        run_scale(None, ScaleSettings(method="ruler"))
    with pytest.raises(CalibrationError, match=r"chart: need an RGB image, got shape \(4, 5\)"):
        linear_rgb(np.zeros((4, 5)), name="chart")
    rgb, sat = linear_rgb(np.full((2, 2, 3), 1000, np.uint16), 64.0)
    assert sat == 65535 - 64 and rgb.dtype == np.float32 and (rgb == 936).all()
