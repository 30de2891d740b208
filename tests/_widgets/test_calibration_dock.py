"""The "Calibration" dock on a real viewer: detect a rendered chart, fit the CCM (ΔE table, corrected image),
balance exposures, measure a ruler, save; the four-corner-points path for a chart under strong perspective
(overlay, moving a corner, re-sampling); crosstalk from three layers, flat field from a white-target file;
chrome- and matte-sphere lights from the UW psmImages layers and files; pixel size from a checkerboard."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_calibration_lights import PS_MAX_RADIUS  # noqa: E402
from test_calibration_scale import checkerboard  # noqa: E402
from test_colour_checker import CAMERA, PERSPECTIVE, SHAPE, camera_view, rotated  # noqa: E402

from napari_skinps.calibration import colour_checker as cc  # noqa: E402
from napari_skinps.io import native as io  # noqa: E402
from napari_skinps._widgets.calibration import CalibrationWidget  # noqa: E402
from napari_skinps.acquisition import Acquisition  # noqa: E402
from napari_skinps.calibration.file import read_calibration  # noqa: E402
from napari_skinps.calibration.sphere import fit_sphere_mask, sphere_normals  # noqa: E402
from napari_skinps._napari.layers import acquisition_layers  # noqa: E402
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo  # noqa: E402
from napari_skinps.validation.metrics import angular_error_deg  # noqa: E402

TIMEOUT_MS = 60_000


def _click(qtbot, dock, button):
    qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value


def _chart_layer(viewer, corners, scale=(0.2, 0.2)):
    img = np.clip(camera_view(cc.render_chart(SHAPE, corners), vignette=False), 0, 1).astype(np.float32)
    return viewer.add_image(img, name="chart", rgb=True, scale=scale)


def test_dock_walks_through_chart_exposure_scale_save(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    corners = rotated(8.0)
    _chart_layer(viewer, corners)
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    assert dock.image.value is viewer.layers["chart"]

    _click(qtbot, dock, dock.detect_button)
    assert np.abs(dock.corners() - corners).max() < 1.5  # measured 0.5 px
    patches = viewer.layers["chart patches"]
    assert len(patches.data) == 24 and tuple(patches.scale) == (0.2, 0.2)

    _click(qtbot, dock, dock.fit_button)
    s = dock.chart.colour_correction.summary()
    assert s["delta_e_before_mean"] > 10 and s["delta_e_after_mean"] < 1.0, s
    assert dock.table.item(18, 0).text() == "white 9.5 (.05 D)" and float(dock.table.item(18, 2).text()) < 1.0
    assert "→" in dock.delta_e.value
    corrected = viewer.layers["chart (colour-corrected)"]
    assert corrected.rgb and corrected.data.shape == SHAPE + (3,) and tuple(corrected.scale) == (0.2, 0.2)
    after = cc.patch_statistics(corrected.data, dock.corners()).values  # the "after" image is linear sRGB
    before = cc.patch_statistics(viewer.layers["chart"].data, dock.corners()).values
    ref = cc.reference_srgb_linear()
    assert np.abs(after - ref).max() < 0.03 < np.abs(before - ref).max(), np.abs(after - ref).max()
    # fitting again updates the corrected layer in place: displayed like the chart (contrast, gamma), the user's
    # opacity kept
    chart = viewer.layers["chart"]
    chart.contrast_limits, chart.gamma, corrected.opacity = (0.0, 0.5), 0.7, 0.4
    _click(qtbot, dock, dock.fit_button)
    assert viewer.layers["chart (colour-corrected)"] is corrected and corrected.opacity == pytest.approx(0.4)
    assert tuple(corrected.contrast_limits) == pytest.approx((0.0, 0.5)) and corrected.gamma == pytest.approx(0.7)

    for w, ms in zip(dock.exposure_ms, (10.0, 10.0, 10.0)):
        w.value = ms
    qtbot.mouseClick(dock.balance_button.native, Qt.MouseButton.LeftButton)
    t = dock.calibration.exposure.exposure_times_s
    assert dock.calibration.exposure.reference_channel == "green" and t["green"] == 0.010
    assert t["blue"] > t["red"] > t["green"]  # the camera's blue is the weakest channel (gain 0.35)

    viewer.add_points(np.array([[20.0, 10.0], [10.0, 20.0]]), name="ruler")  # world = image px × 0.2: 50 px
    dock.scale.ruler_mm.value = 5.0
    qtbot.mouseClick(dock.scale.ruler_button.native, Qt.MouseButton.LeftButton)
    assert dock.calibration.pixel_size_mm == pytest.approx(5.0 / np.hypot(50, 50))

    dock.path.value = str(tmp_path / "rig.json")
    dock.device.value = "rig-7"
    qtbot.mouseClick(dock.save_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    saved = read_calibration(tmp_path / "rig.json")
    assert set(saved.steps) == {"colour_correction", "exposure", "pixel_size"} and saved.device == "rig-7"
    assert nonblank(viewer.screenshot(canvas_only=True))


def test_four_corner_points_path_for_a_tilted_chart(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    _chart_layer(viewer, PERSPECTIVE, scale=(0.2, 0.2))
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    qtbot.mouseClick(dock.sample_button.native, Qt.MouseButton.LeftButton)  # no corners yet: an empty layer
    pts = viewer.layers["chart corners"]
    assert len(pts.data) == 0 and pts.mode == "add" and tuple(pts.scale) == (0.2, 0.2)
    pts.data = PERSPECTIVE[:3]
    qtbot.mouseClick(dock.sample_button.native, Qt.MouseButton.LeftButton)
    assert "has 3 points" in dock.error.value
    pts.data = PERSPECTIVE + np.array([1.5, -1.0])  # four clicks, a pixel or two off
    qtbot.mouseClick(dock.sample_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "" and "24 patches sampled" in dock.status.value, dock.error.value
    patches = viewer.layers["chart patches"]
    assert len(patches.data) == 24 and tuple(patches.scale) == (0.2, 0.2)
    centres = np.array([p.mean(axis=0) for p in patches.data])
    ref = np.array([p.mean(axis=0) for p in cc.patch_polygons(PERSPECTIVE)])
    assert np.abs(centres - ref).max() < 2.0  # overlay within the click error of the true patch centres
    _click(qtbot, dock, dock.fit_button)
    assert dock.chart.detected is False
    assert dock.chart.colour_correction.summary()["delta_e_after_mean"] < 2.0

    moved = PERSPECTIVE.copy()
    moved[2] += (6.0, 4.0)  # the user drags the bottom-right corner: the overlay follows at once
    pts.data = moved
    dark_br = np.array([p.mean(axis=0) for p in patches.data])[23]
    assert np.linalg.norm(dark_br - ref[23]) > 2.0
    qtbot.mouseClick(dock.sample_button.native, Qt.MouseButton.LeftButton)  # re-sample at the moved corners
    assert dock.error.value == "" and np.abs(dock.corners() - moved).max() < 1e-9

    viewer.layers.remove("chart corners")  # a corners layer the user adds, in world coordinates (scale 1)
    viewer.add_points(PERSPECTIVE * 0.2, name="chart corners")
    assert np.abs(dock.corners() - PERSPECTIVE).max() < 1e-9
    _click(qtbot, dock, dock.fit_button)
    assert dock.chart.colour_correction.summary()["delta_e_after_mean"] < 2.0
    viewer.layers["chart corners"].data = PERSPECTIVE[[0, 2, 1, 3]] * 0.2  # crossed corners: a clear error
    assert "convex quadrilateral" in dock.error.value
    assert nonblank(viewer.screenshot(canvas_only=True))


def test_rig_steps_crosstalk_flat_field(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    for j, c in enumerate(("red", "green", "blue")):  # the white target under one LED colour
        viewer.add_image(np.broadcast_to(CAMERA[:, j] * 1.2, (24, 32, 3)).astype(np.float32), name=f"w {c}",
                         rgb=True)
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    for box, c in zip(dock.rig.white_layers, ("red", "green", "blue")):
        box.value = viewer.layers[f"w {c}"]
    qtbot.mouseClick(dock.rig.crosstalk_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    assert np.abs(dock.calibration.crosstalk.matrix - CAMERA / np.diag(CAMERA)).max() < 1e-6
    assert "condition number" in dock.rig.crosstalk_result.value

    rr, cc_ = np.indices((40, 48))
    gain = np.stack([1 + 0.3 * s * (cc_ / 48 - 0.5) for s in (1, -1, 0.5)])
    white = Acquisition((gain[..., None] * np.array([0.5, 0.6, 0.4]) * 50000).astype(np.uint16),
                        ("red", "green", "blue"), np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1.0]]))
    dock.rig.white.file.value = str(io.write_acquisition(white, tmp_path / "white.skinps.tif"))
    dock.rig.degree.value = 2
    _click(qtbot, dock, dock.rig.flat_button)
    ff = dock.calibration.flat_field
    assert ff.gain.shape == (3, 40, 48, 3)
    truth = gain / gain.mean(axis=(1, 2), keepdims=True)
    assert np.abs(ff.gain[..., 1] / truth - 1).max() < 1e-3  # the linear ramp is recovered
    for data, kwargs, kind in acquisition_layers(white, name="white"):  # the same from reader layers
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    dock.rig.white.layer.value = viewer.layers["white blue"]
    _click(qtbot, dock, dock.rig.flat_button)
    assert np.abs(dock.calibration.flat_field.gain - ff.gain).max() < 1e-9

    dock.path.value = str(tmp_path / "rig.json")
    qtbot.mouseClick(dock.save_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    assert set(read_calibration(tmp_path / "rig.json").steps) == {"crosstalk", "flat_field"}


def _angles_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1)))


def test_lights_from_uw_chrome_and_matte_sphere_layers(make_napari_viewer, qtbot, tmp_path, shared_data):
    uw = shared_data / "uw_psmimages"
    chrome, gray = io.load_acquisition(uw / "chrome.txt"), io.load_acquisition(uw / "gray.txt")
    viewer = make_napari_viewer(show=True)
    for acq, name in ((chrome, "chrome"), (gray, "gray")):  # as the plugin's reader opens them
        for data, kwargs, kind in acquisition_layers(acq, name=name):
            getattr(viewer, f"add_{kind}")(data, **kwargs)
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    dock.tabs.setCurrentIndex(2)

    qtbot.mouseClick(dock.lights.matte_button.native, Qt.MouseButton.LeftButton)  # nothing chosen: red error
    assert "choose an image-stack layer or an existing acquisition file" in dock.error.value
    dock.lights.chrome.layer.value = viewer.layers["chrome green"]
    dock.lights.chrome.mask.value = viewer.layers["chrome mask"]
    _click(qtbot, dock, dock.lights.chrome_button)
    err = _angles_deg(dock.calibration.light_dirs, chrome.light_dirs)
    # library test (grey): mean < 3.2°, max < 9°; measured on the green layer 3.04° / 8.52°
    assert err.mean() < 3.2 and err.max() < 9.0, err
    assert "12 directions" in dock.lights.result.value
    from_layer = dock.calibration.light_dirs

    dock.lights.chrome.layer.value = None  # the same from the file (grey)
    dock.lights.chrome.file.value = str(uw / "chrome.txt")
    _click(qtbot, dock, dock.lights.chrome_button)
    err = _angles_deg(dock.calibration.light_dirs, chrome.light_dirs)
    assert err.mean() < 3.2 and err.max() < 9.0 and _angles_deg(dock.calibration.light_dirs, from_layer).max() < 0.5

    # the real check: PS of the gray sphere with the dock's lights beats lights.txt (library test: 4.54° vs 4.70°)
    sphere = fit_sphere_mask(gray.mask)
    truth, inside = sphere_normals(sphere, gray.mask.shape, max_radius=PS_MAX_RADIUS)
    errs = [np.nanmean(angular_error_deg(nm.normals, truth, inside & gray.mask & nm.mask)) for nm in
            (photometric_stereo(gray.normalised_stack("grey"), lights, mask=gray.mask, method="lsq",
                                dark_fraction=0.05, saturated=gray.saturated("grey"), channel="grey")
             for lights in (dock.calibration.light_dirs, gray.light_dirs))]
    assert errs[0] <= errs[1] + 0.05 and errs[0] < 4.6, errs

    dock.lights.matte.layer.value = viewer.layers["gray red"]  # mask: the acquisition's own
    _click(qtbot, dock, dock.lights.matte_button)
    li = dock.calibration.light_intensities
    # library test (lights.txt): all within 5 % of 1; measured with the chrome lights 0.972-1.028
    assert li.shape == (12, 3) and dock.calibration.channels == ("red", "green", "blue")
    assert np.abs(li.mean(axis=0) - 1).max() < 1e-9 and np.abs(li - 1).max() < 0.05, li

    dock.path.value = str(tmp_path / "lights.json")
    qtbot.mouseClick(dock.save_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    saved = read_calibration(tmp_path / "lights.json")
    assert np.allclose(saved.light_dirs, dock.calibration.light_dirs) and np.allclose(saved.light_intensities, li)
    assert saved.sources["lights"]["matte"] == "gray red"
    assert nonblank(viewer.screenshot(canvas_only=True))


def test_pixel_size_from_a_checkerboard_layer(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    square_px, square_mm = 17.3, 2.0
    viewer.add_image(checkerboard(square_px=square_px, angle_deg=7.0).astype(np.float32), name="board")
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    dock.scale.board.value = viewer.layers["board"]
    dock.scale.cols.value, dock.scale.rows.value = 9, 5  # wrong count (the board has 9 × 6 inner corners)
    qtbot.mouseClick(dock.scale.board_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert "no checkerboard with 9×5 inner corners" in dock.error.value
    dock.scale.rows.value = 6
    dock.scale.square_mm.value = square_mm
    _click(qtbot, dock, dock.scale.board_button)
    expected = square_mm / square_px
    assert abs(dock.calibration.pixel_size_mm / expected - 1) < 0.005, dock.calibration.pixel_size_mm / expected
    assert dock.calibration.pixel_scale.method == "checkerboard"
    dock.path.value = str(tmp_path / "board.json")
    qtbot.mouseClick(dock.save_button.native, Qt.MouseButton.LeftButton)
    assert read_calibration(tmp_path / "board.json").pixel_size_mm == pytest.approx(dock.calibration.pixel_size_mm)
    assert nonblank(viewer.screenshot(canvas_only=True))


def test_bad_input_gives_red_errors(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    noise = np.random.default_rng(0).uniform(0.2, 0.3, (128, 128, 3)).astype(np.float32)
    viewer.add_image(noise, name="no chart", rgb=True)
    dock = CalibrationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Calibration", area="right")
    qtbot.mouseClick(dock.detect_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert "no ColorChecker found in the 128×128 image" in dock.error.value and dock.status.value == "failed"
    assert "color: #e05050" in dock.error.native.styleSheet()
    for button, message in ((dock.lights.chrome_button, "chrome sphere: choose an image-stack layer"),
                            (dock.rig.flat_button, "flat white target: choose an image-stack layer"),
                            (dock.scale.board_button, "choose the checkerboard image layer"),
                            (dock.scale.ruler_button, "add a Points layer named 'ruler'")):
        qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
        assert message in dock.error.value, dock.error.value
    stack = viewer.add_image(np.random.default_rng(1).uniform(0, 1, (3, 40, 40)).astype(np.float32), name="stack")
    dock.lights.chrome.layer.value = stack  # a plain stack without a mask
    qtbot.mouseClick(dock.lights.chrome_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert "choose a mask (Labels layer) of the chrome sphere" in dock.error.value
    dock.lights.matte.layer.value = stack  # no light directions anywhere yet
    dock.lights.matte.mask.value = viewer.add_labels(np.ones((40, 40), dtype=np.uint8), name="m")
    qtbot.mouseClick(dock.lights.matte_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert "measure the light directions first" in dock.error.value
