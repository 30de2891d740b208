"""The "Reconstruction" dock on a real viewer: click Run, wait for the worker, check layers and pixels."""

from __future__ import annotations

import numpy as np
import pytest
from widget_helpers import PIXEL_SIZE_MM, nonblank
from qtpy.QtCore import Qt

from napari_skinps._widgets.reconstruction import ReconstructionWidget
from napari_skinps._napari.layers import acquisition_layers
from napari_skinps.reconstruction.photometric_stereo import PS_METHOD_CHOICES
from napari_skinps.reconstruction.pipeline import INTEGRATOR_CHOICES

TIMEOUT_MS = 60_000


def _dock(viewer):
    dock = ReconstructionWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Reconstruction", area="right")
    return dock


def _run(qtbot, dock):
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None and not dock.run_button.enabled  # running in the background
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)


def test_dock_reconstructs_the_sphere(make_napari_viewer, qtbot, sphere_file, sphere_truth):
    viewer = make_napari_viewer(show=True)
    viewer.open(sphere_file, plugin="napari-skinps")
    dock = _dock(viewer)
    acq = viewer.layers["TEST-01 red"].metadata["skinps_acquisition"]
    assert dock.acquisition.value is acq  # picked automatically
    assert [c for c, b in dock.channel_boxes.items() if b.enabled] == ["red", "green", "blue", "grey"]
    assert dock.selected_channels() == ["red", "green", "blue"]
    assert tuple(dock.integrator.choices) == INTEGRATOR_CHOICES and dock.integrator.value == "auto"
    assert tuple(dock.ps_method.choices) == PS_METHOD_CHOICES and dock.ps_method.value == "lsq"
    dock.channel_boxes["blue"].native.setChecked(False)

    _run(qtbot, dock)
    assert dock.error.value == "", dock.error.value
    assert dock.progress.value == 100
    assert "red:" in dock.results.value and "mean angular error" in dock.results.value
    assert dock.reconstruction["red"].integrator == "lsq"  # "auto" on the sphere's partial mask

    _, height_mm, mask = sphere_truth
    for ch in ("red", "green"):
        layer = viewer.layers[f"height {ch}"]
        assert tuple(layer.scale) == pytest.approx((PIXEL_SIZE_MM, PIXEL_SIZE_MM))
        assert layer.metadata["unit"] == "mm" and layer.metadata["skinps_channel"] == ch
        h = layer.data
        valid = np.isfinite(h)
        # PS needs 3 lit lights: a few rim pixels of the 4-light sphere see only 2 and stay NaN
        assert not valid[~mask].any() and valid[mask].mean() > 0.99
        resid = (h[valid] - h[valid].mean()) - (height_mm[valid] - height_mm[valid].mean())
        assert np.sqrt(np.mean(resid**2)) < 0.05  # mm, on a 2.9 mm high hemisphere
    assert "height blue" not in viewer.layers
    assert "surface" not in viewer.layers  # shown in 3D only (it would stretch the light slider in 2D)
    viewer.dims.ndisplay = 3
    surface = viewer.layers["surface"]
    assert type(surface).__name__ == "Surface" and not np.isnan(surface.vertices).any() and surface.visible
    assert len(surface.vertices) == np.isfinite(viewer.layers["height green"].data).sum()
    viewer.dims.ndisplay = 2

    # a second run replaces the data of the same layers instead of adding new ones
    n_layers = len(viewer.layers)
    old = viewer.layers["height red"].data
    dock.integrator.value = "fft"
    dock.ps_method.value = "robust"
    _run(qtbot, dock)
    assert dock.reconstruction["red"].integrator == "fft"
    assert dock.reconstruction.parameters["ps_method"] == "robust"  # the combo reaches the pipeline
    assert len(viewer.layers) == n_layers
    assert viewer.layers["height red"].data is not old
    assert "waited" in dock.results.value and dock.timings["wall"] >= dock.timings["worker"] > 0

    qtbot.wait(100)
    shot = viewer.screenshot(canvas_only=False, flash=False)
    assert nonblank(shot)


