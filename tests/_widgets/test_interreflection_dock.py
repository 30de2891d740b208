"""The "Interreflection correction" dock on a real viewer: click Run, wait for the worker, check layers and plot.

The dock takes the normals from the reconstruction result (carried by the normals layers, or a folder), never
from the RGB display layers."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.interreflection import InterreflectionWidget
from napari_skinps.interreflection.correction import CORRECTION_METHODS
from napari_skinps.interreflection.gradient_spread import OPTIMISED_CG_ITERATIONS, GradientSpreadParams
from napari_skinps.interreflection.workflow import CorrectionSettings
from napari_skinps._napari.layers import reconstruction_layers
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

PS = 0.065
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def skin():
    s = SkinSampleSettings(shape=(160, 160), pixel_size_mm=PS, seed=4, channels=("red", "green", "blue"))
    return skin_surface_for(s), reconstruct(render_skin_sample(s), channels=("red", "green", "blue"),
                                            integrator="dct")


def _viewer_with(make_napari_viewer, rec):
    viewer = make_napari_viewer(show=True)
    for data, kwargs, kind in reconstruction_layers(rec):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    dock = InterreflectionWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Interreflection correction", area="right")
    return viewer, dock


def _click_run(qtbot, dock):
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None and not dock.run_button.enabled     # running in the background
    assert dock.progress.max == 0                                        # busy indicator
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.progress.value == dock.progress.max == 100 and dock.status.value != "failed", dock.error.value


def shot_size(viewer):
    """The canvas's (height, width) in screen pixels."""
    return viewer.screenshot(canvas_only=True, flash=False).shape[:2]


def _shown(dock, widget) -> bool:
    return widget.native.isVisibleTo(dock)


def _rms(a, b):
    return float(np.sqrt(np.nanmean(((a - np.nanmean(a)) - (b - np.nanmean(b))) ** 2)))


def test_gradient_spread_adds_layers_and_profile(make_napari_viewer, qtbot, skin):
    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    # the default method is the settings' default; its choices the registry's
    assert dock.method.value == CorrectionSettings().method and set(dock.method.choices) == set(CORRECTION_METHODS)
    dock.method.value = "gradient_spread"
    assert _shown(dock, dock.path) and not _shown(dock, dock.labels)
    # untouched, the boxes are the method's defaults (the search space's lower bound and the CG count included)
    assert GradientSpreadParams(**dock.params()) == GradientSpreadParams()
    dock.path.value = "quadratic"
    dock.optimise.value = True                      # the integrability term on (4 CG iterations)
    assert dock.params()["cg_maxiter"] == OPTIMISED_CG_ITERATIONS
    _click_run(qtbot, dock)
    assert dock.status.value.startswith("gradient_spread:"), dock.status.value
    corr = viewer.layers["height corrected (gradient_spread)"]
    diff = viewer.layers["difference gradient_spread (corrected − red)"]
    assert tuple(corr.scale) == pytest.approx((PS, PS)) and tuple(diff.scale) == pytest.approx((PS, PS))
    # the red height the dock integrated from the Reconstruction's normals equals the Reconstruction's (both dct)
    # (up to the constant that makes the difference 0 where the method did not act)
    off = corr.data - diff.data - rec["red"].height
    assert np.nanstd(off) < 2e-5 and abs(float(np.nanmedian(diff.data[~dock.result.wrinkle_mask]))) < 1e-7
    # better than red against the renderer's truth (measured 0.75 × red, 1.17 × green at this size and seed with
    # the subsurface default derived from Jensen et al. 2001, issue 13; 0.39 × red, 0.67 × green before)
    assert _rms(corr.data, surf.height_mm) < 0.8 * _rms(rec["red"].height, surf.height_mm)
    lines = dock.axes.get_lines()
    assert len(lines) == 2 and len(lines[0].get_xdata()) > 30
    before, after = (np.asarray(ln.get_ydata()) for ln in lines)
    assert np.nanmin(after - before) < -1.0                                # µm: the wrinkle got deeper
    img = dock.canvas.grab().toImage()
    arr = np.frombuffer(img.constBits().asstring(img.sizeInBytes()), np.uint8).reshape(img.height(), -1)
    assert nonblank(arr[:, : img.width() * 4].reshape(img.height(), img.width(), 4)[..., :3], min_colours=20)


