"""The Calibration dock's LED tab on a real viewer: chrome-sphere layers at two known positions and a flat-target
layer rendered under known near LEDs (synthetic/near_light) → the LEDs in the table, within 1 mm and µ within
0.1 of the truth; saved into the calibration file; a missing input is a red error naming the field."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from qtpy.QtCore import Qt

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_led_calibration import POSES, RADIUS_MM, RIG, SPHERE_FIELD_MM, SPHERE_PX, _sphere_render  # noqa: E402

from napari_skinps._widgets.calibration import CalibrationWidget  # noqa: E402
from napari_skinps.calibration.file import read_calibration  # noqa: E402
from napari_skinps.synthetic.near_light import plane_height, render_near_light  # noqa: E402

TIMEOUT_MS = 120_000
PS = SPHERE_FIELD_MM / SPHERE_PX


def _errors(leds):
    return np.array([np.linalg.norm(np.subtract(a.position_mm, b.position_mm)) for a, b in zip(leds, RIG)])


def test_leds_from_sphere_and_plane_layers(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    for i, pose in enumerate(POSES[:2], 1):
        images, mask = _sphere_render(pose)
        viewer.add_image(images, name=f"sphere {i}", scale=(PS, PS))
        viewer.add_labels((mask > 0.5).astype(np.uint8), name=f"sphere {i} mask", scale=(PS, PS))
    plane = render_near_light(plane_height((SPHERE_PX,) * 2, pixel_size_mm=PS), pixel_size_mm=PS, leds=RIG)
    viewer.add_image(plane.images.mean(axis=-1), name="target", scale=(PS, PS))
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    dock.tabs.setCurrentIndex(dock.tabs.count() - 1)
    assert dock.tabs.tabText(dock.tabs.currentIndex()) == "LEDs"
    steps = dock.leds

    qtbot.mouseClick(steps.button.native, Qt.MouseButton.LeftButton)  # nothing chosen: a red error, at once
    assert "sphere at both positions" in dock.error.value and dock.worker is None

    for i, (inp, centre, pose) in enumerate(zip(steps.spheres, steps.centres, POSES), 1):
        inp.layer.value = viewer.layers[f"sphere {i}"]
        inp.mask.value = viewer.layers[f"sphere {i} mask"]
        centre.value = ", ".join(str(v) for v in pose.centre_mm)
    steps.radius.value = RADIUS_MM
    steps.plane.layer.value = viewer.layers["target"]
    steps.pixel_size.value = PS
    steps.centres[1].value = "6, five, 12"  # a typing error names the field
    qtbot.mouseClick(steps.button.native, Qt.MouseButton.LeftButton)
    assert "sphere position 2 centre (mm)" in dock.error.value and dock.worker is None
    steps.centres[1].value = ", ".join(str(v) for v in POSES[1].centre_mm)

    qtbot.mouseClick(steps.button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value
    leds = dock.calibration.leds
    assert _errors(leds).max() < 1.0 and max(abs(a.mu - b.mu) for a, b in zip(leds, RIG)) < 0.1
    assert steps.table.visible and steps.table.native.rowCount() == 4
    shown_z = [float(steps.table.native.item(r, 2).text()) for r in range(4)]
    np.testing.assert_allclose(shown_z, [led.position_mm[2] for led in RIG], atol=1.0)  # what the table shows
    col = {steps.table.native.horizontalHeaderItem(c).text(): c for c in range(steps.table.native.columnCount())}
    shown_mu = [float(steps.table.native.item(r, col["µ"]).text()) for r in range(4)]
    np.testing.assert_allclose(shown_mu, [led.mu for led in RIG], atol=0.1)
    shown_d = [float(steps.table.native.item(r, col["distance (mm)"]).text()) for r in range(4)]
    np.testing.assert_allclose(shown_d, [np.linalg.norm(led.position_mm) for led in RIG], atol=1.0)
    assert "ray miss distance" in steps.result.value and "shading rms" in steps.result.value

    dock.path.value = str(tmp_path / "leds.json")
    qtbot.mouseClick(dock.save_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    saved = read_calibration(tmp_path / "leds.json")
    assert _errors(saved.leds).max() < 1.0 and saved.sources["leds"]["spheres"][1]["from"] == "sphere 2"
