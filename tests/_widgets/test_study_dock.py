"""The "Study" dock on a real viewer and a real, small study (conftest ``small_study``: 3 subjects × 2 visits at
64 px, 0.1 mm pixels; S002 placebo, its follow-up the same relief repositioned; S003 V0 corrupted before the run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.study import COLUMNS, StudyWidget

PX = 0.1
TIMEOUT_MS = 180_000


def _table(dock) -> list[dict]:
    t = dock.table
    return [{c: t.item(i, j).text() for j, c in enumerate(COLUMNS)} for i in range(t.rowCount())]


def _click_row(qtbot, dock, i):
    rect = dock.table.visualItemRect(dock.table.item(i, 0))
    qtbot.mouseClick(dock.table.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())


def test_open_browse_compare_and_rerun(make_napari_viewer, qtbot, study_copy):
    _, out = study_copy
    viewer = make_napari_viewer(show=True)
    dock = StudyWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Study", area="right")
    dock.folder.value = str(out)  # the folder alone: study.json names its manifest (relative to the folder)
    qtbot.mouseClick(dock.open_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    assert "no manifest" not in dock.summary.value and dock.view.manifest is not None
    rows = _table(dock)
    assert [(r["subject"], r["visit"], r["status"]) for r in rows] == [
        ("S001", "V0", "done (baseline)"), ("S001", "V1", "done"), ("S002", "V0", "done (baseline)"),
        ("S002", "V1", "done"), ("S003", "V0", "failed (baseline)"), ("S003", "V1", "done")]
    assert rows[4]["reason"] and rows[1]["reason"] == ""
    assert "1 failed" in dock.summary.value
    assert dock.ps_method.value == "lsq" and dock.correction.value == "auto"  # the study's settings

    _click_row(qtbot, dock, 3)  # S002 V1: its acquisition and results
    assert dock.selected_row().key == ("S002", "forehead", "V1")
    names = [ly.name for ly in viewer.layers]
    for name in ("S002/forehead/V1 red", "S002/forehead/V1 height red", "S002/forehead/V1 height corrected",
                 "S002/forehead/V1 relief corrected"):
        assert name in names, names
    relief = viewer.layers["S002/forehead/V1 relief corrected"]
    assert tuple(relief.scale) == pytest.approx((PX, PX)) and [str(u) for u in relief.units] == ["millimeter"] * 2
    assert relief.visible and relief.data.shape == (64, 64) and relief.metadata["unit"] == "µm"
    assert np.nanstd(relief.data) > 1  # skin microrelief: µm, not mm

    qtbot.mouseClick(dock.pair_button.native, Qt.MouseButton.LeftButton)
    assert dock.error.value == "", dock.error.value
    base = viewer.layers["S002/forehead/V1 vs V0: baseline V0 relief (µm)"]
    follow = viewer.layers["S002/forehead/V1 vs V0: follow-up V1 relief (µm)"]
    diff = viewer.layers["S002/forehead/V1 vs V0: difference (µm)"]
    for layer in (base, follow, diff):
        assert tuple(layer.scale) == pytest.approx((PX, PX)) and layer.visible
        assert [str(u) for u in layer.units] == ["millimeter"] * 2
    assert follow.translate[1] > 64 * PX and diff.translate[1] > follow.translate[1]  # side by side
    lo, hi = diff.contrast_limits
    assert lo == pytest.approx(-hi) and hi > 0 and diff.metadata["unit"] == "µm"  # centred on 0
    ok = np.isfinite(diff.data) & np.isfinite(base.data)
    assert ok.mean() > 0.7
    # placebo: the same relief, repositioned; registered, the difference (µm) is small next to the relief (µm)
    assert np.std(diff.data[ok]) < 0.15 * np.std(base.data[ok]), (np.std(diff.data[ok]), np.std(base.data[ok]))
    assert np.std(diff.data[ok]) > 0.01 * np.std(base.data[ok])  # in µm too (not 1000× small: mm read as µm)
    assert 0.8 < np.nanstd(follow.data) / np.nanstd(base.data) < 1.25  # the same relief on the same µm scale
    assert follow.contrast_limits == pytest.approx(base.contrast_limits)
    assert not viewer.layers["S002/forehead/V1 relief corrected"].visible
    shot = viewer.screenshot(canvas_only=True, flash=False)
    assert nonblank(shot, min_colours=20)

    done = out / "acquisitions" / "S002" / "forehead" / "V1" / "done.json"
    old_key = json.loads(done.read_text())["key"]
    dock.ps_method.value = "robust"
    qtbot.mouseClick(dock.rerun_button.native, Qt.MouseButton.LeftButton)
    assert dock.worker is not None and not dock.rerun_button.enabled
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "" and dock.outcome.status == "done", dock.error.value
    assert json.loads(done.read_text())["key"] == dock.outcome.key != old_key
    assert dock.progress.value == 100 and "pair S002/forehead/V1 done" in dock.status.value
    assert _table(dock)[3]["status"] == "changed" and dock.selected_row().key == ("S002", "forehead", "V1")


def test_a_folder_that_is_no_study_is_named_in_the_dock(make_napari_viewer, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = StudyWidget(viewer)
    dock.folder.value = str(tmp_path)
    dock.open()
    assert dock.error.value.startswith("Study folder:") and "not a study folder" in dock.error.value
    assert dock.table.rowCount() == 0 and not dock.rerun_button.enabled
