"""The "Validation" dock on a real viewer: load a reference, register, overlay, table."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.validation import OUR_MARKERS, REF_MARKERS, REFERENCE_LAYER, ValidationWidget
from napari_skinps.io.native import write_height_tiff
from napari_skinps._napari.layers import CHANNEL_KEY, GROUP_KEY, KIND_KEY, RECONSTRUCTION_KEY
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
    err_layer = viewer.layers["height error red (vs reference, µm)"]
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
    assert viewer.layers["height error red (vs reference, µm)"] is err_layer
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
    # the message in the dock's words: no class-name prefix
    assert dock.error.value.startswith("registration of") and "did not converge" in dock.error.value
    assert "Error" not in dock.error.value
    assert dock.table.rowCount() == 0 and dock.result is None
    np.save(tmp_path / "nopx.npy", np.zeros((20, 20), np.float32))
    load(qtbot, dock, tmp_path / "nopx.npy")
    # the dock's own field, never the CLI's flag or a manifest column
    assert "no pixel size; set the 'reference px (mm)' field" in dock.error.value, dock.error.value
    assert "--" not in dock.error.value and "manifest" not in dock.error.value and "Error" not in dock.error.value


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


def crop_reference(path, height, bump_um=0.0):
    """A reference on our own pixel grid: a crop of our height with 0.001 µm of numerical noise (a perfect match),
    minus an optional Gaussian bump of ``bump_um`` (σ 1 mm) at the crop's centre, so that our error there is +bump."""
    ref = height[40:160, 30:170] + np.random.default_rng(0).normal(0.0, 1e-6, (120, 140))
    rr, cc = np.indices(ref.shape)
    ref -= 1e-3 * bump_um * np.exp(-((rr - 60) ** 2 + (cc - 70) ** 2) * PS ** 2 / (2 * 1.0 ** 2))
    write_height_tiff(path, ref.astype(np.float32), pixel_size_mm=PS)


def error_view(viewer, dock):
    """Only the error layer shown, zoomed onto its middle: the canvas as (H, W, 3) uint8."""
    layer = dock.error_layer()
    for ly in viewer.layers:
        ly.visible = ly is layer
    viewer.reset_view()
    viewer.scene.camera.zoom *= 2.5  # the middle of the map fills the canvas; the colour bar stays in its corner
    return layer, viewer.screenshot(canvas_only=True, flash=False)[..., :3]


def registered_crop(make_napari_viewer, qtbot, path, bump_um=0.0):
    """A viewer and dock registered against :func:`crop_reference` of our red height."""
    viewer = make_napari_viewer(show=True)
    h = skin(3)
    add_heights(viewer, h)
    crop_reference(path, h, bump_um)
    dock = ValidationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Validation", area="right")
    load(qtbot, dock, path)
    click_and_wait(qtbot, dock, dock.run_button)
    assert dock.error.value == "", dock.error.value
    return viewer, dock