def test_segmentation_with_labels_layer_and_missing_channel(make_napari_viewer, qtbot, skin):
    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    viewer.add_labels(surf.wrinkle_labels, name="wrinkles", scale=(PS, PS))
    dock.method.value = "segmentation"
    assert _shown(dock, dock.labels) and _shown(dock, dock.growth) and not _shown(dock, dock.path)
    dock.labels.value = viewer.layers["wrinkles"]
    dock.growth.value = 0.0                         # the pseudo-code as written: exactly the drawn pixels
    _click_run(qtbot, dock)
    assert dock.result.params["segmentation"]["mask_growth"] == 0.0
    assert np.array_equal(dock.result.wrinkle_mask, surf.wrinkle_mask)
    d = viewer.layers["difference segmentation (corrected − red)"].data
    outside = ~surf.wrinkle_mask
    assert np.nanmax(np.abs(d[outside])) < 1e-6          # red kept outside the wrinkles: difference exactly 0
    assert np.nanmax(d) < 1e-6 and np.nanmin(d) < -1e-3   # the min rule only deepens (by > 1 µm somewhere)
    # the before/after profile shows the same: after = before at the line's ends, off the wrinkle (measured an
    # offset of 2.6 µm there when the plot compared the two zero-mean heights)
    before, after = (np.asarray(ln.get_ydata()) for ln in dock.axes.get_lines())
    assert abs(after[0] - before[0]) < 1e-3 and abs(after[-1] - before[-1]) < 1e-3 and np.nanmin(after - before) < -1

    # the display layers are not the input: removing one changes nothing (the reconstruction is complete)
    viewer.layers.remove("normals blue")
    assert dock.source.value is rec
    _click_run(qtbot, dock)
    assert np.array_equal(dock.result.wrinkle_mask, surf.wrinkle_mask)


def test_missing_channel_and_no_reconstruction(make_napari_viewer, qtbot):
    s = SkinSampleSettings(shape=(48, 48), pixel_size_mm=PS, seed=1, channels=("red", "white"))
    viewer = make_napari_viewer(show=False)
    dock = InterreflectionWidget(viewer)
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is None and "no red/green/blue reconstruction" in dock.error.value
    for data, kwargs, kind in reconstruction_layers(reconstruct(render_skin_sample(s), channels=("red", "white"))):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    assert dock.source.value is not None                                 # offered as soon as its layers appear
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.status.value == "failed" and "need red, green and blue" in dock.error.value
    assert "missing green, blue" in dock.error.value and dock.result is None


