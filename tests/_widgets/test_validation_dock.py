"""The "Validation" dock on a real viewer: load a reference, register, overlay, table."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.validation import OUR_MARKERS, REF_MARKERS, REFERENCE_LAYER, ValidationWidget
from napari_skinps.io.native import write_height_tiff
from napari_skinps._napari.layers import CHANNEL_KEY, GROUP_KEY, KIND_KEY
from napari_skinps.validation.reference import simulate_reference
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

TIMEOUT_MS = 60_000
PS, RPS, RSHAPE, ROT = 0.05, 0.035, (120, 130), 14.0


def skin(seed):
    return skin_surface_for(SkinSampleSettings(shape=(200, 200), pixel_size_mm=PS, seed=seed)).height_mm


def reference_file(path, height):
    t = np.radians(ROT)
    L = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    c = np.array([(RSHAPE[1] - 1) * RPS / 2, -(RSHAPE[0] - 1) * RPS / 2])
    ref, M = simulate_reference(height, pixel_size_mm=PS, reference_pixel_size_mm=RPS, shape=RSHAPE,
                                rotation_deg=ROT, origin_mm=np.array([5.0, -5.0]) - L @ c, tilt=(0.01, 0.0),
                                noise_mm=0.002)
    write_height_tiff(path, ref, pixel_size_mm=RPS)
    return M


def add_heights(viewer, h):
    for ch, k in (("red", 1.0), ("green", 1.3)):
        viewer.add_image((k * h).astype(np.float32), name=f"height {ch}", scale=(PS, PS),
                         metadata={KIND_KEY: "height", CHANNEL_KEY: ch, GROUP_KEY: "S1", "pixel_size_mm": PS,
                                   "unit": "mm"})


def click_and_wait(qtbot, dock, button):
    qtbot.mouseClick(button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)


def load(qtbot, dock, path):
    dock.load(path)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)


@pytest.fixture
def setup(make_napari_viewer, tmp_path):
    viewer = make_napari_viewer(show=True)
    h = skin(3)
    add_heights(viewer, h)
    M = reference_file(tmp_path / "ref.tif", h)
    dock = ValidationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Validation", area="right")
    return viewer, dock, tmp_path, M


def test_dock_registers_overlays_and_fills_table(setup, qtbot):
    viewer, dock, tmp_path, M = setup
    assert dock.height.value is viewer.layers["height red"] and not dock.run_button.enabled
    load(qtbot, dock, tmp_path / "ref.tif")
    ref_layer = viewer.layers[REFERENCE_LAYER]
    assert tuple(ref_layer.scale) == pytest.approx((RPS, RPS)) and dock.run_button.enabled

    click_and_wait(qtbot, dock, dock.run_button)
    assert dock.error.value == "", dock.error.value
    assert "rotation 14.0" in dock.status.value
    # the overlay: every reference pixel drawn where the true transform puts it (within half our pixel)
    assert tuple(ref_layer.scale) == pytest.approx((RPS, RPS), rel=0.002)
    assert ref_layer.rotate[0, 0] == pytest.approx(np.cos(np.radians(ROT)), abs=0.004)
    for r, c in ((0, 0), (119, 0), (60, 129)):
        world = np.asarray(ref_layer.data_to_world((r, c)))
        xy = M[:2, :2] @ [c * RPS, -r * RPS] + M[:2, 2]
        assert np.abs(world - [-xy[1], xy[0]]).max() < 0.5 * PS
    err_layer = viewer.layers["height error red (vs reference)"]
    assert err_layer.data.shape == RSHAPE and tuple(err_layer.scale) == pytest.approx(tuple(ref_layer.scale))
    # the table: red (= truth) at the 2 µm noise level, green 30 % too deep is worse
    assert dock.table.rowCount() == 2
    cells = {dock.table.item(i, 1).text(): float(dock.table.item(i, 2).text()) for i in range(2)}
    assert 1.5 < cells["red"] < 3.0 and cells["green"] > 3 * cells["red"]
    # loading again: the same layer, back at the reference's own pixel grid (no rotation), the user's colormap
    # kept; registering again updates the error layer in place
    ref_layer.colormap = "gray"
    load(qtbot, dock, tmp_path / "ref.tif")
    assert viewer.layers[REFERENCE_LAYER] is ref_layer and ref_layer.colormap.name == "gray"
    np.testing.assert_allclose(ref_layer.rotate, np.eye(2), atol=1e-12)
    assert tuple(ref_layer.scale) == pytest.approx((RPS, RPS)) and tuple(ref_layer.translate) == (0.0, 0.0)
    click_and_wait(qtbot, dock, dock.run_button)
    assert viewer.layers["height error red (vs reference)"] is err_layer
    assert tuple(err_layer.scale) == pytest.approx(tuple(ref_layer.scale))
    np.testing.assert_allclose(err_layer.rotate, ref_layer.rotate)
    viewer.reset_view()
    assert nonblank(viewer.screenshot(canvas_only=True))


def test_dock_with_markers(setup, qtbot):
    viewer, dock, tmp_path, M = setup
    load(qtbot, dock, tmp_path / "ref.tif")
    dock.add_marker_layers()
    ref_px = np.array([[10.0, 10.0], [110.0, 20.0], [60.0, 120.0]])  # reference (row, col)
    xy = np.stack([ref_px[:, 1] * RPS, -ref_px[:, 0] * RPS], axis=1) @ M[:2, :2].T + M[:2, 2]
    viewer.layers[REF_MARKERS].data = ref_px * RPS  # world of the (still untransformed) reference layer
    viewer.layers[OUR_MARKERS].data = np.stack([-xy[:, 1], xy[:, 0]], axis=1) + 0.05  # clicked 50 µm off
    dock.use_markers.value = True
    click_and_wait(qtbot, dock, dock.run_button)
    assert dock.error.value == "" and dock.result.registration.coarse == "markers"
    assert abs(dock.result.registration.rotation_deg - ROT) < 0.2


def test_dock_reports_a_failed_registration(setup, qtbot):
    viewer, dock, tmp_path, _ = setup
    reference_file(tmp_path / "other.tif", skin(11))  # another subject's skin
    load(qtbot, dock, tmp_path / "other.tif")
    click_and_wait(qtbot, dock, dock.run_button)
    assert "RegistrationError" in dock.error.value and "did not converge" in dock.error.value
    assert dock.table.rowCount() == 0 and dock.result is None
    np.save(tmp_path / "nopx.npy", np.zeros((20, 20), np.float32))
    load(qtbot, dock, tmp_path / "nopx.npy")
    assert "no pixel size" in dock.error.value


def test_dock_choices_defaults_and_the_shared_scale_rule(setup, qtbot):
    from napari_skinps.validation.reference_io import read_reference
    from napari_skinps.validation.workflow import COARSE_CHOICES, ICP_CHOICES, ValidationSettings

    viewer, dock, tmp_path, M = setup
    assert tuple(dock.coarse.choices) == COARSE_CHOICES and tuple(dock.icp.choices) == ICP_CHOICES
    assert dock.settings() == ValidationSettings()  # the dock's defaults are the settings' defaults
    ref, _ = read_reference(tmp_path / "ref.tif")
    np.save(tmp_path / "ref.npy", ref)  # no pixel size in the file: the dock's "reference px" supplies it
    dock.pixel_size.value = RPS
    load(qtbot, dock, tmp_path / "ref.npy")
    click_and_wait(qtbot, dock, dock.run_button)
    assert dock.error.value == "", dock.error.value
    assert dock.result.reference_pixel_size_mm == pytest.approx(RPS)
    assert abs(dock.result.registration.rotation_deg - ROT) < 0.2
