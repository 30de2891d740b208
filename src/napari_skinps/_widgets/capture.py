"""The "Capture" dock: connect the LED controller (or the simulator) and a camera, preview, capture, abort.

A thin view over :mod:`._capture_jobs` (``hardware.rig.open_rig``, ``hardware.sequence.capture``,
``_napari.layers.acquisition_layers``), each run in a napari thread worker (:class:`._worker.WorkerDockMixin`) so the UI
never freezes. The captured
acquisition is added as layers carrying it in their metadata, so the Reconstruction dock lists it.

The progress bar counts frames taken (the capture reports before each frame how many are done; the status says
"k of n frames taken"); after an abort or a fault it stays at the frames taken, which are kept in the
incomplete file. The simulated rig's image size is the library's (``hardware.camera_sim.DEFAULT_SIM_SETTINGS``,
as ``skinps capture --simulate``). "multiplexed" takes 4 RGB frames with three LEDs lit at once
(``CapturePlan.multiplexed``, docs/multiplexing.md); the simulated rig's camera is RGB when it is ticked at
connection time.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FileEdit, Label, LineEdit, ProgressBar, PushButton, SpinBox
from qtpy.QtCore import QObject, Signal
from qtpy.QtWidgets import QWidget

from ..acquisition import CHANNELS
from ..errors import SkinpsError
from ..hardware.camera import DEFAULT_BACKEND, camera_backends
from ..hardware.capture_records import DEFAULT_EXPOSURES_US, CapturePlan, capture_metadata
from ..hardware.protocol import MAX_EXPOSURE_US
from ..hardware.rig import SIMULATOR, list_controller_ports, load_capture_calibration
from ._capture_jobs import camera_spec, capture_job, connect_job, operator_polariser, preview_frames
from ._layer_update import add_or_update_layers
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin

__all__ = ["CaptureWidget"]

PREVIEW_LAYER = "capture preview"
COLOURS = CHANNELS  # red, green, blue, white: the dies of each LED, in the acquisition's channel order


class _Relay(QObject):
    """Carries reports from worker threads to the GUI thread (queued signals)."""

    progress = Signal(str, float)
    polariser = Signal(str)


class CaptureWidget(WorkerDockMixin, QWidget):
    """Dock widget: rig connection, live preview, per-colour exposures, capture with progress and abort."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.rig = None  #: the open :class:`~napari_skinps.hardware.rig.Rig`
        self.result = None  #: the last :class:`~napari_skinps.hardware.capture_records.CaptureResult`
        self.worker = self.preview_worker = None  # the connect/capture worker (WorkerDockMixin), the preview
        self.sim_settings = None  #: ``SkinSampleSettings`` of the simulated rig (None: the library's default)
        self._n_frames, self._stopped_at = 0, None  # the running capture's frames; the bar's value after a stop
        self._latest = None  # the newest (message, fraction) the capture reported (set in the worker thread)
        self._abort, self._proceed, self._stop_preview = threading.Event(), threading.Event(), threading.Event()
        self._after_preview = None  # what to run once the preview worker has stopped (a capture)
        self._relay = _Relay()
        self._relay.progress.connect(self._on_progress)
        self._relay.polariser.connect(self._ask_polariser)

        self.port = ComboBox(label="controller", choices=list_controller_ports(), value=SIMULATOR)
        self.refresh_button = PushButton(text="Rescan ports")
        self.camera = ComboBox(label="camera", choices=camera_backends(), value=DEFAULT_BACKEND)
        self.camera_device = LineEdit(label="camera device", value="",
                                      tooltip="opencv: index (0) or path; replay: folder or .skinps.tif")
        self.calibration = FileEdit(label="calibration", mode="r", filter="*.skinps.tif *.json", value="")
        self.connect_button = PushButton(text="Connect")
        self.rig_label = Label(value="not connected")
        self.preview = CheckBox(text="live preview (white)", value=False, enabled=False)
        self.exposures = {c: SpinBox(label=f"{c} exposure (µs)", min=1, max=MAX_EXPOSURE_US,
                                     value=DEFAULT_EXPOSURES_US[c]) for c in COLOURS}
        self.white = CheckBox(text="also white", value=False)
        self.polarised = CheckBox(text="polarised (parallel, then crossed)", value=False)
        self.multiplexed = CheckBox(text="multiplexed (4 RGB frames)", value=CapturePlan.multiplexed,
                                    tooltip="frame k lights LED k red, LED k+1 green, LED k+2 blue at once (needs an "
                                            "RGB camera; tick it before connecting the simulated rig)")
        self.subject_id = LineEdit(label="subject ID", value="", tooltip="pseudonymous code such as S017, never a name")
        self.site = LineEdit(label="body site", value="")
        self.output = FileEdit(label="save as", mode="w", filter="*.skinps.tif", value="")
        self.capture_button = PushButton(text="Capture", enabled=False)
        self.abort_button = PushButton(text="Abort", enabled=False)
        self.continue_button = PushButton(text="Continue", visible=False)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status, self.error = Label(value=""), Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.rig_label, self.status, self.error):
            label.native.setWordWrap(True)
        row = lambda *w: Container(widgets=list(w), layout="horizontal", labels=False)  # noqa: E731
        self._form = Container(widgets=[
            self.port, self.refresh_button, self.camera, self.camera_device, self.calibration, self.connect_button,
            self.rig_label, self.preview, *self.exposures.values(), row(self.white, self.polarised), self.multiplexed,
            self.subject_id, self.site, self.output, row(self.capture_button, self.abort_button),
            self.continue_button, self.progress, self.status, self.error])
        layout = scrolled_layout(self)
        layout.addWidget(self._form.native)
        layout.addStretch(1)

        self.refresh_button.changed.connect(self._rescan)
        self.calibration.changed.connect(self._on_calibration)
        self.connect_button.changed.connect(self.toggle_connection)
        self.preview.changed.connect(self._on_preview_toggled)
        self.capture_button.changed.connect(self.capture)
        self.abort_button.changed.connect(self.abort)
        self.continue_button.changed.connect(self._continue)

    # ----------------------------------------------------------------------------- connection
    def _rescan(self, *_):
        self.port.choices = list_controller_ports()

    def _calibration_path(self) -> Path | None:
        value = self.calibration.value
        return Path(value) if value and str(value) not in ("", ".") and Path(value).is_file() else None

    def _on_calibration(self, *_):
        path = self._calibration_path()
        if path is None:
            return
        try:
            self._prefill(load_capture_calibration(path).exposures_us)
        except (OSError, ValueError) as exc:
            self.error.value = f"calibration: {exc}"

    def _prefill(self, exposures_us: dict) -> None:
        for colour, us in exposures_us.items():
            if colour in self.exposures:
                self.exposures[colour].value = int(us)

    def toggle_connection(self, *_):
        """Connect (in a worker) or disconnect."""
        if self.rig is not None:
            self.disconnect()
            return
        from napari.qt.threading import create_worker

        spec = camera_spec(self.camera.value, self.camera_device.value)
        rgb = {"sensor": "rgb"} if self.multiplexed.value and spec == "sim" else None  # what multiplexing needs
        worker = create_worker(connect_job, self.port.value, spec, calibration=self._calibration_path(),
                               sim_settings=self.sim_settings, camera_options=rgb, _ignore_errors=True)
        self._start(worker, self._on_connected, f"connecting to {self.port.value}…")

    def _on_connected(self, rig) -> None:
        self.rig = rig
        self.rig_label.value = f"firmware {rig.description}"
        self._prefill(rig.exposures_us)
        self.connect_button.text = "Disconnect"
        self.status.value = "connected"

    def disconnect(self) -> None:
        """Stop the preview and close the rig (LEDs off)."""
        self._stop_preview.set()
        self.preview.value = False
        if self.rig is not None:
            rig, self.rig = self.rig, None
            if self.preview_worker is None:
                rig.close()
            else:  # the preview may be using the controller: close once it has stopped
                self.preview_worker.finished.connect(rig.close)
        self.rig_label.value = "not connected"
        self.connect_button.text = "Connect"
        self._update_enabled()

    # ----------------------------------------------------------------------------- preview
    def _on_preview_toggled(self, on: bool) -> None:
        if not on:
            self._stop_preview.set()
            return
        if self.rig is None or self.preview_worker is not None:
            return
        from napari.qt.threading import create_worker

        self._stop_preview.clear()
        # every LED is lit for the preview: a quarter of the one-LED white exposure keeps the capture's brightness
        n_leds = self.rig.controller.info.n_leds
        worker = create_worker(preview_frames, self.rig, colour="white",
                               exposure_us=max(1, self.exposures["white"].value // n_leds),
                               stop=self._stop_preview, _ignore_errors=True)
        worker.yielded.connect(self._show_preview)
        worker.errored.connect(self._on_error)
        worker.finished.connect(self._on_preview_finished)
        self.preview_worker = worker
        worker.start()

    def _show_preview(self, image: np.ndarray) -> None:
        px = self.rig.pixel_size_mm if self.rig is not None and self.rig.pixel_size_mm else 1.0
        top = float(self.rig.camera.info.saturation_level) if self.rig is not None else float(image.max() or 1)
        add_or_update_layers(self.viewer, [(image, {"name": PREVIEW_LAYER, "scale": (px, px), "colormap": "gray",
                                                    "contrast_limits": (0.0, top),
                                                    "metadata": {"kind": "preview"}}, "image")])

    def _on_preview_finished(self) -> None:
        self.preview_worker = None
        if self.preview.value and self.rig is None:
            self.preview.value = False
        self._update_enabled()
        pending, self._after_preview = self._after_preview, None
        if pending is not None:
            pending()

    # ----------------------------------------------------------------------------- capture
    def plan(self) -> CapturePlan:
        """The capture plan the fields describe (raises :class:`CaptureSetupError` for bad values)."""
        colours = COLOURS if self.white.value else COLOURS[:3]
        return CapturePlan(exposures_us={c: int(self.exposures[c].value) for c in colours}, colours=colours,
                           polariser_states=("parallel", "crossed") if self.polarised.value else ("none",),
                           multiplexed=self.multiplexed.value)

    def capture(self, *_):
        """Stop the preview, then capture in a worker; the result is added as layers."""
        if self.rig is None:
            self.error.value = "connect the controller first"
            return
        output = str(self.output.value or "")
        try:  # the subject-ID rule (capture_metadata → AcquisitionMetadata), before anything starts
            metadata = capture_metadata(self.subject_id.value, body_site=self.site.value)
        except SkinpsError as exc:
            self.error.value = str(exc)
            return
        if output in ("", "."):
            self.error.value = "choose where to save the acquisition ('save as')"
            return
        if self.preview_worker is not None:
            self._after_preview = self.capture
            self.preview.value = False
            return
        from napari.qt.threading import create_worker

        try:
            plan = self.plan()
        except SkinpsError as exc:
            self.error.value = str(exc)
            return
        self._abort.clear()
        self._n_frames, self._stopped_at, self._latest = plan.n_frames, None, None
        set_polariser = operator_polariser(self._relay.polariser.emit, self._proceed, self._abort,
                                           camera=self.rig.camera)  # not called when the controller has a motor
        worker = create_worker(capture_job, self.rig, plan, output=Path(output), abort=self._abort,
                               metadata=metadata,
                               progress=self._report, set_polariser=set_polariser, _ignore_errors=True)
        self._start(worker, self._on_captured, "capturing…")

    def abort(self, *_):
        """Stop the capture before its next frame; the frames taken are kept as an incomplete file."""
        self._abort.set()
        self.status.value = "aborting…"

    def _ask_polariser(self, state: str) -> None:
        self.status.value = f"turn the analyser to {state.upper()}, then press Continue"
        self.continue_button.visible = True

    def _continue(self, *_):
        self.continue_button.visible = False
        self._proceed.set()

    def _report(self, message: str, fraction: float) -> None:  # called in the worker thread
        self._latest = (message, float(fraction))  # the slot shows the newest report, not a queued stale one
        try:
            self._relay.progress.emit(message, float(fraction))
        except RuntimeError:  # the dock was closed meanwhile
            pass

    def _on_captured(self, result) -> None:
        self.result, layer_data = result
        add_or_update_layers(self.viewer, layer_data)
        self.status.value = f"captured {self.result.summary()}"
        self.error.value = "\n".join(self.result.warnings)
        self._n_frames = 0  # done: a progress signal still queued in the event loop must not move the bar back
        self.progress.value = 100

    # ----------------------------------------------------------------------------- workers
    def _on_progress(self, message: str, fraction: float) -> None:
        self.progress.max = 100  # the capture reports its fraction (WorkerDockMixin starts with a busy bar)
        message, fraction = self._latest or (message, fraction)  # a busy GUI thread gets the signals late
        n = self._n_frames
        if not n:  # a report delivered after the capture ended (Qt queues them): the result already shows
            return
        taken = int(round(min(max(fraction, 0.0), 1.0) * n))  # reported before each frame: frames done so far
        self.status.value = f"{message} ({taken} of {n} frames taken)"
        self.progress.value = int(round(100 * taken / n))

    def _on_error(self, exc: Exception) -> None:
        self.continue_button.visible = False
        text = str(exc) if isinstance(exc, (SkinpsError, ValueError, OSError)) else f"{type(exc).__name__}: {exc}"
        self.error.value = text
        self.status.value = "aborted" if "aborted" in text else "failed"
        if self._n_frames:  # the bar stays at the frames taken (kept in the incomplete file), not 100 %
            self._stopped_at = int(round(100 * len(getattr(exc, "frames", ())) / self._n_frames))
        self._n_frames = 0

    def _on_finished(self) -> None:
        super()._on_finished()
        if self._stopped_at is not None:
            self.progress.value = self._stopped_at
            self._stopped_at = None

    def _update_enabled(self) -> None:
        busy, connected = self.worker is not None, self.rig is not None
        self.connect_button.enabled = not busy
        self.capture_button.enabled = connected and not busy
        self.abort_button.enabled = busy and connected
        self.preview.enabled = connected and not busy
        for w in (self.port, self.camera, self.camera_device, self.calibration, self.refresh_button):
            w.enabled = not connected and not busy

    # ----------------------------------------------------------------------------- teardown
    def closeEvent(self, event):  # noqa: N802 (Qt API)
        self._abort.set()
        if self.worker is not None and self.rig is not None:
            rig, self.rig = self.rig, None
            self._stop_preview.set()
            self.worker.finished.connect(rig.close)
        else:
            self.disconnect()
        super().closeEvent(event)
