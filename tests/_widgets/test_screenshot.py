"""The README screenshot: the sample skin patch reconstructed with every channel, relief shown in 3D.

Writes ``docs/screenshot.png`` only when ``SKINPS_WRITE_SCREENSHOT=1`` (otherwise into ``tmp_path``).
Uses the bundled sample when it is installed; without it, a 256 × 256 render with the same settings (the full
1000 × 1000 render takes a while), unless the screenshot is to be written.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from widget_helpers import nonblank
from qtpy.QtCore import Qt

from napari_skinps.synthetic import sample
from napari_skinps._widgets.reconstruction import ReconstructionWidget

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_readme_screenshot(make_napari_viewer, qtbot, tmp_path, monkeypatch):
    from skimage.io import imsave

    write_docs = os.environ.get("SKINPS_WRITE_SCREENSHOT") == "1"
    if not sample.SAMPLE_PATH.is_file() and not write_docs:
        from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample

        monkeypatch.setattr(sample, "load_sample", lambda: render_skin_sample(SkinSampleSettings(shape=(256, 256))))
    viewer = make_napari_viewer(show=True)
    viewer.window._qt_window.resize(1400, 800)
    viewer.open_sample("napari-skinps", "skin_forehead")
    dock = ReconstructionWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Reconstruction", area="right")
    for box in dock.channel_boxes.values():
        box.value = box.enabled
    assert dock.selected_channels() == ["red", "green", "blue", "white", "grey"]

    qtbot.mouseClick(dock.run_button.native, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=120_000)
    assert dock.error.value == "", dock.error.value
    for ch in dock.selected_channels():
        assert np.isfinite(viewer.layers[f"height {ch}"].data).mean() > 0.9
    qtbot.wait(100)
    assert nonblank(viewer.screenshot(canvas_only=False, flash=False))

    viewer.dims.ndisplay = 3  # the dock shows its Surface alone, tilted (viewer3d.Surface3D)
    qtbot.wait(200)
    assert [ly.name for ly in viewer.layers if ly.visible] == ["surface"]
    shot = viewer.screenshot(canvas_only=False, flash=False)
    assert nonblank(shot, min_colours=1000)
    out = DOCS / "screenshot.png" if write_docs else tmp_path / "screenshot.png"
    imsave(out, shot, check_contrast=False)
    assert out.stat().st_size > 10_000
