"""The "Capture" dock on a real viewer with the simulated rig: connect, preview, capture, reconstruct, faults."""

from __future__ import annotations

import numpy as np
import pytest
from qtpy.QtCore import Qt
from widget_helpers import nonblank

from napari_skinps._widgets.capture import PREVIEW_LAYER, CaptureWidget
from napari_skinps._widgets.reconstruction import ReconstructionWidget
from napari_skinps.calibration.exposure import ExposureBalance
from napari_skinps.calibration.file import Calibration, write_calibration
from napari_skinps.hardware.sequence import capture_info, read_capture
from napari_skinps._napari.layers import ACQUISITION_KEY
from napari_skinps.synthetic.rendering import SkinSampleSettings

TIMEOUT_MS = 30_000
SETTINGS = SkinSampleSettings(shape=(64, 64))
CLICK = Qt.MouseButton.LeftButton


def _connected(qtbot, viewer):
    dock = CaptureWidget(viewer)
    dock.sim_settings = SETTINGS
    viewer.window.add_dock_widget(dock, name="Capture", area="right")
    assert dock.port.value == "simulator" and dock.camera.value == "simulated"
    qtbot.mouseClick(dock.connect_button.native, CLICK)
    # connected = the worker has finished too (its result arrives before the buttons are re-enabled)
    qtbot.waitUntil(lambda: (dock.rig is not None and dock.worker is None) or bool(dock.error.value),
                    timeout=TIMEOUT_MS)
    assert dock.error.value == "", dock.error.value
    return dock


def _capture(qtbot, dock):
    qtbot.mouseClick(dock.capture_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.worker is not None, timeout=TIMEOUT_MS)  # after the preview has stopped
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)


