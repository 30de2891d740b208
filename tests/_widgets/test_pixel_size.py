"""The docks take the pixel size from the layer's ``scale`` (cross-checked with ``metadata["pixel_size_mm"]``)."""

from __future__ import annotations

import numpy as np
import pytest
from napari.layers import Image
from qtpy.QtCore import Qt
from test_validation_dock import PS, click_and_wait, load, reference_file, skin
from widget_helpers import nonblank

from napari_skinps._widgets._coords import pixel_size_of
from napari_skinps._widgets.measurement import MeasurementWidget
from napari_skinps._widgets.profiles import DEBOUNCE_MS, ProfilesWidget
from napari_skinps._widgets.validation import ValidationWidget
from napari_skinps._napari.layers import CHANNEL_KEY, GROUP_KEY, KIND_KEY
from napari_skinps.roughness.measurement import measure
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

PX = 0.2  # mm
SHAPE = (128, 128)
TIMEOUT_MS = 60_000


def test_pixel_size_of_reads_the_scale_and_checks_the_metadata():
    z = np.zeros((8, 8), np.float32)
    assert pixel_size_of(Image(z, scale=(PX, PX))) == PX  # scale only
    assert pixel_size_of(Image(z, scale=(PX, PX), metadata={"pixel_size_mm": PX})) == PX
    assert pixel_size_of(Image(np.zeros((3, 8, 8)), scale=(1.0, PX, PX))) == PX  # last two axes
    assert pixel_size_of(Image(z)) is None  # pixel units, no physical size
    assert pixel_size_of(Image(z, metadata={"pixel_size_mm": None})) is None
    assert pixel_size_of(Image(z, scale=(PX, PX * (1 + 1e-8)))) == pytest.approx(PX, rel=1e-7)  # square to 1e-6
    with pytest.raises(ValueError, match=r"layer 'tall' has non-square pixels: scale \(0.2, 0.25\)"):
        pixel_size_of(Image(z, scale=(0.2, 0.25), name="tall"))
    with pytest.raises(ValueError, match=r"layer 'h': scale \(0.1, 0.1\) disagrees with "
                                         r"metadata\['pixel_size_mm'\] = 0.2 mm"):
        pixel_size_of(Image(z, scale=(0.1, 0.1), name="h", metadata={"pixel_size_mm": PX}))
    with pytest.raises(ValueError, match=r"scale \(1, 1\) disagrees"):  # metadata but no scale
        pixel_size_of(Image(z, name="h", metadata={"pixel_size_mm": PX}))


@pytest.fixture(scope="module")
def surface():
    return skin_surface_for(SkinSampleSettings(shape=SHAPE, pixel_size_mm=PX, seed=1))


def _height(viewer, z, *, scale=(PX, PX), name="height green", **metadata):
    return viewer.add_image(np.asarray(z, np.float32), name=name, scale=scale, colormap="viridis",
                            metadata={KIND_KEY: "height", CHANNEL_KEY: "green", **metadata})


def test_measurement_dock_uses_the_scale_without_metadata(make_napari_viewer, qtbot, surface):
    viewer = make_napari_viewer(show=True)
    layer = _height(viewer, surface.height_mm)
    assert "pixel_size_mm" not in layer.metadata
    dock = MeasurementWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Wrinkles & roughness", area="right")
    dock.height.value = layer
    qtbot.mouseClick(dock.detect_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value
    labels = viewer.layers["wrinkles green"]
    assert labels.metadata["pixel_size_mm"] == PX and labels.data.max() == surface.n_wrinkles == 2
    qtbot.mouseClick(dock.measure_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value
    direct = measure(surface.height_mm.astype(np.float32), pixel_size_mm=PX, labels=labels.data,
                     settings=dock.measurement_settings()).rois[0]
    got = dock.report.roi("map")
    assert got["area"] == pytest.approx(SHAPE[0] * SHAPE[1] * PX ** 2)  # mm², so the 0.2 mm pixel was used
    for k in ("Sa", "Sq", "Sdq", "wrinkle_total_length"):
        assert got[k] == pytest.approx(direct[k], rel=1e-9), k
    viewer.reset_view()
    assert nonblank(viewer.screenshot(canvas_only=True))

    # pixel units: the same "no pixel size" message as before; a disagreeing scale is refused by name
    dock.height.value = _height(viewer, surface.height_mm, scale=(1.0, 1.0), name="pixel units")
    dock.measure()
    assert "no pixel size" in dock.error.value
    dock.height.value = _height(viewer, surface.height_mm, scale=(0.1, 0.1), name="rescaled", pixel_size_mm=PX)
    dock.measure()
    assert "'rescaled': scale (0.1, 0.1) disagrees with metadata['pixel_size_mm'] = 0.2 mm" in dock.error.value


def test_profiles_dock_uses_the_scale_without_metadata(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    _, c = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    a, wavelength = 0.015, 2.5  # mm
    _height(viewer, a * np.sin(2 * np.pi * c * PX / wavelength))
    dock = ProfilesWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Height profiles", area="right")
    qtbot.mouseClick(dock.add_button.native, Qt.MouseButton.LeftButton)
    viewer.layers["profiles"].add_lines(np.array([[20.0, 10.0], [20.0, 110.0]]))  # 100 px = 20 mm
    qtbot.waitUntil(lambda: len(dock.profiles) == 1, timeout=5 * DEBOUNCE_MS + 2000)
    assert dock.error.value == "", dock.error.value
    (line,) = dock.axes.get_lines()
    x, y = line.get_xdata(), line.get_ydata()
    assert x[-1] == pytest.approx(100 * PX)
    np.testing.assert_allclose(y, 1e3 * a * np.sin(2 * np.pi * (10 * PX + x) / wavelength), atol=1e-3)

    viewer.layers["height green"].scale = (0.1, 0.1)
    viewer.layers["height green"].metadata = {**viewer.layers["height green"].metadata, "pixel_size_mm": PX}
    dock.update_profiles()
    assert "disagrees with metadata['pixel_size_mm'] = 0.2 mm" in dock.error.value and not dock.profiles


def test_validation_dock_uses_the_scale_without_metadata(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer()
    h = skin(3)
    for ch, k in (("red", 1.0), ("green", 1.3)):
        viewer.add_image((k * h).astype(np.float32), name=f"height {ch}", scale=(PS, PS),
                         metadata={KIND_KEY: "height", CHANNEL_KEY: ch, GROUP_KEY: "S1", "unit": "mm"})
    reference_file(tmp_path / "ref.tif", h)
    dock = ValidationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Validation", area="right")
    load(qtbot, dock, tmp_path / "ref.tif")
    click_and_wait(qtbot, dock, dock.run_button)
    assert dock.error.value == "", dock.error.value
    assert "rotation 14.0" in dock.status.value and dock.table.rowCount() == 2
    viewer.layers["height red"].scale = (1.0, 1.0)
    dock.run()
    assert "has no pixel size" in dock.error.value
