"""The "Height profiles" dock on a real viewer: draw lines, read the plotted data and the parameter table."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.profiles import DEBOUNCE_MS, ProfilesWidget
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

PX = 0.2  # mm
SHAPE = (96, 160)
AMPLITUDE, WAVELENGTH = 0.015, 2.5  # mm: Ra = 2A/π = 9.55 µm, 4.77 µm after a 2.5 mm high-pass (50 %)


def _height_layers(viewer):
    _, c = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    sine = (AMPLITUDE * np.sin(2 * np.pi * c * PX / WAVELENGTH)).astype(np.float32)
    skin = skin_surface_for(SkinSampleSettings(shape=SHAPE, pixel_size_mm=PX, seed=1)).height_mm.astype(np.float32)
    for ch, z in (("red", sine), ("green", skin)):
        viewer.add_image(z, name=f"height {ch}", scale=(PX, PX), colormap="viridis",
                         metadata={"skinps_kind": "height", "skinps_channel": ch, "unit": "mm",
                                   "pixel_size_mm": PX})
    return sine, skin


def _drag(layer, start, end):
    """Press, move and release the mouse on ``layer`` (world coordinates), as napari's tests do."""
    from napari.utils._test_utils import read_only_mouse_event
    from napari.utils.interactions import mouse_move_callbacks, mouse_press_callbacks, mouse_release_callbacks

    mouse_press_callbacks(layer, read_only_mouse_event(type="mouse_press", is_dragging=True, position=start))
    for pos in (start, end):
        mouse_move_callbacks(layer, read_only_mouse_event(type="mouse_move", is_dragging=True, position=pos))
    mouse_release_callbacks(layer, read_only_mouse_event(type="mouse_release", is_dragging=True, position=end))


def _dock(viewer):
    dock = ProfilesWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Height profiles", area="right")
    return dock


def _plotted(dock):
    return {line.get_label(): line for line in dock.axes.get_lines()}


def _table(dock):
    t = dock.table
    headers = [t.horizontalHeaderItem(c).text() for c in range(t.columnCount())]
    return headers, [[t.item(r, c).text() for c in range(t.columnCount())] for r in range(t.rowCount())]