def test_calibrate_w_against_a_reference_layer_then_run(make_napari_viewer, qtbot, skin):
    from napari_skinps.validation.reference import simulate_reference

    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    dock.method.value = "segmentation"
    assert _shown(dock, dock.reference) and _shown(dock, dock.calibrate_button)
    qtbot.mouseClick(dock.calibrate_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is None and "choose a reference" in dock.error.value
    # a PRIMOS-like reference of the same skin: own pixel size, smaller field, rotated and shifted
    ref, _ = simulate_reference(surf.height_mm, pixel_size_mm=PS, reference_pixel_size_mm=0.05, shape=(150, 150),
                                rotation_deg=3.0, origin_mm=(1.5, -1.5), piston_mm=0.2, noise_mm=0.002)
    viewer.add_image(ref.astype(np.float32), name="PRIMOS", scale=(0.05, 0.05))
    dock.reference.value = viewer.layers["PRIMOS"]
    qtbot.mouseClick(dock.calibrate_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None and not dock.run_button.enabled and not dock.calibrate_button.enabled
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    cal = dock.calibration
    assert cal is not None, (dock.status.value, dock.error.value)
    assert dock.weight.value == pytest.approx(cal.weight) and dock.status.value.startswith(f"w = {cal.weight:.2f}")
    assert "registered" in dock.status.value and cal.rms_at(cal.weight) < cal.rms_at(0.5)
    _click_run(qtbot, dock)
    assert dock.result.params["segmentation"]["weight"] == pytest.approx(cal.weight)


def test_reconstructions_are_offered_once_each_by_owner():
    from types import SimpleNamespace

    from napari_skinps._widgets.interreflection import _reconstructions

    def layer(owner, ch, rec):
        return SimpleNamespace(metadata={"skinps_kind": "normals", "skinps_channel": ch, "skinps_owner": owner,
                                         "skinps_reconstruction": rec})

    r1, r2 = object(), object()
    s01 = [layer("S01", c, r1) for c in ("red", "green", "blue")]
    height = SimpleNamespace(metadata={"skinps_kind": "height", "skinps_reconstruction": object()})
    chosen = _reconstructions(SimpleNamespace(layers=[*s01, height, layer("S02", "red", r2)]))
    assert [(label, rec) for label, rec, _ in chosen] == [("S01", r1), ("S02", r2)]
    assert chosen[0][2] is s01[0]


def test_folder_input_and_save_as_the_cli_does(make_napari_viewer, qtbot, skin, tmp_path):
    import json

    from napari_skinps.io.native import read_height_tiff
    from napari_skinps.reconstruction.pipeline import write_reconstruction

    surf, rec = skin
    folder = write_reconstruction(rec, tmp_path / "recon")
    viewer = make_napari_viewer(show=False)
    dock = InterreflectionWidget(viewer)
    dock.add_folder(folder)
    assert dock.source.value == folder and not dock.save_button.enabled
    dock.method.value = "segmentation"
    _click_run(qtbot, dock)
    corr = viewer.layers["height corrected (segmentation)"].data
    # the folder's normals are the Reconstruction's: the red height integrates back to its height (dct)
    off = corr - viewer.layers["difference segmentation (corrected − red)"].data - rec["red"].height
    assert np.nanstd(off) < 2e-5
    assert _rms(corr, surf.height_mm) < _rms(rec["red"].height, surf.height_mm)
    assert dock.save_button.enabled
    out = tmp_path / "saved"
    dock.save(folder=out)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.status.value == f"saved to {out.resolve()}", dock.error.value
    record = json.loads((out / "correction.json").read_text())
    assert record["method"] == "segmentation" and record["input"] == folder.name
    h, ps, unit = read_height_tiff(out / "height_corrected.tif")
    assert ps == pytest.approx(PS) and unit == "mm" and np.allclose(h, corr, equal_nan=True)
    dock.save(folder=out)                                        # never over an existing output
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.status.value == "failed" and "not empty" in dock.error.value


def test_each_method_keeps_its_layers_and_draws_its_profile_line(make_napari_viewer, qtbot, skin):
    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    dock.method.value = "gradient_spread"
    _click_run(qtbot, dock)
    spread = np.array(viewer.layers["difference gradient_spread (corrected − red)"].data)
    dock.method.value = "segmentation"
    _click_run(qtbot, dock)
    # the second method's difference is a layer of its own: the first is still there, unchanged
    seg = viewer.layers["difference segmentation (corrected − red)"].data
    assert np.array_equal(viewer.layers["difference gradient_spread (corrected − red)"].data, spread, equal_nan=True)
    assert np.nanmax(np.abs(seg - spread)) > 1e-3
    for m in ("gradient_spread", "segmentation"):
        assert f"height corrected ({m})" in viewer.layers and f"profile line ({m})" in viewer.layers

    # the plotted profile's line is drawn, in mm: a 4 mm Shapes line through the deepest change
    line = viewer.layers["profile line (segmentation)"]
    assert type(line).__name__ == "Shapes" and line.shape_type == ["line"]
    assert tuple(line.scale) == pytest.approx((PS, PS))
    ends = np.array([line.data_to_world(p) for p in line.data[0]])
    assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(4.0, abs=0.05)  # mm (2 mm to each side)
    assert np.asarray(dock.profile.distance_mm)[-1] == pytest.approx(4.0, abs=0.1)  # the plot's x spans the same
    r, c = np.unravel_index(np.nanargmin(dock.result.difference_mm), seg.shape)
    mid = ends.mean(axis=0) / PS
    assert np.hypot(mid[0] - r, mid[1] - c) < 1.0  # the line's middle is the most corrected pixel
    # what is drawn: yellow pixels along the line's direction on the canvas
    for ly in viewer.layers:
        ly.visible = ly is line
    cam = viewer.scene.camera
    cam.center = tuple(ends.mean(axis=0))
    cam.zoom = 0.8 * min(shot_size(viewer)) / 4.0  # canvas px per mm: the 4 mm line fills 80 %
    shot = viewer.screenshot(canvas_only=True, flash=False)[..., :3].astype(int)
    yellow = (shot[..., 0] > 200) & (shot[..., 1] > 200) & (shot[..., 2] < 80)
    rows, cols = np.nonzero(yellow)
    assert rows.size > 0.8 * 0.8 * min(shot_size(viewer)), rows.size  # a line ≥ 1 px wide over its length
    v = np.linalg.svd(np.stack([rows - rows.mean(), cols - cols.mean()]), full_matrices=False)[0][:, 0]
    u = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
    assert abs(float(v @ u)) > 0.99, (v, u)


def test_wrinkles_choice_is_explicit_and_prefers_painted_labels(make_napari_viewer, qtbot, skin):
    from napari_skinps._widgets.interreflection import AUTOMATIC

    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    viewer.add_labels(np.zeros(surf.wrinkle_mask.shape, np.uint8), name="sample mask", scale=(PS, PS),
                      metadata={"skinps_kind": "mask"})
    dock.method.value = "segmentation"
    # no wrinkle labels (an acquisition mask is none): "automatic" is a named choice, not an empty box
    assert dock.labels.value == AUTOMATIC and "sample mask" not in [str(c) for c in dock.labels.choices]
    assert dock.labels.native.currentText().startswith("automatic")
    _click_run(qtbot, dock)
    assert "wrinkles: automatic segmentation of the red height" in dock.status.value, dock.status.value
    # wrinkle labels appear (e.g. from the Wrinkles dock): chosen by default; a second one painted by hand wins
    viewer.add_labels(surf.wrinkle_labels, name="wrinkles", scale=(PS, PS))
    assert dock.labels.value is viewer.layers["wrinkles"]
    viewer.add_labels(np.zeros_like(surf.wrinkle_labels), name="other", scale=(PS, PS))
    assert dock.labels.value is viewer.layers["other"]  # the newest, nothing painted yet
    edited = viewer.layers["wrinkles"]
    edited.paint((5, 5), 9)  # what the brush does
    assert dock.labels.value is edited
    dock.growth.value = 0.0
    _click_run(qtbot, dock)
    assert "wrinkles: labels 'wrinkles' (painted by hand)" in dock.status.value, dock.status.value
    painted = np.asarray(edited.data) > 0
    assert painted.sum() > surf.wrinkle_mask.sum() and painted[5, 5]
    assert np.array_equal(dock.result.wrinkle_mask, painted)  # the painted pixels are the ones corrected
    # the user's pick stays when layers come and go
    dock.labels.value = AUTOMATIC
    viewer.add_labels(surf.wrinkle_labels, name="third", scale=(PS, PS))
    assert dock.labels.value == AUTOMATIC


def test_summary_states_area_and_rms_change(make_napari_viewer, qtbot, skin):
    surf, rec = skin
    viewer, dock = _viewer_with(make_napari_viewer, rec)
    viewer.add_labels(surf.wrinkle_labels, name="wrinkles", scale=(PS, PS))
    dock.method.value = "segmentation"
    dock.growth.value = 0.0  # corrects exactly the drawn pixels
    _click_run(qtbot, dock)
    text = dock.status.value
    assert " px changed" not in text and "mm²" in text and "changed by more than 1 µm" in text, text
    # the numbers against what the method is: red kept outside the wrinkles, so no area changes there and the
    # RMS change outside is 0.0 µm; the changed area is inside the drawn wrinkles (≤ their area, > 0)
    import re

    changed = float(re.search(r"^segmentation: ([0-9.]+) mm²", text).group(1))
    wrinkle_mm2 = surf.wrinkle_mask.sum() * PS * PS
    assert 0.1 * wrinkle_mm2 < changed <= wrinkle_mm2 + 0.05, (changed, wrinkle_mm2)
    inside, outside = (float(v) for v in re.search(r"RMS change ([0-9.]+) µm where the method acted, ([0-9.]+) µm "
                                                   r"elsewhere", text).groups())
    assert outside == 0.0 and inside > 1.0