def test_the_first_picture_drawn_is_the_final_one(make_napari_viewer, qtbot, sphere_file):
    """Only what makes the picture is drawn before the wait ends (issue 14); the visible layers under it and the
    hidden ones follow. That first draw must already be what the user gets: the relief, over the albedo where
    the sphere's mask leaves pixels out (the relief is transparent there)."""
    viewer = make_napari_viewer(show=True)
    viewer.open(sphere_file, plugin="napari-skinps")
    viewer.window._qt_window.resize(1600, 900)
    dock = _dock(viewer)
    dock.setFixedWidth(700)  # the summary's lines would widen the dock, and narrow the canvas, meanwhile
    acquisition = [ly.name for ly in viewer.layers]
    first = {}
    on_drawn = dock._on_drawn

    def grab_then_go_on():  # the moment the dock times as the end of the wait
        first["names"] = [ly.name for ly in viewer.layers if ly.name not in acquisition]
        first["shot"] = viewer.screenshot(canvas_only=True, flash=False)
        on_drawn()

    def grab_all():  # every layer added; the errors' longer summary (which may widen the dock) not yet shown
        first["all"] = viewer.screenshot(canvas_only=True, flash=False)

    dock._on_drawn = grab_then_go_on
    on_evaluated = dock._on_evaluated
    dock._on_evaluated = lambda errors: (grab_all(), on_evaluated(errors))
    _run(qtbot, dock)
    assert dock.error.value == "", dock.error.value
    main = viewer.layers[-1].metadata["skinps_channel"]
    names = [ly.name for ly in viewer.layers if ly.name not in acquisition]
    assert first["names"] == ["albedo", f"relief {main}"]  # the rest came after the draw
    # the list as before the split: albedo, the hidden layers, the main height, the relief on top
    assert names[0] == "albedo" and names[-2:] == [f"height {main}", f"relief {main}"]
    assert sorted(names[1:-2]) == sorted([f"normals {c}" for c in ("red", "green", "blue")]
                                         + [f"height {c}" for c in ("red", "green", "blue") if c != main])
    assert {ly.name for ly in viewer.layers if ly.visible} == set(acquisition[:3]) | {
        "albedo", f"height {main}", f"relief {main}"}
    assert "picture drawn" in dock.results.value and "all layers in" in dock.results.value
    final = first["all"]
    assert nonblank(final) and first["shot"].shape == final.shape
    assert np.abs(first["shot"].astype(int) - final.astype(int)).max() <= 1


def test_dock_shows_errors_without_raising(make_napari_viewer, qtbot, two_light_acq):
    viewer = make_napari_viewer()
    for data, kwargs, kind in acquisition_layers(two_light_acq, name="two"):
        viewer._add_layer_from_data(data, kwargs, kind)
    dock = _dock(viewer)
    _run(qtbot, dock)
    assert dock.error.value and "3" in dock.error.value, dock.error.value
    assert dock.status.value == "failed"
    assert not any(ly.name.startswith("height") for ly in viewer.layers)
    assert dock.run_button.enabled  # ready again

    for box in dock.channel_boxes.values():
        box.value = False
    dock.run()
    assert "tick at least one channel" in dock.error.value


def test_cancel_stops_the_run_and_changes_nothing(make_napari_viewer, qtbot, sphere_acq, monkeypatch):
    viewer = make_napari_viewer()
    for data, kwargs, kind in acquisition_layers(sphere_acq, name="sphere"):
        viewer._add_layer_from_data(data, kwargs, kind)
    dock = _dock(viewer)
    n_layers = len(viewer.layers)
    reports = []

    def press_cancel_at_first_report(message, fraction):  # the user clicks Cancel while it runs
        reports.append(message)
        dock._cancel.set()

    monkeypatch.setattr(dock, "_report", press_cancel_at_first_report)
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.cancel_button.enabled
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert len(reports) == 1  # stopped at the next step boundary
    assert dock.status.value.startswith("cancelled") and dock.error.value == ""
    assert len(viewer.layers) == n_layers and dock.reconstruction is None
    assert dock.run_button.enabled and not dock.cancel_button.enabled
    monkeypatch.undo()
    _run(qtbot, dock)  # a new run after a cancel works
    assert "height red" in viewer.layers


