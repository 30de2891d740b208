"""The "Calibration" dock on the shipped sample chart photograph (detected, CCM judged against the spectral truth
the photo was rendered from), what the chart tab shows before and after a fit, and the chrome-sphere overlay
(circle and highlights in mm, directions table) on the UW psmImages chrome sphere."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt

from napari_skinps._napari.layers import acquisition_layers
from napari_skinps._widgets._calibration_lights import CIRCLE_LAYER, HIGHLIGHTS_LAYER
from napari_skinps._widgets.calibration import NO_FIT, CalibrationWidget
from napari_skinps.calibration import colour_checker as cc
from napari_skinps.calibration.colour_correction import delta_e_2000
from napari_skinps.io import native as io
from napari_skinps.synthetic.chart_photo import render_chart_photo

TIMEOUT_MS = 120_000


def _click(qtbot, dock, button):
    qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value


def test_sample_chart_photo_is_detected_and_corrected(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    viewer.open_sample("napari-skinps", "chart_photo")  # File > Open Sample
    truth = render_chart_photo()  # the same deterministic render: its corners and spectral patch colours
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    texts = [b.text for b in (dock.detect_button, dock.sample_button, dock.fit_button, dock.balance_button)]
    assert len({t.split(".")[0] for t in texts}) == len(texts), texts  # no two steps with one number
    assert dock.table.isHidden() and dock.delta_e.value == NO_FIT  # no empty rows before a fit

    _click(qtbot, dock, dock.detect_button)
    err = np.abs(dock.corners() - truth.corners).max()
    assert err < 3.0, err  # measured 2.3 px on the 1080 × 720 photo
    _click(qtbot, dock, dock.fit_button)
    assert dock.table.isVisible() and dock.table.item(0, 0).text() == "dark skin"
    assert float(dock.table.item(18, 1).text()) > 5 > float(dock.table.item(18, 2).text())
    # the corrected image against the reflectances' own linear sRGB (not the chart edition the CCM targets)
    corrected = viewer.layers["ColorChecker photo (colour-corrected)"].data
    de = delta_e_2000(cc.patch_statistics(corrected, truth.corners).values, truth.patch_srgb)
    # measured ΔE2000 mean 1.20, max 2.52 (fall-off, noise, and ~0.9 mean between chart editions); raw 15.7
    assert de.mean() < 1.6 and de.max() < 3.5, de
    raw = delta_e_2000(cc.patch_statistics(viewer.layers["ColorChecker photo"].data, truth.corners).values,
                       truth.patch_srgb)
    assert raw.mean() > 8, raw.mean()  # the raw camera colours really needed the correction


def test_chrome_sphere_overlay_and_directions(make_napari_viewer, qtbot, tmp_path, shared_data):
    uw = shared_data / "uw_psmimages"
    chrome = io.load_acquisition(uw / "chrome.txt")
    viewer = make_napari_viewer(show=True)
    for data, kwargs, kind in acquisition_layers(chrome, name="chrome"):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    ps = 0.05  # a pixel size: the overlay must follow the layer's scale (mm)
    for layer in viewer.layers:
        layer.scale = (*layer.scale[:-2], ps, ps)
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    dock.tabs.setCurrentIndex(2)
    assert not dock.lights.directions.visible
    dock.lights.chrome.layer.value = viewer.layers["chrome green"]
    dock.lights.chrome.mask.value = viewer.layers["chrome mask"]
    _click(qtbot, dock, dock.lights.chrome_button)

    circle, points = viewer.layers[CIRCLE_LAYER], viewer.layers[HIGHLIGHTS_LAYER]
    assert tuple(circle.scale) == pytest.approx((ps, ps)) and tuple(points.scale) == pytest.approx((ps, ps))
    # independent of the circle fit: the mask's centroid and the radius of a disc of its area, in mm
    rr, cc_ = np.nonzero(chrome.mask)
    centre_mm, radius_mm = np.array([rr.mean(), cc_.mean()]) * ps, np.sqrt(len(rr) / np.pi) * ps
    box_mm = circle.data[0] * ps
    assert np.abs(box_mm.mean(axis=0) - centre_mm).max() < 2 * ps
    assert abs((box_mm[:, 0].max() - box_mm[:, 0].min()) / 2 - radius_mm) < 2 * ps
    # highlights: at the centre of each image's brightest masked pixels (≥ 98 % of its peak; often saturated)
    stack = np.asarray(viewer.layers["chrome green"].data, dtype=np.float64)
    peaks = np.array([np.argwhere(chrome.mask & (im >= 0.98 * im[chrome.mask].max())).mean(axis=0) for im in stack])
    assert len(points.data) == 12
    err = np.abs(points.data * ps - peaks * ps).max()
    assert err < 3 * ps, points.data - peaks

    table = dock.lights.directions
    assert table.visible and len(table.value["data"]) == 12
    dirs = dock.calibration.light_dirs
    row = table.value["data"][0]
    assert [float(v) for v in row[:3]] == pytest.approx(dirs[0], abs=6e-4)
    assert float(row[3]) == pytest.approx(np.degrees(np.arccos(dirs[0, 2])), abs=0.06)

    # the calibration file follows the inputs: beside the chrome-sphere file once one is chosen
    dock.lights.chrome.file.value = str(uw / "chrome.txt")
    assert str(dock.path.value) == str(uw / "calibration.json")
    dock.path.value = str(tmp_path / "mine.json")  # a path of the user's own stays
    dock.lights.matte.file.value = str(uw / "gray.txt")
    assert str(dock.path.value) == str(tmp_path / "mine.json")
