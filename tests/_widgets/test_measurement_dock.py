"""The "Wrinkles & roughness" dock on a real viewer: detect, paint/undo the labels, measure, export."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.measurement import MeasurementWidget
from napari_skinps.roughness.measurement import measure
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.roi import ROI
from napari_skinps.wrinkles.segmentation import segment_wrinkles

PX = 0.2  # mm
SHAPE = (192, 192)
TRANSLATE = (1.0, 2.0)  # mm: the labels must follow the height layer's placement
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def skin():
    return skin_surface_for(SkinSampleSettings(shape=SHAPE, pixel_size_mm=PX, seed=1))


def _add_height(viewer, height, *, px=PX, name="height green"):
    return viewer.add_image(height.astype(np.float32), name=name, scale=(px or 1.0, px or 1.0),
                            translate=TRANSLATE, colormap="viridis",
                            metadata={"skinps_kind": "height", "skinps_channel": "green", "unit": "mm",
                                      "pixel_size_mm": px})


def _dock(viewer):
    dock = MeasurementWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Wrinkles & roughness", area="right")
    return dock


def _click(qtbot, dock, button):
    qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)


def _roi_table(dock):
    t = dock.roi_table
    headers = [t.horizontalHeaderItem(c).text() for c in range(t.columnCount())]
    return headers, {t.item(r, 1).text(): [t.item(r, c).text() for c in range(t.columnCount())]
                     for r in range(t.rowCount())}


def test_detect_paint_undo_measure_export(make_napari_viewer, qtbot, skin, tmp_path):
    viewer = make_napari_viewer(show=True)
    height = _add_height(viewer, skin.height_mm)
    dock = _dock(viewer)
    assert dock.height.value is height and dock.method.value == "watershed"
    assert not dock.export_button.enabled

    _click(qtbot, dock, dock.detect_button)
    assert dock.error.value == "", dock.error.value
    labels = viewer.layers["wrinkles green"]
    assert type(labels).__name__ == "Labels" and dock.labels.value is labels
    assert tuple(labels.scale) == pytest.approx((PX, PX)) and tuple(labels.translate) == pytest.approx(TRANSLATE)
    np.testing.assert_array_equal(labels.data, segment_wrinkles(skin.height_mm, pixel_size_mm=PX))
    found = labels.data > 0
    assert labels.data.max() == skin.n_wrinkles == 3
    assert (found & skin.wrinkle_mask).sum() / skin.wrinkle_mask.sum() > 0.8  # renderer's wrinkles recovered
    # detecting again updates the same layer in place; the user's display settings stay
    labels.opacity = 0.8
    _click(qtbot, dock, dock.detect_button)
    assert viewer.layers["wrinkles green"] is labels and labels.opacity == 0.8
    assert [ly.name for ly in viewer.layers].count("wrinkles green") == 1

    # paint a stroke (one undoable step, as napari's brush does), undo it
    detected = labels.data.copy()
    labels.brush_size = 3
    with labels.block_history():
        for c in range(40, 81):
            labels.paint((150, c), 9)
    assert (labels.data == 9).sum() >= 3 * 40
    labels.undo()
    np.testing.assert_array_equal(labels.data, detected)
    # a kept edit: a new 40 px (8 mm) long wrinkle drawn by hand
    new_label = int(detected.max()) + 1
    with labels.block_history():
        for c in range(40, 81):
            labels.paint((150, c), new_label)
    edited = labels.data.copy()

    # an ROI in a Shapes layer placed like the height: its data are the height's pixels
    shapes = viewer.add_shapes([np.array([[8.0, 8.0], [8.0, 184.0], [184.0, 184.0], [184.0, 8.0]])],
                               shape_type="rectangle", name="ROIs", scale=(PX, PX), translate=TRANSLATE)
    dock.rois.value = shapes
    _click(qtbot, dock, dock.measure_button)
    assert dock.error.value == "", dock.error.value
    assert dock.export_button.enabled
    # a fractal dimension meaningless for this map is not shown as a number; the note says why
    assert "D_cube_counting not reported" in dock.notes.value and dock.notes.native.isVisible()

    direct = measure(skin.height_mm.astype(np.float32), pixel_size_mm=PX, labels=edited,
                     rois=[ROI(shapes.data[0], kind="rectangle", name="roi1")],
                     settings=dock.measurement_settings())
    headers, rows = _roi_table(dock)
    assert headers == ["group", "parameter", "unit", "roi1"]
    roi1 = direct.roi("roi1")
    # shown in the units a researcher reads: heights µm, volumes µm³/mm², lengths mm, areas mm², 1/cm²
    for name, factor, shown in (("Sa", 1e3, "µm"), ("Sq", 1e3, "µm"), ("Sdr", 1, "%"), ("Vvv", 1e9, "µm³/mm²"),
                                ("wrinkle_count", 1, "1"), ("wrinkle_total_length", 1, "mm"),
                                ("wrinkle_density", 1, "1/cm²"), ("area", 1, "mm²")):
        group, _, unit, value = rows[name]
        assert unit == shown and group == roi1.groups[name]
        assert float(value) == pytest.approx(roi1[name] * factor, rel=1e-4)
    assert 5 < float(rows["Sa"][3]) < 200  # skin Sa is tens of µm
    assert roi1["wrinkle_count"] == 4  # the 3 detected + the hand-drawn one

    features = labels.features
    np.testing.assert_array_equal(features["index"], direct.wrinkles["label"])
    for col in ("length_mm", "mean_depth_mm", "volume_mm3"):
        np.testing.assert_allclose(features[col], direct.wrinkles[col], rtol=1e-6)
    drawn = features[features["index"] == new_label].iloc[0]
    cols = np.flatnonzero((edited == new_label).any(axis=0))
    extent_mm = (cols[-1] - cols[0] + 1) * PX  # 43 px: 41 brush centres + the brush radius at both ends
    assert drawn["length_mm"] == pytest.approx(extent_mm, abs=2 * PX)  # length along the stroke's skeleton
    assert dock.wrinkle_table.rowCount() == 4
    wheaders = [dock.wrinkle_table.horizontalHeaderItem(c).text() for c in range(dock.wrinkle_table.columnCount())]
    assert {"length (mm)", "volume (mm³)", "mean depth (µm)", "max depth (µm)"} <= set(wheaders)
    assert not [h for h in wheaders if "_mm" in h]  # no header repeats its unit (``length_mm (mm)``)
    col = wheaders.index("max depth (µm)")
    row = next(r for r in range(4) if dock.wrinkle_table.item(r, 0).text() == str(new_label))
    assert float(dock.wrinkle_table.item(row, col).text()) == pytest.approx(1e3 * drawn["max_depth_mm"], rel=1e-4)

    written = dock.export(tmp_path / "study.csv")
    assert set(written) == {"csv", "json", "wrinkles"} and all(p.exists() for p in written.values())
    with open(written["csv"], newline="") as fh:
        sa = next(r for r in csv.DictReader(fh) if r["parameter"] == "Sa" and r["roi"] == "roi1")
    assert float(sa["value"]) == pytest.approx(1e3 * roi1["Sa"]) and sa["unit"] == "µm"
    doc = json.loads(written["json"].read_text())
    np.testing.assert_allclose(doc["rois"][0]["vertices_mm"], shapes.data[0] * PX)
    assert doc["wrinkles"]["n"] == 4 and doc["source"] == "height green"
    assert dock.export(tmp_path / "study.csv") is not None  # the dialog confirmed replacing the report set...
    (tmp_path / "other.json").write_text("{}")
    assert dock.export(tmp_path / "other.csv") is None  # ...but a JSON of another report is never replaced
    assert "exist" in dock.error.value and not (tmp_path / "other.csv").exists()
    assert (tmp_path / "other.json").read_text() == "{}"

    qtbot.wait(100)
    assert nonblank(viewer.screenshot(canvas_only=True, flash=False))


def test_seeds_pick_one_wrinkle(make_napari_viewer, qtbot, skin):
    viewer = make_napari_viewer()
    _add_height(viewer, skin.height_mm)
    dock = _dock(viewer)
    # a seed on the renderer's wrinkle 2 (its pixel nearest to its centroid), in world coordinates (mm)
    rr, cc = np.nonzero(skin.wrinkle_labels == 2)
    k = np.argmin(np.hypot(rr - rr.mean(), cc - cc.mean()))
    r, c = rr[k], cc[k]
    points = viewer.add_points([[r * PX + TRANSLATE[0], c * PX + TRANSLATE[1]]], name="seeds")
    dock.seeds.value = points
    _click(qtbot, dock, dock.detect_button)
    assert dock.error.value == "", dock.error.value
    lab = viewer.layers["wrinkles green"].data
    assert lab.max() == 1
    truth = skin.wrinkle_labels == 2
    assert (lab > 0)[truth].mean() > 0.8 and truth[lab > 0].mean() > 0.6


def test_bad_input_shows_clear_errors(make_napari_viewer, qtbot, skin):
    viewer = make_napari_viewer()
    dock = _dock(viewer)
    dock.detect()
    assert "no height layer" in dock.error.value
    _add_height(viewer, skin.height_mm, px=None, name="uncalibrated")
    dock.height.value = viewer.layers["uncalibrated"]
    dock.measure()
    assert "no pixel size" in dock.error.value

    height = _add_height(viewer, skin.height_mm)
    dock.height.value = height
    dock.export("unused.csv")
    assert "Measure first" in dock.error.value
    lines = viewer.add_shapes([np.array([[5.0, 5.0], [50.0, 50.0]])], shape_type="line", name="lines",
                              scale=(PX, PX), translate=TRANSLATE)
    dock.rois.value = lines
    dock.detect()
    assert "ROI layer 'lines': shape 'roi1' is a 'line'; ROIs can be: rectangle, polygon" in dock.error.value
    outside = viewer.add_shapes([np.array([[300.0, 300.0], [300.0, 350.0], [350.0, 350.0], [350.0, 300.0]])],
                                shape_type="rectangle", name="far away", scale=(PX, PX), translate=TRANSLATE)
    dock.rois.value = outside
    dock.measure()
    assert "entirely outside" in dock.error.value

    small = viewer.add_shapes([np.array([[10.0, 10.0], [10.0, 40.0], [40.0, 40.0], [40.0, 10.0]])],
                              shape_type="rectangle", name="small", scale=(PX, PX), translate=TRANSLATE)
    dock.rois.value = small
    dock.cutoff.value = 8.0  # mm, the ROI is 6 mm wide
    _click(qtbot, dock, dock.measure_button)
    # in the dock's words: its λc field, no library field name (cutoff_mm is a detection parameter), no class
    assert dock.error.value.startswith("λc = 8 mm is larger than ROI 'roi1'"), dock.error.value
    assert "cutoff_mm" not in dock.error.value and "Error" not in dock.error.value
    assert dock.status.value == "failed"
    dock.short_cutoff.value = 9.0
    dock.measure()
    assert dock.error.value == "λs = 9 mm must be smaller than λc = 8 mm"
    dock.short_cutoff.value = 0.0

    dock.cutoff.value = 0.0
    wrong = viewer.add_labels(np.zeros((10, 10), np.int32), name="other labels")
    dock.labels.value = wrong
    dock.measure()
    assert "has shape (10, 10)" in dock.error.value
    dock.param_widgets["sigmas_mm"].value = "0.1, x"
    dock.detect()
    assert dock.error.value.startswith("ridge filter scales σ (mm): expected comma-separated numbers")
    dock.param_widgets["sigmas_mm"].value = "0.12, 0.2"
    dock.param_widgets["hysteresis_fraction"].value = 0.0
    dock.detect()
    assert '"keep shallower parts down to (× minimum depth)"' in dock.error.value, dock.error.value
    assert "hysteresis_fraction" not in dock.error.value


def test_reconstructed_sample_feeds_both_docks(make_napari_viewer, qtbot, tmp_path):
    """Render → photometric stereo → the reconstruction's layers → wrinkles and profiles of its output."""
    from napari_skinps._widgets._layer_update import add_or_update_layers
    from napari_skinps._widgets.profiles import DEBOUNCE_MS, ProfilesWidget
    from napari_skinps._napari.layers import acquisition_layers, reconstruction_layers
    from napari_skinps.reconstruction.pipeline import reconstruct
    from napari_skinps.synthetic.rendering import render_skin_sample

    settings = SkinSampleSettings(shape=(128, 128), pixel_size_mm=PX, seed=1)
    truth = skin_surface_for(settings)
    acq = render_skin_sample(settings)
    rec = reconstruct(acq, channels=["red", "green"])
    viewer = make_napari_viewer()
    add_or_update_layers(viewer, acquisition_layers(acq, name="S1") + reconstruction_layers(rec))
    dock = _dock(viewer)
    assert dock.height.value is viewer.layers["height green"]  # the visible main channel
    _click(qtbot, dock, dock.detect_button)
    assert dock.error.value == "", dock.error.value
    found = viewer.layers["wrinkles green"].data > 0
    assert viewer.layers["wrinkles green"].data.max() == truth.n_wrinkles == 2
    assert (found & truth.wrinkle_mask).sum() / truth.wrinkle_mask.sum() > 0.8
    _click(qtbot, dock, dock.measure_button)
    assert dock.error.value == "" and dock.report.roi("map")["wrinkle_count"] == 2
    doc = json.loads(dock.export(tmp_path / "s1.csv")["json"].read_text())
    assert doc["metadata"]["subject_id"] == acq.metadata.subject_id == "SYNTH-0001"
    assert doc["metadata"]["body_site"] == acq.metadata.body_site

    profiles = ProfilesWidget(viewer)
    viewer.window.add_dock_widget(profiles, name="Height profiles", area="right")
    qtbot.mouseClick(profiles.add_button.native, Qt.MouseButton.LeftButton)
    viewer.layers["profiles"].add_lines(np.array([[5.0, 64.0], [122.0, 64.0]]))  # across both wrinkles
    qtbot.waitUntil(lambda: len(profiles.profiles) == 2, timeout=5 * DEBOUNCE_MS + 2000)
    assert {ly.name for _, ly, _, _ in profiles.profiles} == {"height red", "height green"}
    assert profiles.table.rowCount() == 2 and profiles.error.value == ""