def test_two_acquisitions_keep_their_own_result_layers(make_napari_viewer, qtbot, sphere_acq):
    viewer = make_napari_viewer()
    other = sphere_acq.replace(images=(sphere_acq.images // 2).astype(sphere_acq.images.dtype))
    for acq, name in ((sphere_acq, "S01"), (other, "S02")):
        for data, kwargs, kind in acquisition_layers(acq, name=name):
            viewer._add_layer_from_data(data, kwargs, kind)
    dock = _dock(viewer)
    labels = {label: acq for label, acq in dock._acquisition_choices()}
    assert set(labels) == {"S01", "S02"}
    dock.acquisition.value = labels["S01"]
    _run(qtbot, dock)
    first = viewer.layers["height red"].data.copy()
    n_layers = len(viewer.layers)
    dock.acquisition.value = labels["S02"]
    _run(qtbot, dock)
    assert viewer.layers["height red"].metadata["skinps_owner"] == "S01"
    np.testing.assert_array_equal(viewer.layers["height red"].data, first)  # S01's result kept
    second = viewer.layers["height red [S02]"]
    assert second.metadata["skinps_owner"] == "S02" and tuple(second.scale) == pytest.approx((PIXEL_SIZE_MM,) * 2)
    added = len(viewer.layers) - n_layers
    assert added > 0
    dock.acquisition.value = labels["S02"]
    _run(qtbot, dock)  # a re-run of S02 updates its own layers
    assert len(viewer.layers) == n_layers + added


def test_open_file_button_loads_through_io(make_napari_viewer, qtbot, monkeypatch, sphere_file):
    from qtpy.QtWidgets import QFileDialog

    viewer = make_napari_viewer()
    dock = _dock(viewer)
    assert dock.acquisition.value is None and not dock.run_button.enabled
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(sphere_file), ""))
    qtbot.mouseClick(dock.open_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None and "TEST-01 red" in viewer.layers, timeout=TIMEOUT_MS)
    assert dock.acquisition.value is viewer.layers["TEST-01 red"].metadata["skinps_acquisition"]
    assert dock.run_button.enabled


