"""The "Polarisation" dock on the shipped polarised sample: one result layer left visible, a Umov table whose
cells fit their columns on one line, the fit written with proper signs and flagged when its R² is weak, and the
separated specular light against the renderer's own specular truth."""

from __future__ import annotations

import re

from qtpy.QtCore import Qt

from napari_skinps._napari.sample_data import POLARISED_SAMPLE
from napari_skinps._widgets.polarisation import PolarisationWidget
from napari_skinps.polarisation.workflow import UMOV_WEAK_R2
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised
from napari_skinps.synthetic.skin_surface import skin_height_field

TIMEOUT_MS = 120_000


def test_polarised_sample_in_the_dock(make_napari_viewer, qtbot):
    viewer = make_napari_viewer(show=True)
    viewer.open_sample("napari-skinps", "polarised_skin")  # File > Open Sample
    before = {ly.name for ly in viewer.layers}
    dock = PolarisationWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Polarisation", area="right")
    assert dock.acquisition.value is not None and dock.acquisition.value.polariser is not None
    qtbot.mouseClick(dock.separate_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value

    new = [ly for ly in viewer.layers if ly.name not in before]
    assert len(new) == 9
    assert [ly.name for ly in new if ly.visible] == ["specular red"]

    # the specular image against the renderer's noise-free truth (parallel − crossed), 16-bit full scale
    s = POLARISED_SAMPLE
    surface = skin_height_field(s["shape"], pixel_size_mm=s["pixel_size_mm"], seed=s["seed"])
    truth = render_polarised(surface.height_mm, pixel_size_mm=s["pixel_size_mm"],
                             light_dirs=light_ring(4, s["slant_deg"], s["azimuth0_deg"]), bit_depth=16,
                             seed=s["seed"]).specular[..., 0] * 65535
    spec = viewer.layers["specular red"].data
    assert abs(spec.mean() / truth.mean() - 1) < 0.1, (spec.mean(), truth.mean())

    table = dock.table.native
    assert not table.wordWrap() and table.rowCount() == 4 and table.columnCount() == 6
    fm = table.fontMetrics()
    for col in range(table.columnCount()):  # every cell's text fits its column on one line
        widest = max(fm.horizontalAdvance(table.item(r, col).text()) for r in range(table.rowCount()))
        assert table.columnWidth(col) >= widest, (col, table.columnWidth(col), widest)

    text = dock.fit_label.value
    assert "+ -" not in text and "+ −" not in text
    lines = text.split("\n")
    assert len(lines) == 3
    for line, (ch, fit) in zip(lines, dock.result.umov.items()):
        m = re.search(r"P ≈ (\S+)/albedo ([+−]) (\d\.\d+) \(R² (-?\d\.\d+)\)", line)
        assert m and line.startswith(ch), line
        b = float(m[3]) * (-1 if m[2] == "−" else 1)
        assert abs(b - fit.b) < 1e-4 and abs(float(m[4]) - fit.r2) < 1e-3
        assert ("weak" in line) == (fit.r2 < UMOV_WEAK_R2)
    weak = any(f.r2 < UMOV_WEAK_R2 for f in dock.result.umov.values())
    assert ("e0a030" in dock.fit_label.native.styleSheet()) == weak