def test_wrinkles_of_two_acquisitions_stay_apart(make_napari_viewer, qtbot, skin):
    """Heights owned by two acquisitions (``_layer_update.OWNER_KEY``): detecting on B never overwrites A's."""
    from napari_skinps._widgets._layer_update import OWNER_KEY

    viewer = make_napari_viewer()
    heights = {}
    for owner, name in (("A", "height green"), ("B", "height green [B]")):
        heights[owner] = _add_height(viewer, skin.height_mm, name=name)
        heights[owner].metadata = {**heights[owner].metadata, OWNER_KEY: owner}
    dock = _dock(viewer)
    for owner in ("A", "B"):
        dock.height.value = heights[owner]
        _click(qtbot, dock, dock.detect_button)
        assert dock.error.value == "", dock.error.value
    expected = segment_wrinkles(skin.height_mm, pixel_size_mm=PX)
    for owner, name in (("A", "wrinkles green"), ("B", "wrinkles green [B]")):
        layer = viewer.layers[name]
        assert layer.metadata[OWNER_KEY] == owner and layer.metadata["source_layer"] == heights[owner].name
        np.testing.assert_array_equal(layer.data, expected)
    assert dock.labels.value is viewer.layers["wrinkles green [B]"]


def test_choices_come_from_the_registries_and_defaults_from_the_settings(make_napari_viewer):
    from napari_skinps.roughness.measurement import FORM_CHOICES, MEMBERSHIP_RULES, MeasurementSettings
    from napari_skinps.wrinkles.segmentation import SEGMENTATION_METHODS

    dock = _dock(make_napari_viewer())
    assert tuple(dock.method.choices) == tuple(SEGMENTATION_METHODS)
    assert tuple(dock.form.choices) == FORM_CHOICES and set(dock.membership.choices) == set(MEMBERSHIP_RULES)
    assert dock.measurement_settings() == MeasurementSettings(segmentation_params=dock.segmentation_params())
    dock.membership.value = "overlap"
    assert dock.measurement_settings().membership == "overlap"


