"""The "Pigmentation" dock on a real viewer: maps over the relief of a reconstruction with known chromophores."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._napari.layers import reconstruction_layers
from napari_skinps._widgets.pigmentation import PigmentationWidget
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.chromophores import chromophore_maps, render_pigmented_skin
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.skin_surface import skin_height_field

PS, N = 0.065, 96
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def skin():
    surf = skin_height_field((N, N), pixel_size_mm=PS, seed=2)
    maps = chromophore_maps((N, N), pixel_size_mm=PS, seed=2)  # the generator's ordinary skin
    sk = render_pigmented_skin(surf.height_mm, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), maps=maps,
                               seed=2, subsurface=False, bit_depth=16)
    return sk, reconstruct(sk.acquisition, channels=("red", "green", "blue"))


def _click_run(qtbot, dock):
    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None and not dock.run_button.enabled     # running in the background
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "" and dock.status.value != "failed", dock.error.value


def test_maps_over_the_relief_with_roi_statistics(make_napari_viewer, qtbot, skin):
    sk, rec = skin
    viewer = make_napari_viewer(show=True)
    for data, kwargs, kind in reconstruction_layers(rec):
        getattr(viewer, f"add_{kind}")(data, **kwargs)
    # two regions in world coordinates (mm)
    viewer.add_shapes([np.array([[0.5, 0.5], [3.0, 3.0]]), np.array([[3.2, 3.2], [6.0, 6.0]])],
                      shape_type="rectangle", name="regions")
    dock = PigmentationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Pigmentation", area="right")
    assert dock.source.value is not None and dock.source.value[0] is rec
    assert dock.method.value == "layered"                               # the settings' defaults
    assert dock.smoothing_px.value == 1.0 and dock.interreflection.value is True
    dock.method.value = "ica"  # this render's albedo is ICA's Beer-Lambert model (docs/pigmentation.md)
    dock.rois.value = viewer.layers["regions"]
    _click_run(qtbot, dock)
    mel, hb = viewer.layers["melanin"], viewer.layers["haemoglobin"]
    for layer in (mel, hb):
        assert tuple(layer.scale) == pytest.approx((PS, PS)) and [str(u) for u in layer.units] == ["millimeter"] * 2
        assert layer.data.dtype == np.float32 and layer.data.shape == (N, N) and layer.visible
        assert layer.metadata["unit"] == "OD"
    assert not viewer.layers["residual"].visible
    # on top of the relief layers, and the maps are the chromophores of the render
    names = [ly.name for ly in viewer.layers]
    assert names.index("melanin") > max(i for i, ly in enumerate(viewer.layers) if ly.name != "regions"
                                        and ly.name not in ("melanin", "haemoglobin", "residual"))
    ok = np.isfinite(mel.data)
    assert np.corrcoef(mel.data[ok], sk.maps.melanin[ok])[0, 1] > 0.9
    assert np.corrcoef(hb.data[ok], sk.maps.haemoglobin[ok])[0, 1] > 0.9
    table = dock.table.value
    assert len(table["data"]) == 2 * 2 and {row[1] for row in table["data"]} == {"melanin", "haemoglobin"}
    assert all(row[-1].endswith("mm²") for row in table["data"])
    # the table shows the drawn regions' statistics of the maps shown: rectangle 1 is 0.5–3 mm → pixels 8..46
    first = next(row for row in table["data"] if row[1] == "melanin")
    assert float(first[2]) == pytest.approx(float(np.nanmean(mel.data[8:47, 8:47])), rel=1e-3)
    assert float(first[3]) == pytest.approx(float(np.nanstd(mel.data[8:47, 8:47])), rel=1e-2)
    assert "relative OD" in dock.status.value and "means: no" in dock.status.value  # uncalibrated (issue 20)
    viewer.layers.selection.active = mel
    shot = viewer.screenshot(canvas_only=True, flash=False)
    assert nonblank(shot, min_colours=20)
    # again with the fixed vectors: the same layers are updated, not duplicated
    dock.method.value = "fixed"
    dock.smoothing_px.value, dock.interreflection.value = 0.0, False
    _click_run(qtbot, dock)
    assert dock.result.corrections == {"smoothing_px": 0.0}           # the dock's fields reach the run
    assert [ly.name for ly in viewer.layers].count("melanin") == 1
    assert viewer.layers["melanin"].metadata["method"] == "fixed"


def test_without_a_reconstruction_the_dock_says_what_to_do(make_napari_viewer):
    viewer = make_napari_viewer(show=True)
    dock = PigmentationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Pigmentation", area="right")
    dock.run()
    assert dock.worker is None and "Reconstruction dock" in dock.error.value


def test_the_pigmented_sample_opens_and_its_maps_are_recovered(make_napari_viewer):
    from napari_skinps._napari.layers import ACQUISITION_KEY
    from napari_skinps.pigmentation import PigmentationSettings, run_pigmentation
    from napari_skinps.synthetic.chromophores import PIGMENTED_SAMPLE, pigmented_sample

    viewer = make_napari_viewer(show=True)
    viewer.open_sample("napari-skinps", "pigmented_skin")  # File > Open Sample
    acq = next(ly.metadata[ACQUISITION_KEY] for ly in viewer.layers if ACQUISITION_KEY in ly.metadata)
    assert acq.channels == ("red", "green", "blue") and acq.pixel_size_mm == PIGMENTED_SAMPLE["pixel_size_mm"]
    # every renderer effect on, 8-bit: measured r 0.937 (melanin), 0.966 (haemoglobin), cross ≤ 0.14
    res = run_pigmentation(reconstruct(acq, channels=("red", "green", "blue")), PigmentationSettings(method="ica"))
    truth = pigmented_sample().maps
    ok = res.mask
    assert np.corrcoef(res.melanin[ok], truth.melanin[ok])[0, 1] > 0.9
    assert np.corrcoef(res.haemoglobin[ok], truth.haemoglobin[ok])[0, 1] > 0.9
