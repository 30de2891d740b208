"""The "Capture" dock's progress bar on a real viewer with the simulated rig: it counts the frames the camera
has actually delivered (never ahead, never more than the frame in progress behind), stays at the frames taken
after an abort, and the simulated camera has the library's default size (as ``skinps capture --simulate``)."""

from __future__ import annotations

import argparse
import threading

from qtpy.QtCore import Qt

from napari_skinps._widgets.capture import CaptureWidget
from napari_skinps.cli.commands import capture as capture_command
from napari_skinps.hardware.camera_sim import DEFAULT_SIM_SETTINGS
from napari_skinps.hardware.sequence import capture_info, read_capture

TIMEOUT_MS = 60_000
CLICK = Qt.MouseButton.LeftButton


def _connect(qtbot, viewer):
    dock = CaptureWidget(viewer)  # sim_settings left at the library's default
    viewer.window.add_dock_widget(dock, name="Capture", area="right")
    qtbot.mouseClick(dock.connect_button.native, CLICK)
    qtbot.waitUntil(lambda: (dock.rig is not None and dock.worker is None) or bool(dock.error.value),
                    timeout=TIMEOUT_MS)  # connected: the worker's result and its end (buttons re-enabled)
    assert dock.error.value == "", dock.error.value
    return dock


def _count_frames(camera):
    """Wrap the camera's grab: the number of frames it has returned so far (worker thread)."""
    done, lock, grab = [0], threading.Lock(), camera.grab

    def counted(*args, **kwargs):
        frame = grab(*args, **kwargs)
        with lock:
            done[0] += 1
        return frame

    camera.grab = counted
    return done


def test_progress_counts_frames_and_stays_after_abort(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = _connect(qtbot, viewer)
    size = DEFAULT_SIM_SETTINGS.shape
    assert dock.rig.camera.info.shape == size  # the GUI's simulated camera: the library default ...
    parser = argparse.ArgumentParser()
    capture_command.add_parser(parser.add_subparsers())
    cli = parser.parse_args(["capture", "--simulate", "--subject-id", "S1", "-o", "x"])
    assert (cli.size, cli.size) == size  # ... which is also the CLI's

    done = _count_frames(dock.rig.camera)
    seen = []
    dock.progress.changed.connect(lambda v: seen.append((v, done[0], dock.status.value)))
    dock.subject_id.value = "S011"
    dock.output.value = str(tmp_path / "S011.skinps.tif")
    qtbot.mouseClick(dock.capture_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.worker is not None, timeout=TIMEOUT_MS)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.error.value == "" and done[0] == 12 and dock.progress.value == 100
    during = [(v, n) for v, n, _ in seen if 0 < v < 100]
    assert len(during) >= 2  # (how often the GUI thread repaints depends on the machine)
    for value, n in during:  # frames delivered when the bar moved: the bar shows n or the one in progress
        assert 100 * (n - 1) / 12 - 0.5 <= value <= 100 * n / 12 + 0.5, (value, n)
    assert any("frames taken" in text for _, _, text in seen)

    for colour in ("red", "green", "blue"):  # 0.2 s a frame: time to abort mid-way
        dock.exposures[colour].value = 200_000
    dock.output.value = str(tmp_path / "S012.skinps.tif")
    qtbot.mouseClick(dock.capture_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.progress.value >= 25, timeout=TIMEOUT_MS)
    qtbot.mouseClick(dock.abort_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.status.value == "aborted"
    taken = capture_info(read_capture(tmp_path / "S012.incomplete.skinps.tif", allow_incomplete=True))["frames_taken"]
    assert 3 <= taken < 12
    assert dock.progress.value == round(100 * taken / 12) < 100  # not 100 % after an abort
    dock.close()