def test_3d_view_opens_and_closes_with_the_viewer(make_napari_viewer, qtbot, sphere_acq):
    from napari_skinps._napari.layers import reconstruction_layers
    from napari_skinps.reconstruction.pipeline import reconstruct

    viewer = make_napari_viewer(show=True, strict_qt="raise")
    dock = _dock(viewer)
    qtbot.mouseClick(dock.view3d_button.native, Qt.MouseButton.LeftButton)
    assert "no height layer" in dock.error.value

    for data, kwargs, kind in reconstruction_layers(reconstruct(sphere_acq, channels=["green"])):
        viewer._add_layer_from_data(data, kwargs, kind)
    qtbot.mouseClick(dock.view3d_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    (plotter,) = dock.windows3d.plotters
    window = plotter.app_window
    qtbot.waitUntil(window.isVisible, timeout=5000)
    assert plotter.mesh.n_points == np.isfinite(viewer.layers["height green"].data).sum()
    assert nonblank(plotter.screenshot(return_img=True))
    renderer = plotter.renderer  # the scale: an orientation widget and the bounding box with mm ticks
    assert renderer.axes_widget is not None and renderer.axes_widget.GetEnabled()
    bounds = renderer.cube_axes_actor
    assert bounds is not None and bounds.GetVisibility()
    assert bounds.x_title == "x (mm)" and bounds.z_title.startswith("z (mm)")
    cols = np.nonzero(np.isfinite(viewer.layers["height green"].data).any(axis=0))[0]
    lo, hi = bounds.GetBounds()[0:2]
    assert hi - lo == pytest.approx((cols.max() - cols.min()) * PIXEL_SIZE_MM, rel=0.02)  # the sphere's width, mm

    viewer.close()
    qtbot.wait(50)
    assert dock.windows3d.plotters == []
    assert plotter._closed


def test_3d_view_closes_when_the_dock_is_removed(make_napari_viewer, qtbot, sphere_acq):
    from napari_skinps._napari.layers import reconstruction_layers
    from napari_skinps.reconstruction.pipeline import reconstruct

    viewer = make_napari_viewer(show=True, strict_qt="raise")
    dock = _dock(viewer)
    for data, kwargs, kind in reconstruction_layers(reconstruct(sphere_acq, channels=["red"])):
        viewer._add_layer_from_data(data, kwargs, kind)
    viewer.layers.selection.active = viewer.layers["height red"]
    qtbot.mouseClick(dock.view3d_button.native, Qt.MouseButton.LeftButton)
    (plotter,) = dock.windows3d.plotters
    assert "height red" in plotter.app_window.windowTitle()
    viewer.window.remove_dock_widget(dock)
    qtbot.wait(50)
    assert dock.windows3d.plotters == [] and plotter._closed
    dock.deleteLater()
    qtbot.wait(50)


def _scale_bar_text(viewer) -> str:
    """What napari's scale bar draws (its vispy text node)."""
    overlay = viewer.canvas.overlays.scale_bar if hasattr(viewer, "canvas") else viewer.scale_bar
    (visual,) = viewer.window._qt_viewer.canvas._viewer_overlay_to_visual[overlay]
    return visual.node.text.text if overlay.visible else ""


def test_sample_shows_the_relief_in_mm_and_the_surface_in_3d(make_napari_viewer, qtbot):
    """The bundled forehead sample as a user gets it after Run (issue 16 items 3, 7, 8, 12)."""
    from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

    viewer = make_napari_viewer(show=True)
    viewer.window._qt_window.resize(1920, 1080)
    viewer.open_sample("napari-skinps", "skin_forehead")
    dock = _dock(viewer)
    acq = dock.acquisition.value
    light_range = viewer.dims.range[0]
    assert (light_range.start, light_range.stop) == (0, acq.n_lights - 1)
    _run(qtbot, dock)
    assert dock.error.value == "", dock.error.value
    assert "mean angular error" in dock.results.value and "waited" in dock.results.value

    # item 12: the light slider still runs over the lights only
    assert viewer.dims.range[0] == light_range and "surface" not in viewer.layers
    # item 7: the least biased channel (blue) is shown, as its form-removed relief on top
    visible = {ly.name for ly in viewer.layers if ly.visible}
    assert visible == {f"SYNTH-0001 {c}" for c in acq.channels} | {"albedo", "height blue", "relief blue"}
    assert viewer.layers[-1].name == "relief blue"
    relief = viewer.layers["relief blue"]
    lo, hi = relief.contrast_limits
    assert lo == -hi and 50 < hi < 300  # µm: the deepest wrinkles (up to 250 µm) saturate, not the form
    assert relief.colormap.name == "coolwarm" and relief.metadata["unit"] == "µm"
    truth = skin_surface_for(SkinSampleSettings())  # the renderer's own layers of the sample's surface
    true_relief = 1e3 * (truth.microrelief_mm + truth.wrinkles_mm)  # µm, RMS 27 µm
    true_relief -= true_relief.mean()
    shown = relief.data - np.nanmean(relief.data)
    # the pattern is the wrinkles' and lines' (measured r = 0.93), not the form's
    assert np.corrcoef(shown.ravel(), true_relief.ravel())[0, 1] > 0.85
    # its size too, less the channel's flattening by interreflection and subsurface scattering (thesis Ch. 4:
    # the wrinkles of every channel are too shallow; measured 0.76 of the truth for blue on this sample)
    rms = float(np.sqrt(np.nanmean(shown**2)))
    assert 0.6 * np.std(true_relief) < rms < 1.1 * np.std(true_relief)
    assert 1e3 * np.std(truth.form_mm) > 15 * rms  # the form (590 µm RMS) is gone
    # item 8: every layer in mm, so the scale bar reads mm
    for layer in viewer.layers:
        assert {str(u) for u in layer.units} == {"millimeter"}, layer.name
        assert tuple(layer.scale[-2:]) == pytest.approx((acq.pixel_size_mm,) * 2), layer.name
    qtbot.wait(50)
    assert _scale_bar_text(viewer).endswith("mm")

    # item 3: 3D shows the surface alone, tilted, shaded; 2D gets its layers back
    viewer.dims.ndisplay = 3
    qtbot.wait(200)
    assert [ly.name for ly in viewer.layers if ly.visible] == ["surface"]
    assert viewer.layers["surface"].metadata["skinps_channel"] == "blue"
    assert _scale_bar_text(viewer).endswith("mm")
    shot = viewer.screenshot(canvas_only=True, flash=False)
    assert nonblank(shot, min_colours=1000)
    viewer.dims.ndisplay = 2
    assert "surface" not in viewer.layers and {ly.name for ly in viewer.layers if ly.visible} == visible
    assert viewer.dims.range[0] == light_range
