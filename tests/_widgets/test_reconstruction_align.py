"""The Reconstruction dock's "Align frames" checkbox and near-light LEDs field on a real viewer: a moving
wrinkled patch (each frame rendered from its own moved surface) is aligned, the motion reaches the report."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from qtpy.QtCore import QPoint, Qt
from test_reconstruction import _dock, _run  # the Reconstruction dock tests' helpers

from napari_skinps.io.native import write_acquisition
from napari_skinps.reconstruction.near_light import LEDS_EXTRA_KEY, led_ring, leds_to_json, write_leds_txt
from napari_skinps.reconstruction.pipeline import ReconstructionSettings
from napari_skinps.synthetic.motion import render_moving
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.skin_surface import skin_height_field
from napari_skinps.validation.metrics import angular_error_deg

N, MARGIN, PS = 96, 10, 0.04
TRACK = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 0.5], [-2.0, 4.0, -0.8], [4.0, 1.0, 0.3]])


@pytest.fixture
def moving_file(tmp_path):
    surf = skin_height_field((N + 2 * MARGIN,) * 2, pixel_size_mm=PS, seed=2, n_wrinkles=1)
    acq = render_moving(surf.height_mm, TRACK, pixel_size_mm=PS, light_dirs=light_ring(4, 40), margin_px=MARGIN,
                        channels=("red", "green", "blue"), metadata={"subject_id": "MOVE-01"})
    return write_acquisition(acq, tmp_path / "moving.skinps.tif"), acq


def _green_error(dock, acq):
    res = dock.reconstruction["green"]
    return float(np.nanmean(angular_error_deg(res.normals, acq.ground_truth.normals, res.mask)))


def test_align_checkbox_aligns_and_reports_the_motion(make_napari_viewer, qtbot, moving_file):
    path, acq = moving_file
    viewer = make_napari_viewer(show=True)
    viewer.open(path, plugin="napari-skinps")
    dock = _dock(viewer)
    assert dock.align.value is ReconstructionSettings.align is False  # the dock's default is the settings'
    assert dock.near_light.value is None and dock.near_light_note.value.startswith("distant lights")

    _run(qtbot, dock)  # not aligned
    assert dock.error.value == "", dock.error.value
    assert dock.reconstruction.parameters["alignment"] is None and "aligned" not in dock.results.value
    unaligned = _green_error(dock, acq)

    box = dock.align.native
    qtbot.mouseClick(box, Qt.MouseButton.LeftButton, pos=QPoint(8, box.height() // 2))  # on its tick box
    assert dock.align.value is True
    _run(qtbot, dock)
    assert dock.error.value == "", dock.error.value
    frames = dock.reconstruction.parameters["alignment"]["frames"]
    est = np.array([[f["dx_px"], f["dy_px"], f["rotation_deg"]] for f in frames])
    assert est[:, :2] == pytest.approx(TRACK[:, :2], abs=0.2) and est[:, 2] == pytest.approx(TRACK[:, 2], abs=0.15)
    assert re.search(r"aligned 3 frames to frame 0: largest shift 4\.\d\d px", dock.results.value)  # the report
    aligned = _green_error(dock, acq)
    assert aligned < unaligned - 2.0, (aligned, unaligned)
    # the layers show the aligned result: the border no frame sees all of is left out (NaN)
    height = viewer.layers["height green"].data
    assert np.isnan(height[:, :2]).all() and np.isfinite(height[N // 2 - 10:N // 2 + 10, N // 2 - 10:N // 2 + 10]).all()
    assert np.isfinite(height).mean() > 0.7  # 4 px shifts and 0.8° of a 96 px frame


def test_near_light_field_reaches_the_pipeline(make_napari_viewer, qtbot, moving_file, tmp_path):
    path, _ = moving_file
    viewer = make_napari_viewer(show=True)
    viewer.open(path, plugin="napari-skinps")
    dock = _dock(viewer)

    wrong = write_leds_txt(tmp_path / "three.txt", led_ring(3, distance_mm=40.0))
    dock.near_light.line_edit.native.setText(str(wrong))
    assert dock.near_light_note.value == "near light: from the file"
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is None and dock.error.value.startswith("near-light LEDs:")  # refused before any work
    assert "4" in dock.error.value and "3" in dock.error.value

    leds = write_leds_txt(tmp_path / "leds.txt", led_ring(4, distance_mm=40.0))
    dock.near_light.line_edit.native.setText(str(leds))
    _run(qtbot, dock)
    assert dock.error.value == "", dock.error.value
    rows = dock.reconstruction.parameters["near_light"]["leds_x_y_z_dx_dy_dz_mu"]
    assert len(rows) == 4 and rows[0][:3] == pytest.approx(led_ring(4, distance_mm=40.0)[0].position_mm)
    assert "near light (4 LEDs)" in dock.results.value
    assert "height green" in viewer.layers

    dock.near_light.line_edit.native.setText("")
    assert dock.near_light.value is None


def test_note_says_when_the_acquisition_carries_calibration_leds(make_napari_viewer, qtbot, moving_file, tmp_path):
    _, acq = moving_file
    md = dataclasses.replace(acq.metadata, extra={**acq.metadata.extra,
                                                  LEDS_EXTRA_KEY: leds_to_json(led_ring(4, distance_mm=40.0))})
    path = write_acquisition(acq.replace(metadata=md), tmp_path / "with_leds.skinps.tif")
    viewer = make_napari_viewer(show=True)
    viewer.open(path, plugin="napari-skinps")
    dock = _dock(viewer)
    assert dock.near_light_note.value == "near light: 4 LEDs from calibration"