def test_connect_preview_capture_and_reconstruct(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = _connected(qtbot, viewer)
    assert "firmware SKINPS-LED 1.0.0-sim" in dock.rig_label.value
    assert dock.capture_button.enabled and not dock.port.enabled

    dock.preview.value = True
    qtbot.waitUntil(lambda: PREVIEW_LAYER in viewer.layers, timeout=TIMEOUT_MS)
    layer = viewer.layers[PREVIEW_LAYER]
    first = np.array(layer.data)
    updates = []
    layer.events.data.connect(lambda e: updates.append(1))
    qtbot.waitUntil(lambda: len(updates) >= 2, timeout=TIMEOUT_MS)  # the preview keeps grabbing
    assert first.shape == (64, 64) and first.mean() > 200  # white dies lit: not a dark frame
    assert tuple(layer.scale) == pytest.approx((SETTINGS.pixel_size_mm,) * 2)

    dock.subject_id.value = "S009"
    dock.site.value = "forehead"
    dock.exposures["blue"].value = 9000
    dock.output.value = str(tmp_path / "S009")
    _capture(qtbot, dock)  # stops the preview first, then captures
    assert dock.preview_worker is None and not dock.preview.value
    assert "captured 12 frames" in dock.status.value and dock.progress.value == 100, dock.error.value
    acq = read_capture(tmp_path / "S009.skinps.tif")
    assert acq.exposure_times_s["blue"] == 0.009 and acq.metadata.body_site == "forehead"
    for ch in ("red", "green", "blue"):
        layer = viewer.layers[f"S009 {ch}"]
        assert layer.data.shape == (4, 64, 64)
        assert tuple(layer.scale) == pytest.approx((1.0, SETTINGS.pixel_size_mm, SETTINGS.pixel_size_mm))
        np.testing.assert_array_equal(layer.data, acq.raw_stack(ch))
        assert layer.metadata[ACQUISITION_KEY] is dock.result.acquisition

    # ready for the Reconstruction dock: it lists the capture and reconstructs it against the rig's truth
    recon = ReconstructionWidget(viewer)
    viewer.window.add_dock_widget(recon, name="Reconstruction", area="right")
    assert recon.acquisition.value is dock.result.acquisition
    qtbot.mouseClick(recon.run_button.native, CLICK)
    qtbot.waitUntil(lambda: recon.worker is None, timeout=60_000)
    assert "mean angular error" in recon.results.value, recon.error.value
    assert nonblank(viewer.screenshot(canvas_only=True))
    dock.close()
    assert dock.rig is None


def test_ports_and_exposures_from_a_calibration(make_napari_viewer, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = CaptureWidget(viewer)
    assert dock.port.choices[-1] == "simulator" and "opencv" in dock.camera.choices
    balance = ExposureBalance(("red", "blue"), np.ones(2), {"red": 0.0045, "blue": 0.012}, "red", 0.0)
    cal = write_calibration(Calibration(exposure=balance), tmp_path / "rig.json")
    dock.calibration.value = str(cal)
    assert [dock.exposures[c].value for c in ("red", "green", "blue")] == [4500, 8000, 12000]
    assert not dock.capture_button.enabled and not dock.preview.enabled  # not connected yet
    dock.capture()
    assert dock.error.value == "connect the controller first"
    dock.close()


def test_names_as_subject_id_are_refused_before_the_capture_job(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = _connected(qtbot, viewer)
    dock.output.value = str(tmp_path / "named")
    for name in ("Jane Doe", "Doe, J.", "O'Brien", "", "  "):
        dock.subject_id.value = name
        dock.capture()
        assert dock.worker is None and "pseudonymous code" in dock.error.value, (name, dock.error.value)
    assert list(tmp_path.iterdir()) == []
    dock.subject_id.value = " S012 "  # surrounding blanks are trimmed, as the CLI's capture_metadata does
    dock.error.value = ""
    _capture(qtbot, dock)
    assert read_capture(tmp_path / "named.skinps.tif").metadata.subject_id == "S012", dock.error.value
    dock.close()


def test_fault_and_abort_show_where_the_frames_went(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = _connected(qtbot, viewer)
    dock.subject_id.value = "S010"
    dock.output.value = str(tmp_path / "S010.skinps.tif")
    dock.rig.server.inject("wrong_checksum", count=None, after=4 + 2)  # ALLOFF, 3 × EXPOSE, 2 frames
    _capture(qtbot, dock)
    dock.rig.server.clear_faults()
    assert dock.status.value == "failed" and "capture failed" in dock.error.value and "checksum" in dock.error.value
    assert "2 of 12 frames taken; they were kept in" in dock.error.value
    assert str(tmp_path / "S010.incomplete.skinps.tif") in dock.error.value
    assert "S010 red" not in viewer.layers  # an incomplete capture is not offered for reconstruction
    assert not (tmp_path / "S010.skinps.tif").exists()

    for colour in ("red", "green", "blue"):  # 0.2 s a frame: long enough to click Abort mid-way
        dock.exposures[colour].value = 200_000
    qtbot.mouseClick(dock.capture_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.progress.value >= 10, timeout=TIMEOUT_MS)
    qtbot.mouseClick(dock.abort_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert dock.status.value == "aborted" and "capture aborted (" in dock.error.value
    kept = tmp_path / "S010.incomplete-2.skinps.tif"
    info = capture_info(read_capture(kept, allow_incomplete=True))
    assert info["reason"] == "aborted" and 1 <= info["frames_taken"] < 12
    dock.close()


def test_polarised_capture_turns_the_motorised_analyser_without_asking(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = _connected(qtbot, viewer)
    assert dock.rig.controller.has_analyser and "motorised analyser" in dock.rig_label.value
    asked = []
    dock._relay.polariser.connect(asked.append)  # the "turn the analyser, then Continue" request
    dock.subject_id.value = "S011"
    dock.polarised.value = True
    dock.output.value = str(tmp_path / "S011")
    _capture(qtbot, dock)
    assert "captured 24 frames" in dock.status.value, dock.error.value
    assert asked == [] and not dock.continue_button.visible
    acq = read_capture(tmp_path / "S011.skinps.tif")
    assert acq.polariser == ("parallel",) * 4 + ("crossed",) * 4
    assert capture_info(acq)["analyser"] == "motor"
    green = acq.images[..., acq.channels.index("green")].astype(float)
    # parallel passes the specular light the crossed analyser blocks: measured 1.08× at 64 px
    assert green[:4].mean() > 1.04 * green[4:].mean(), (green[:4].mean(), green[4:].mean())
    dock.close()