def test_error_map_of_a_perfect_match_is_uniform_at_the_floor(make_napari_viewer, qtbot, tmp_path):
    viewer, dock = registered_crop(make_napari_viewer, qtbot, tmp_path / "same.tif")
    assert dock.result.comparisons["ps", "red"].rms_height_mm < 1e-4  # a perfect match: RMS 0.00 µm
    layer, shot = error_view(viewer, dock)
    # µm, symmetric, exactly the floor (2 µm, the PRIMOS's resolution): the numerical noise is not stretched
    assert layer.metadata["unit"] == "µm" and tuple(layer.contrast_limits) == pytest.approx((-2.0, 2.0))
    assert layer.colorbar.visible and "−2 µm" in dock.legend.value and "+2 µm" in dock.legend.value
    h_px, w_px = shot.shape[:2]
    middle = shot[h_px // 4: 3 * h_px // 4, w_px // 4: 3 * w_px // 4].astype(float)
    assert middle.std(axis=(0, 1)).max() < 2.0, middle.std(axis=(0, 1))  # near-uniform: no bands
    # the middle colour of the diverging map (grey-white), not one of its ends
    assert np.ptp(middle.mean(axis=(0, 1))) < 25 and middle.mean() > 150
    # the check sees bands when they are there: the old ±P99 of the noise shows them
    p99 = float(np.nanpercentile(np.abs(layer.data), 99))
    layer.contrast_limits = (-p99, p99)
    banded = viewer.screenshot(canvas_only=True, flash=False)[h_px // 4: 3 * h_px // 4, w_px // 4: 3 * w_px // 4]
    assert banded[..., :3].astype(float).std(axis=(0, 1)).max() > 10.0
    # a larger floor typed in the dock widens the scale at once
    dock.floor.value = 5.0
    assert tuple(layer.contrast_limits) == pytest.approx((-5.0, 5.0)) and "+5 µm" in dock.legend.value


def test_error_map_limits_cover_a_known_error(make_napari_viewer, qtbot, tmp_path):
    # ours is 12 µm higher at the bump
    viewer, dock = registered_crop(make_napari_viewer, qtbot, tmp_path / "bump.tif", bump_um=12.0)
    layer, shot = error_view(viewer, dock)
    err = layer.data[np.isfinite(layer.data)]
    lo, hi = layer.contrast_limits
    # symmetric and covering the error (the plane removal leaves ~9-11 µm of the 12 µm bump), far above the floor
    assert lo == pytest.approx(-hi) and hi > 8.0 and hi >= 0.95 * np.abs(err).max(), (hi, np.abs(err).max())
    # what is drawn: the bump in the middle of the canvas is red (ours higher), the colour bar is shown
    h_px, w_px = shot.shape[:2]
    r, g, b = shot[h_px // 2 - 5: h_px // 2 + 5, w_px // 2 - 5: w_px // 2 + 5].reshape(-1, 3).mean(0)
    assert r > b + 60, (r, g, b)
    assert layer.colorbar.visible and f"+{hi:g} µm" in dock.legend.value
    assert hi in (10.0, 20.0)  # a round limit (1-2-3-4-5 × 10ᵏ µm), which the colour bar labels at both ends


def test_deleting_the_reference_layer_before_registering(setup, qtbot):
    viewer, dock, tmp_path, _ = setup
    load(qtbot, dock, tmp_path / "ref.tif")
    assert dock.run_button.enabled
    viewer.layers.remove(REFERENCE_LAYER)
    assert not dock.run_button.enabled and "'reference' layer was deleted" in dock.status.value
    dock.run()  # e.g. called directly: a message, no KeyError
    assert "open a reference" in dock.error.value and dock.worker is None
    # deleted while the registration runs: the result comes back, the reference is shown again, registered
    load(qtbot, dock, tmp_path / "ref.tif")
    dock.run()
    viewer.layers.remove(REFERENCE_LAYER)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value
    assert REFERENCE_LAYER in viewer.layers and "shown again" in dock.status.value
    assert viewer.layers[REFERENCE_LAYER].rotate[0, 0] == pytest.approx(np.cos(np.radians(ROT)), abs=0.004)
    assert dock.table.rowCount() == 2 and dock.run_button.enabled


def test_method_column_names_the_method(setup, qtbot):
    from napari_skinps.validation.reference import method_label

    viewer, dock, tmp_path, _ = setup
    # a reconstruction's parameters, as the Reconstruction dock's normals layers carry them
    rec = type("Rec", (), {"parameters": {"ps_method": "lsq", "integrators_used": {"red": "dct", "green": "dct"}}})()
    viewer.add_image(np.zeros((200, 200, 3), np.float32), name="normals red", rgb=True,
                     metadata={KIND_KEY: "normals", RECONSTRUCTION_KEY: rec})
    load(qtbot, dock, tmp_path / "ref.tif")
    click_and_wait(qtbot, dock, dock.run_button)
    methods = {dock.table.item(i, 0).text() for i in range(dock.table.rowCount())}
    assert methods == {"photometric stereo (least squares) + DCT Poisson"}
    assert method_label("gradient_spread", {"integrator": "lsq"}) == "gradient spread correction + masked least squares"
    assert method_label("ps") == "photometric stereo"