def test_profile_lines_plot_and_table(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    _height_layers(viewer)
    dock = _dock(viewer)
    assert "no Shapes layer" in dock.error.value
    qtbot.mouseClick(dock.add_button.native, Qt.MouseButton.LeftButton)
    shapes = viewer.layers["profiles"]
    assert dock.shapes.value is shapes and shapes.mode == "add_line"
    assert tuple(shapes.scale) == pytest.approx((PX, PX))

    shapes.add_lines(np.array([[20.0, 10.0], [20.0, 150.0]]))  # data coordinates = pixels of the height
    qtbot.waitUntil(lambda: len(dock.profiles) == 2, timeout=5 * DEBOUNCE_MS + 2000)
    assert dock.error.value == "", dock.error.value
    lines = _plotted(dock)
    assert set(lines) == {"line 1 · height red", "line 1 · height green"}
    red = lines["line 1 · height red"]
    x, y = red.get_xdata(), red.get_ydata()
    assert x[0] == 0 and x[-1] == pytest.approx(140 * PX)  # 28 mm
    cols = 10 + x / PX
    np.testing.assert_allclose(y, 1e3 * AMPLITUDE * np.sin(2 * np.pi * cols * PX / WAVELENGTH), atol=1e-3)
    assert dock.axes.get_xlabel() == "distance along the line (mm)" and dock.axes.get_ylabel() == "height (µm)"

    headers, rows = _table(dock)
    assert headers[:4] == ["line", "height layer", "Ra (µm)", "Rq (µm)"] and "Rsk (1)" in headers
    assert "λc (mm)" in headers
    by_layer = {r[1]: dict(zip(headers, r)) for r in rows}
    # auto cut-off: the ISO 4288 table puts Ra ≈ 4.8 µm in the 2.5 mm row, where the Gaussian passes 50 %
    assert float(by_layer["height red"]["λc (mm)"]) == 2.5
    assert by_layer["height red"]["note"] == "ISO 4288 table (Ra)"
    assert float(by_layer["height red"]["Ra (µm)"]) == pytest.approx(0.5 * 2e3 * AMPLITUDE / np.pi, rel=0.02)
    assert float(by_layer["height red"]["Rku (1)"]) == pytest.approx(1.5, abs=0.05)
    assert float(by_layer["height green"]["Ra (µm)"]) > 0  # the skin relief: a finite, positive value

    dock.cutoff.value = 8.0  # transmits 99.9 % at λ = 2.5 mm
    by_layer = {r[1]: dict(zip(headers, r)) for r in _table(dock)[1]}
    assert float(by_layer["height red"]["Ra (µm)"]) == pytest.approx(2e3 * AMPLITUDE / np.pi, rel=0.02)
    assert float(by_layer["height red"]["λc (mm)"]) == 8.0

    # moving the line (a new vertex position) updates the plot after the debounce
    shapes.data = [np.array([[60.0, 10.0], [60.0, 90.0]])]
    qtbot.waitUntil(lambda: _plotted(dock)["line 1 · height red"].get_xdata()[-1] == pytest.approx(80 * PX),
                    timeout=5 * DEBOUNCE_MS + 2000)
    # dragging the line with the mouse in select mode (napari's own mouse bindings): 5 px = 1 mm to the right
    shapes.mode = "select"
    start = (60 * PX, 50 * PX)  # world coordinates (mm) of the line's middle
    _drag(shapes, start, (start[0], start[1] + 5 * PX))
    np.testing.assert_allclose(shapes.data[0][:, 1], [15.0, 95.0])
    qtbot.waitUntil(lambda: _plotted(dock)["line 1 · height red"].get_ydata()[0] == pytest.approx(
        1e3 * AMPLITUDE * np.sin(2 * np.pi * 15 * PX / WAVELENGTH), abs=1e-3), timeout=5 * DEBOUNCE_MS + 2000)
    # a second line and a rectangle (ignored)
    shapes.add_lines(np.array([[10.0, 10.0], [90.0, 150.0]]))
    shapes.add_rectangles(np.array([[5.0, 5.0], [30.0, 30.0]]))
    qtbot.waitUntil(lambda: len(dock.profiles) == 4, timeout=5 * DEBOUNCE_MS + 2000)
    assert "1 non-line shape(s) ignored" in dock.status.value
    diag = _plotted(dock)["line 2 · height green"]
    assert diag.get_xdata()[-1] == pytest.approx(np.floor(np.hypot(80, 140)) * PX)
    assert len(_table(dock)[1]) == 4

    # the roughness profile (high-pass at the table's λc = 8 mm) of the 2.5 mm sine is the sine itself
    dock.plot_what.value = "roughness (high-pass λc)"
    assert dock.axes.get_ylabel() == "roughness (µm)"
    red = _plotted(dock)["line 1 · height red"]
    x, y = red.get_xdata(), red.get_ydata()
    centre = (x > 4.0) & (x < x[-1] - 4.0)  # λc / 2 from the ends
    cols = 15 + x / PX
    np.testing.assert_allclose(y[centre], 1e3 * AMPLITUDE * np.sin(2 * np.pi * cols * PX / WAVELENGTH)[centre],
                               atol=0.05 * 1e3 * AMPLITUDE)
    dock.plot_what.value = "height"

    # units switch: mm on the axis and in the table
    dock.unit.value = "mm"
    assert dock.axes.get_ylabel() == "height (mm)"
    np.testing.assert_allclose(_plotted(dock)["line 1 · height red"].get_ydata().max(), AMPLITUDE, rtol=0.01)

    dock.canvas.draw()
    assert nonblank(np.asarray(dock.canvas.buffer_rgba()))
    qtbot.wait(50)
    assert nonblank(viewer.screenshot(canvas_only=False, flash=False))

    # removing every line empties plot and table
    shapes.selected_data = set(range(len(shapes.data)))
    shapes.remove_selected()
    qtbot.waitUntil(lambda: not dock.profiles, timeout=5 * DEBOUNCE_MS + 2000)
    assert dock.table.rowCount() == 0 and not dock.axes.get_lines()


def test_theme_and_missing_pixel_size(make_napari_viewer, qtbot):
    viewer = make_napari_viewer()
    dock = _dock(viewer)
    qtbot.mouseClick(dock.add_button.native, Qt.MouseButton.LeftButton)
    assert "no height layer" in dock.error.value
    viewer.add_image(np.zeros(SHAPE, np.float32), name="height grey",
                     metadata={"skinps_kind": "height", "skinps_channel": "grey", "pixel_size_mm": None})
    shapes = viewer.add_shapes([np.array([[5.0, 5.0], [5.0, 80.0]])], shape_type="line", name="lines")
    qtbot.waitUntil(lambda: dock.shapes.value is shapes, timeout=2000)
    dock.update_profiles()
    assert "no pixel size" in dock.error.value and dock.table.rowCount() == 0

    viewer.theme = "light"
    assert dock.figure.get_facecolor()[:3] == pytest.approx((1.0, 1.0, 1.0), abs=0.1)
    viewer.theme = "dark"
    assert max(dock.figure.get_facecolor()[:3]) < 0.3
