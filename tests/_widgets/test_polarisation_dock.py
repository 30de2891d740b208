"""The "Polarisation" dock on a real viewer: separate, Umov table from a Shapes layer, shape from specular."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets._coords import shapes_rois
from napari_skinps._widgets.polarisation import PolarisationWidget
from napari_skinps._napari.layers import acquisition_layers
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised
from napari_skinps.polarisation.umov import dop_table
from napari_skinps.roi import roi_masks

PS = 0.05
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def render():
    n = 64
    y, x = np.mgrid[0:n, 0:n] * PS
    h = (0.06 * np.sin(2 * np.pi * x / 1.6) * np.sin(2 * np.pi * y / 1.3)).astype(np.float32)
    return render_polarised(h, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), bit_depth=16, exposure=1.5,
                            seed=1)


def _click(qtbot, dock, button):
    qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value


def test_separate_table_and_shape(make_napari_viewer, qtbot, render):
    viewer = make_napari_viewer(show=True)
    for data, kwargs, kind in acquisition_layers(render.acquisition, name="pol"):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    # two regions drawn in world coordinates (mm): left and right halves
    viewer.add_shapes([np.array([[0, 0], [3.2, 1.6]]), np.array([[0, 1.6], [3.2, 3.2]])],
                      shape_type="rectangle", name="regions", features={"name": ["left", "right"]})
    dock = PolarisationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Polarisation", area="right")
    dock.rois.value = viewer.layers["regions"]
    assert dock.acquisition.value is render.acquisition and not dock.shape_button.enabled
    _click(qtbot, dock, dock.separate_button)
    spec = viewer.layers["specular red"]
    assert spec.data.shape == (4, 64, 64) and tuple(spec.scale[-2:]) == pytest.approx((PS, PS))
    dop = viewer.layers["DOP blue"].data
    assert np.nanmin(dop) >= 0 and np.nanmax(dop) <= 1
    assert np.nanmean(dop) > np.nanmean(viewer.layers["DOP red"].data)
    scale = 65535 * 1.5
    assert abs(spec.data.mean() / (scale * render.specular[..., 0].mean()) - 1) < 0.1
    table = dock.table.value
    assert len(table["data"]) == 4 * 2 and tuple(table["columns"][-3:]) == ("red", "green", "blue")
    assert {row[2] for row in table["data"]} == {"left", "right"}
    assert "albedo" in dock.fit_label.value and dock.shape_button.enabled
    dock.channel.value = "red"
    _click(qtbot, dock, dock.shape_button)
    h_layer = viewer.layers["height specular (torrance_sparrow) red"]
    assert tuple(h_layer.scale) == pytest.approx((PS, PS)) and h_layer.data.dtype == np.float32
    h = h_layer.data
    gt = render.acquisition.ground_truth.height_mm
    assert np.corrcoef(h[4:-4, 4:-4].ravel(), gt[4:-4, 4:-4].ravel())[0, 1] > 0.9
    shot = viewer.screenshot(canvas_only=True)
    assert nonblank(shot, min_colours=20)


def test_lobe_from_a_fit_and_from_a_specular_table(make_napari_viewer, qtbot, render, tmp_path):
    from napari_skinps.reflectance import TorranceSparrowParams
    from napari_skinps.polarisation.skin_specular import specular_table_from_fits, write_specular_table

    viewer = make_napari_viewer(show=True)
    for data, kwargs, kind in acquisition_layers(render.acquisition, name="pol"):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    dock = PolarisationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Polarisation", area="right")
    _click(qtbot, dock, dock.separate_button)
    dock.channel.value = "red"
    assert dock.lobe.visible and not dock.table_file.visible
    dock.lobe.value = "fit"
    _click(qtbot, dock, dock.shape_button)
    gt = render.acquisition.ground_truth.height_mm
    h = viewer.layers["height specular (torrance_sparrow) red"].data
    assert np.corrcoef(h[4:-4, 4:-4].ravel(), gt[4:-4, 4:-4].ravel())[0, 1] > 0.9
    # a table row: the skin types of the file are offered
    table = specular_table_from_fits([TorranceSparrowParams(rho_s=0.15, m=0.35)] * 2 +
                                     [TorranceSparrowParams(rho_s=0.4, m=0.2)], ["II", "II", "V"], source="test")
    path = write_specular_table(table, tmp_path / "lobes.csv")
    dock.lobe.value = "table"
    assert dock.table_file.visible and dock.skin_type.visible
    qtbot.mouseClick(dock.shape_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is None and "choose a specular table" in dock.error.value
    dock.table_file.value = path
    assert list(dock.skin_type.choices) == ["II", "V"]
    dock.skin_type.value = "II"
    dock.error.value = ""
    _click(qtbot, dock, dock.shape_button)
    h2 = viewer.layers["height specular (torrance_sparrow) red"].data
    assert np.corrcoef(h2[4:-4, 4:-4].ravel(), gt[4:-4, 4:-4].ravel())[0, 1] > 0.9
    dock.model.value = "ward"
    assert not dock.lobe.visible and not dock.table_file.visible
    # the CLI's lights option, which the dock used to drop, and the integrator: the thesis mode runs too
    dock.lights.value, dock.integrator.value = "max", "lsq"
    _click(qtbot, dock, dock.shape_button)
    h3 = viewer.layers["height specular (ward) red"].data
    assert np.corrcoef(h3[4:-4, 4:-4].ravel(), gt[4:-4, 4:-4].ravel())[0, 1] > 0.8
    assert dock.shape_result.shape.model == "ward"


def test_choices_from_the_registries_and_defaults_from_the_settings(make_napari_viewer):
    from napari_skinps.polarisation.specular_shape import LIGHT_MODES, SPECULAR_MODELS
    from napari_skinps.polarisation.workflow import LOBE_SOURCES, PolarisationSettings
    from napari_skinps.reconstruction.integration import INTEGRATORS

    dock = PolarisationWidget(make_napari_viewer())
    d = PolarisationSettings()
    assert list(dock.model.choices) == list(SPECULAR_MODELS) and dock.model.value == d.model
    assert list(dock.lobe.choices) == list(LOBE_SOURCES) and dock.lobe.value == d.lobe
    assert list(dock.lights.choices) == list(LIGHT_MODES) and dock.lights.value == d.lights
    assert list(dock.integrator.choices) == sorted(INTEGRATORS) and dock.integrator.value == d.integrator


def test_rois_follow_translated_layers(make_napari_viewer, qtbot, render):
    """Acquisition placed at (1, 2) mm, regions on their own Shapes layer (pixel data, same scale/translate)."""
    viewer = make_napari_viewer()
    offset = (1.0, 2.0)  # mm
    for data, kwargs, kind in acquisition_layers(render.acquisition, name="pol"):
        getattr(viewer, f"add_{kind}")(data, translate=(0.0,) * (np.ndim(data) - 2 - kwargs.get("rgb", False))
                                       + offset, **kwargs)
    left, right = np.array([[0, 0], [63, 31]]), np.array([[10, 32], [50, 63]])  # pixels of the acquisition
    viewer.add_shapes([left, right], shape_type="rectangle", name="regions", scale=(PS, PS), translate=offset,
                      features={"name": ["left", "right"]})
    image = viewer.layers["pol red"]
    masks, warnings = roi_masks(shapes_rois(viewer.layers["regions"], image), render.acquisition.shape)
    assert warnings == [] and masks["left"].sum() == 64 * 32 and masks["right"].sum() == 41 * 32
    assert masks["left"][:, :32].all() and masks["right"][10:51, 32:].all()
    dock = PolarisationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Polarisation", area="right")
    dock.rois.value = viewer.layers["regions"]
    _click(qtbot, dock, dock.separate_button)
    expected = {(r.light, r.region, r.channel): r.mean for r in dop_table(dock.separation, rois=masks)}
    got = {(r.light, r.region, r.channel): r.mean for r in dock.rows}
    assert got.keys() == expected.keys() and len(got) == 4 * 2 * 3
    assert all(got[k] == pytest.approx(v, rel=1e-12) for k, v in expected.items())
    for name in ("specular red", "DOP green"):  # results overlay the translated acquisition
        assert tuple(viewer.layers[name].translate[-2:]) == offset
        assert tuple(viewer.layers[name].scale[-2:]) == pytest.approx((PS, PS))
    # drawn in world mm on an untranslated Shapes layer, the same rectangle gives the same mask
    world = viewer.add_shapes([left * PS + offset], shape_type="rectangle", name="world")
    np.testing.assert_array_equal(roi_masks(shapes_rois(world, image), render.acquisition.shape)[0]["roi1"],
                                  masks["left"])
    # bad regions: a clear error, no worker
    far = viewer.add_shapes([np.array([[100.0, 100.0], [120.0, 120.0]])], shape_type="rectangle", name="far")
    dock.rois.value = far
    dock.separate()
    assert "entirely outside" in dock.error.value and dock.worker is None
    dock.rois.value = viewer.add_shapes([left * PS + offset], shape_type="ellipse", name="ellipse")
    dock.separate()
    assert "'ellipse'" in dock.error.value and "ROIs can be: rectangle, polygon" in dock.error.value
    assert dock.worker is None


def test_no_polarised_acquisition(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    dock = PolarisationWidget(viewer)
    qtbot.mouseClick(dock.separate_button.native, Qt.MouseButton.LeftButton)
    assert "no acquisition with polariser states" in dock.error.value and dock.worker is None


def test_measurement_and_polarisation_docks_read_the_same_rois(make_napari_viewer, qtbot, render):
    """One Shapes layer, two docks: the same ROI names, pixels and refusals (``_coords.shapes_rois``)."""
    from napari_skinps._widgets.measurement import MeasurementWidget

    viewer = make_napari_viewer(show=True)
    offset = (1.0, 2.0)  # mm: acquisition, height and regions all placed there
    for data, kwargs, kind in acquisition_layers(render.acquisition, name="pol"):
        getattr(viewer, f"add_{kind}")(data, translate=(0.0,) * (np.ndim(data) - 2 - kwargs.get("rgb", False))
                                       + offset, **kwargs)
    viewer.add_image(np.zeros(render.acquisition.shape, np.float32), name="height", scale=(PS, PS), translate=offset,
                     metadata={"skinps_kind": "height", "pixel_size_mm": PS})
    rect, poly = np.array([[0, 0], [63, 31]]), np.array([[10, 40], [10, 60], [30, 60], [30, 40]])  # pixels
    # the second shape has a blank name: it is named by position, like a layer without the feature
    regions = viewer.add_shapes([rect, poly], shape_type=["rectangle", "polygon"], name="regions", scale=(PS, PS),
                                translate=offset, features={"name": ["left", ""]})
    measuring = MeasurementWidget(viewer)
    polarising = PolarisationWidget(viewer)
    for dock, title in ((measuring, "Wrinkles & roughness"), (polarising, "Polarisation")):
        viewer.window.add_dock_widget(dock, name=title, area="right")
        dock.rois.value = regions
    _click(qtbot, polarising, polarising.separate_button)
    got = {"measurement": measuring._inputs()[2], "polarisation": list(polarising.result.rois)}
    for dock, rois in got.items():
        assert [(r.name, r.kind) for r in rois] == [("left", "rectangle"), ("roi2", "polygon")], dock
        masks, warnings = roi_masks(rois, render.acquisition.shape)
        assert warnings == [], dock
        # independent truth: pixel centres inside the drawn rectangles, edges included
        assert masks["left"].sum() == 64 * 32 and masks["left"][:, :32].all(), dock
        assert masks["roi2"].sum() == 21 * 21 and masks["roi2"][10:31, 40:61].all(), dock
    assert {row[2] for row in polarising.table.value["data"]} == {"left", "roi2"}

    # a layer without the feature: roi1, roi2 in both; an ellipse: the same refusal naming the layer and shape
    plain = viewer.add_shapes([rect, poly], shape_type=["rectangle", "polygon"], name="plain", scale=(PS, PS),
                              translate=offset)
    bad = viewer.add_shapes([rect, poly], shape_type=["rectangle", "ellipse"], name="bad", scale=(PS, PS),
                            translate=offset)
    measuring.rois.value = polarising.rois.value = plain
    _click(qtbot, polarising, polarising.separate_button)
    assert [r.name for r in measuring._inputs()[2]] == [r.name for r in polarising.result.rois] == ["roi1", "roi2"]
    measuring.rois.value = polarising.rois.value = bad
    measuring.detect()
    polarising.separate()
    expected = "ROI layer 'bad': shape 'roi2' is a 'ellipse'; ROIs can be: rectangle, polygon"
    assert measuring.error.value == polarising.error.value == expected
    assert measuring.worker is None and polarising.worker is None
