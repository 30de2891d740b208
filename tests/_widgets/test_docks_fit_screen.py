"""Issue 16 item 1: every dock the plugin contributes fits 1920 × 1080 and stays usable at 1366 × 768.

Each dock listed in ``napari.yaml`` is added to a real, shown napari window resized to the screen; its minimum
height (napari's dock wrapper with its title bar included) must fit the height left by napari's menu and status
bars, measured on that window, its minimum width must leave the canvas ≥ 60 % of the screen, and the window must
not have grown past the screen — alone, and stacked under the Reconstruction dock, which a user keeps open (the
screenshot script's window grew to 1202–1428 px that way).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml

MANIFEST = Path(__file__).resolve().parents[2] / "src" / "napari_skinps" / "napari.yaml"
SCREENS = [(1920, 1080), (1366, 768)]
MAX_WIDTH_FRACTION = 0.4


def _docks() -> list[tuple[str, str]]:
    """``(display name, python_name)`` of every widget contribution in the manifest."""
    contributions = yaml.safe_load(MANIFEST.read_text(encoding="utf-8"))["contributions"]
    python_names = {c["id"]: c["python_name"] for c in contributions["commands"]}
    return [(w["display_name"], python_names[w["command"]]) for w in contributions["widgets"]]


DOCKS = _docks()


def test_the_manifest_lists_every_dock():
    names = {name for name, _ in DOCKS}
    assert {"Reconstruction", "Capture", "Wrinkles & roughness", "Height profiles", "Interreflection correction",
            "Calibration", "Validation", "Polarisation"} <= names


def _add(viewer, name, python_name):
    module, _, cls = python_name.partition(":")
    dock = getattr(importlib.import_module(module), cls)(viewer)
    viewer.window.add_dock_widget(dock, name=name, area="right")
    return dock.parentWidget()  # napari's QtViewerDockWidget, its title bar included


@pytest.mark.parametrize("screen", SCREENS, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name, python_name", DOCKS, ids=[name for name, _ in DOCKS])
def test_dock_fits_the_screen_alone_and_under_the_reconstruction_dock(make_napari_viewer, qtbot, name,
                                                                       python_name, screen):
    from qtpy.QtWidgets import QApplication

    viewer = make_napari_viewer(show=True)
    window = viewer.window._qt_window
    window.showNormal()
    window.resize(*screen)
    wrappers = [_add(viewer, name, python_name)]
    if name != "Reconstruction":
        wrappers.insert(0, _add(viewer, "Reconstruction", dict(DOCKS)["Reconstruction"]))
    window.resize(*screen)
    QApplication.processEvents()
    qtbot.wait(50)
    usable = screen[1] - window.menuBar().height() - window.statusBar().height()
    assert 0 < window.menuBar().height() < 60 and 0 < window.statusBar().height() < 60  # real bars measured
    for wrapper in wrappers:
        assert wrapper.widget().minimumSizeHint().height() <= wrapper.minimumSizeHint().height() <= usable
        assert wrapper.minimumSizeHint().width() <= MAX_WIDTH_FRACTION * screen[0]
        assert wrapper.isVisible() and wrapper.height() <= usable
    assert sum(w.minimumSizeHint().height() for w in wrappers) <= usable  # stacked, they still fit
    assert window.height() <= screen[1] and window.width() <= screen[0]  # the window did not grow


def test_a_longer_text_widens_the_dock_instead_of_being_cut_off(make_napari_viewer, qtbot):
    """The Reconstruction dock's results summary (lines of ~80 characters) is shown whole, not clipped."""
    from qtpy.QtWidgets import QApplication

    viewer = make_napari_viewer(show=True)
    window = viewer.window._qt_window
    window.showNormal()
    window.resize(1920, 1080)
    wrapper = _add(viewer, "Reconstruction", dict(DOCKS)["Reconstruction"])
    dock = wrapper.widget()
    QApplication.processEvents()
    before = wrapper.width()
    dock.results.value = "\n".join(["green: PS 840 ms, integration (dct) 369 ms, valid px 1000000, "
                                     "mean angular error 2.77°"] * 4)
    QApplication.processEvents()
    qtbot.wait(100)
    content = dock.scroll.widget()
    assert dock.scroll.viewport().width() >= content.minimumSizeHint().width() > before / 2
    assert content.width() <= dock.scroll.viewport().width()  # nothing cut off on the right
    assert wrapper.width() <= MAX_WIDTH_FRACTION * 1920 and window.width() == 1920
