"""The Capture dock's "multiplexed" option on a real viewer with the simulated rig: 4 RGB frames, shown as layers,
reconstructed by the Reconstruction dock."""

from __future__ import annotations

import numpy as np
from qtpy.QtCore import Qt

from napari_skinps._widgets.capture import CaptureWidget
from napari_skinps._widgets.reconstruction import ReconstructionWidget
from napari_skinps.hardware.sequence import read_capture
from napari_skinps.synthetic.rendering import SkinSampleSettings

TIMEOUT_MS = 30_000
CLICK = Qt.MouseButton.LeftButton


def test_multiplexed_capture_from_the_dock(make_napari_viewer, qtbot, tmp_path):
    viewer = make_napari_viewer(show=True)
    dock = CaptureWidget(viewer)
    dock.sim_settings = SkinSampleSettings(shape=(48, 48))
    viewer.window.add_dock_widget(dock, name="Capture", area="right")
    assert dock.multiplexed.native.isVisibleTo(dock) and not dock.multiplexed.value  # default: sequential
    dock.multiplexed.value = True  # before connecting: the simulated rig's camera is then RGB
    qtbot.mouseClick(dock.connect_button.native, CLICK)
    qtbot.waitUntil(lambda: (dock.rig is not None and dock.worker is None) or bool(dock.error.value),
                    timeout=TIMEOUT_MS)
    assert dock.error.value == "" and dock.rig.camera.info.channels == 3
    dock.subject_id.value = "S021"
    dock.output.value = str(tmp_path / "S021_mx")
    qtbot.mouseClick(dock.capture_button.native, CLICK)
    qtbot.waitUntil(lambda: dock.worker is not None, timeout=TIMEOUT_MS)
    qtbot.waitUntil(lambda: dock.worker is None, timeout=TIMEOUT_MS)
    assert "captured 4 frames" in dock.status.value and dock.progress.value == 100, dock.error.value
    acq = read_capture(tmp_path / "S021_mx.skinps.tif")
    assert acq.images.shape == (4, 48, 48, 3) and len(acq.metadata.extra["multiplex"]["frames"]) == 4
    shown = viewer.layers["S021_mx red"] if "S021_mx red" in viewer.layers else viewer.layers["S021 red"]
    np.testing.assert_array_equal(shown.data, acq.raw_stack("red"))  # the frames as captured, per channel

    recon = ReconstructionWidget(viewer)  # it lists the capture and reconstructs it against the rig's truth
    viewer.window.add_dock_widget(recon, name="Reconstruction", area="right")
    qtbot.mouseClick(recon.run_button.native, CLICK)
    qtbot.waitUntil(lambda: recon.worker is None, timeout=60_000)
    assert recon.acquisition.value is dock.result.acquisition, recon.error.value
    errors = [float(part.split("mean angular error")[1].split("°")[0]) for part in
              recon.results.value.split("\n") if "mean angular error" in part]
    assert errors and max(errors) < 8.0  # unmixed and regrouped: a wrong regrouping gives tens of degrees