def _visible_rows(table) -> float:
    return table.viewport().height() / table.verticalHeader().defaultSectionSize()


@pytest.mark.parametrize("screen, rows", [((1920, 1080), 12), ((1366, 768), 6)])
def test_dock_fits_the_screen_and_the_results_get_the_space(make_napari_viewer, qtbot, skin, screen, rows):
    """Issue 16: the dock fits 1920 × 1080 and 1366 × 768 (napari's menu and status bars included), the raw
    detection parameters are folded away with labels and unit tooltips, the results table shows ≥ N rows."""
    from qtpy.QtWidgets import QApplication

    viewer = make_napari_viewer(show=True)
    _add_height(viewer, skin.height_mm)
    dock = _dock(viewer)
    window = viewer.window._qt_window
    window.showNormal()
    window.resize(*screen)
    _click(qtbot, dock, dock.measure_button)
    assert dock.error.value == "" and dock.roi_table.rowCount() > 30
    QApplication.processEvents()
    qtbot.wait(50)
    usable = screen[1] - window.menuBar().height() - window.statusBar().height()
    wrapper = dock.parentWidget()  # napari's QtViewerDockWidget (with its title bar)
    assert wrapper.minimumSizeHint().height() <= usable and dock.minimumSizeHint().height() <= usable
    assert window.height() == screen[1] and wrapper.height() <= usable  # the window did not grow past the screen
    assert _visible_rows(dock.roi_table) >= rows
    # the 14 raw segmentation parameters: collapsed, labelled in words, unit in every tooltip
    params = dock.sections["parameters"]
    assert not params.isExpanded() and dock.sections["measure"].isExpanded()
    assert dock.param_widgets["depth_threshold_mm"].label == "minimum wrinkle depth (mm)"
    assert all("Unit:" in w.tooltip for w in dock.param_widgets.values())
    assert not [w.label for w in dock.param_widgets.values() if "_" in w.label]


def test_default_height_is_the_corrected_or_the_recommended_channel(make_napari_viewer, skin):
    viewer = make_napari_viewer()
    layers = {ch: _add_height(viewer, skin.height_mm, name=f"height {ch}") for ch in ("red", "green", "blue")}
    for ch, layer in layers.items():
        layer.metadata = {**layer.metadata, "skinps_channel": ch}
        layer.visible = ch == "red"  # only the last-added red one visible: not what the dock should measure
    dock = _dock(viewer)
    assert dock.height.value is layers["blue"]  # interreflection.recommend: blue > green > white > red
    # a corrected height (the Interreflection dock's layer) is preferred as soon as it appears
    corrected = viewer.add_image(skin.height_mm.astype(np.float32), name="height corrected (segmentation)",
                                 scale=(PX, PX), metadata={"skinps_kind": "height", "skinps_channel": "corrected",
                                                           "pixel_size_mm": PX})
    assert dock.height.value is corrected
    dock.height.value = layers["green"]  # the user's pick stays
    _add_height(viewer, skin.height_mm, name="another")
    assert dock.height.value is layers["green"]
