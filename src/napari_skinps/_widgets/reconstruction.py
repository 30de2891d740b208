"""The "Reconstruction" dock: pick an acquisition, channels and integrator, run, see the layers and errors.

A thin view over :func:`._jobs.reconstruct_steps` (``reconstruction.pipeline.reconstruct`` +
``_napari.layers.reconstruction_layers``, then ``reconstruction.pipeline.evaluate``, run in a napari thread worker
so the UI stays responsive); same-named layers are updated in place. The picture (the relief on top) is drawn
first, the layers under it and the hidden ones follow, then the ground-truth errors; the summary gives the time
the user waited (from Run to the picture drawn, and to all layers) beside the computation. The Surface layer appears in napari's 3D mode (:class:`.viewer3d.Surface3D`).
"""

from __future__ import annotations

import threading
import time

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FileEdit, Label, ProgressBar, PushButton
from qtpy.QtCore import QCoreApplication, QEvent, QObject, QTimer, Signal
from qtpy.QtWidgets import QFileDialog, QWidget

from ..acquisition import CHANNELS, DERIVED_GREY
from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY, GROUP_KEY, KIND_KEY, auto_z_exaggeration, main_channel
from ..errors import SkinpsError
from ..reconstruction.photometric_stereo import PS_METHOD_CHOICES
from ..reconstruction.alignment import alignment_summary
from ..reconstruction.pipeline import INTEGRATOR_CHOICES, ReconstructionSettings, summary_text
from ._jobs import Cancelled, cancellable, load_job, reconstruct_steps
from ._coords import pixel_size_of
from ._layer_update import OWNER_KEY, add_or_update_layers, show_scale_bar
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin
from .viewer3d import Surface3D, Viewer3DWindows

__all__ = ["ReconstructionWidget"]

FILE_FILTER = "Acquisitions (*.skinps.tif *.txt);;All files (*)"


def _import_run_modules() -> None:
    """Import what a Run needs beyond this module's imports (0.2–0.4 s the first time: scipy.ndimage, OpenCV,
    the relief's roughness filters), so that opening the dock pays for it, not the user's wait for a result."""
    import cv2  # noqa: F401

    from ..calibration import file  # noqa: F401
    from ..interreflection import recommend  # noqa: F401
    from ..polarisation import paths  # noqa: F401
    from ..reconstruction import multiplex  # noqa: F401
    from ..roughness import filters, profile  # noqa: F401


class _ProgressRelay(QObject):
    """Carries the pipeline's progress callback from the worker thread to the GUI thread (queued signal)."""

    progress = Signal(str, float)


class ReconstructionWidget(WorkerDockMixin, QWidget):
    """Dock widget: photometric stereo + integration of an acquisition shown in the viewer."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.reconstruction = None  #: the last :class:`~napari_skinps.reconstruction.pipeline.Reconstruction`
        self.worker = None
        self._shown_acquisition = False  # sentinel: nothing shown yet
        self._running_label = None  # the acquisition's label while it is reconstructed (owner of its layers)
        self._relay = _ProgressRelay()
        self._relay.progress.connect(self._on_progress)
        self.windows3d = Viewer3DWindows()
        self.destroyed.connect(self.windows3d.close_all)
        self.surface3d = Surface3D(napari_viewer)
        #: seconds of the last run: ``reconstruction`` (the pipeline), ``worker`` (+ layer data, off the GUI
        #: thread), ``gui`` (adding the layers), ``wall`` (Run pressed → layers drawn)
        self.timings: dict = {}
        self._shown = threading.Event()  # set once the layers are drawn: the evaluation may start
        self._layers_shown = False
        self._pending: list = []  # (layer data, surface) batches added once the first is drawn
        self._shown_layers: list = []
        self._t_run = 0.0

        self.acquisition = ComboBox(label="acquisition", choices=self._acquisition_choices, nullable=True)
        self.open_button = PushButton(text="Open file…")
        self.channel_boxes = {ch: CheckBox(text=ch, value=False, enabled=False)
                              for ch in (*CHANNELS, DERIVED_GREY)}
        # "auto" (masked lsq on a partial mask, else dct) + the registry: methods added there appear here
        self.integrator = ComboBox(label="integrator", choices=INTEGRATOR_CHOICES,
                                   value=ReconstructionSettings.integrator,
                                   tooltip="auto: masked least squares (lsq) when the mask leaves pixels out, "
                                           "else dct; fft: Frankot–Chellappa; dct: Poisson (Neumann)")
        # the estimators' registry (canonical names): methods added there appear here
        self.ps_method = ComboBox(label="PS estimator", choices=PS_METHOD_CHOICES,
                                  value=ReconstructionSettings.ps_method,
                                  tooltip="lsq: least squares; robust: trimmed least squares + Tukey IRLS (many "
                                          "lights with shadows and highlights)")
        self.align = CheckBox(text="Align frames", value=ReconstructionSettings.align,
                              tooltip="register every frame to the first before photometric stereo (subject "
                                      "motion: subpixel shift + rotation); the motion per frame is in the report")
        self.near_light = FileEdit(label="near-light LEDs", mode="r", filter="LED positions (*.txt)", nullable=True,
                                   tooltip="leds.txt: one row per image 'x y z' or 'x y z dx dy dz mu' (mm, camera "
                                           "frame); empty: the calibration's LEDs if it has them, else distant lights")
        self.near_light_note = Label(value="")
        self.run_button = PushButton(text="Run")
        self.cancel_button = PushButton(text="Cancel", enabled=False,
                                        tooltip="stop after the step that is running (nothing is added)")
        self._cancel = threading.Event()
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.results = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.results, self.error):
            label.native.setWordWrap(True)
        self.view3d_button = PushButton(text="Open 3D view")
        channel_row = Container(widgets=list(self.channel_boxes.values()), layout="horizontal", labels=False)
        channel_row.margins = (0, 0, 0, 0)
        self._form = Container(widgets=[
            self.acquisition, self.open_button, Label(value="channels"), channel_row, self.integrator,
            self.ps_method, self.align, self.near_light, self.near_light_note,
            Container(widgets=[self.run_button, self.cancel_button], layout="horizontal",
                                   labels=False), self.progress, self.status, self.results, self.error,
            self.view3d_button])
        layout = scrolled_layout(self)
        layout.addWidget(self._form.native)
        layout.addStretch(1)

        self.acquisition.changed.connect(self._on_acquisition_changed)
        self.open_button.changed.connect(self._open_file)
        self.run_button.changed.connect(self.run)
        self.cancel_button.changed.connect(self.cancel)
        self.view3d_button.changed.connect(self.open_3d_view)
        self.near_light.changed.connect(self._update_near_light_note)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh_acquisitions)
        _import_run_modules()
        self._refresh_acquisitions()

    # ----------------------------------------------------------------------------- acquisition choice
    def _acquisition_choices(self, _widget=None):
        seen, out, labels = set(), [], set()
        for layer in self.viewer.layers:
            acq = layer.metadata.get(ACQUISITION_KEY)
            if type(layer).__name__ == "Image" and acq is not None and id(acq) not in seen:
                seen.add(id(acq))
                label = base = layer.metadata.get(GROUP_KEY, layer.name)
                while label in labels:
                    label = f"{base} ({len(labels) + 1})"
                labels.add(label)
                out.append((label, acq))
        return out

    def _refresh_acquisitions(self, *_):
        self.acquisition.reset_choices()
        if self.acquisition.value is None and self.acquisition.choices:
            self.acquisition.value = self.acquisition.choices[-1]
        self._on_acquisition_changed(self.acquisition.value)

    def _on_acquisition_changed(self, acq):
        if acq is self._shown_acquisition:  # only layers were added or removed: keep the user's ticks
            self._update_enabled()
            return
        self._shown_acquisition = acq
        if acq is not None and acq.pixel_size_mm:  # its layers are in mm (napari builds the bar when first shown)
            show_scale_bar(self.viewer)
        available = () if acq is None else acq.available_channels
        for ch, box in self.channel_boxes.items():
            box.enabled = ch in available
            box.value = acq is not None and ch in acq.channels
        self._update_near_light_note()
        self._update_enabled()

    def _update_near_light_note(self, *_):
        """Say where the near lights come from: the file, the acquisition's calibration, or none (distant)."""
        from ..reconstruction.near_light import leds_from_acquisition

        acq = self.acquisition.value
        if self.near_light.value is not None:
            self.near_light_note.value = "near light: from the file"
            return
        try:
            leds = None if acq is None else leds_from_acquisition(acq)
        except SkinpsError as exc:
            self.near_light_note.value = f"calibration LEDs unreadable: {exc}"
            return
        self.near_light_note.value = (f"near light: {len(leds)} LEDs from calibration" if leds else
                                      "distant lights (no leds.txt, no LEDs in the calibration)")

    def _update_enabled(self):
        busy = self.worker is not None
        self.run_button.enabled = not busy and self.acquisition.value is not None
        self.cancel_button.enabled = busy and not self._layers_shown  # the evaluation after is not cancelled
        self.open_button.enabled = not busy

    def selected_channels(self) -> list[str]:
        return [ch for ch, box in self.channel_boxes.items() if box.enabled and box.value]

    def _open_file(self, *_):
        path, _ = QFileDialog.getOpenFileName(self, "Open acquisition", "", FILE_FILTER)
        if path:
            self.load(path)

    def load(self, path):
        """Read an acquisition (``io.native.load_acquisition``; ``filenames.txt`` opens its DiLiGenT folder)."""
        from pathlib import Path

        from napari.qt.threading import create_worker

        path = Path(path)
        if path.name in ("filenames.txt", "light_directions.txt"):
            path = path.parent
        self._start(create_worker(load_job, path, _ignore_errors=True), self._on_loaded, f"reading {path.name}…",
                    busy=False)

    def _on_loaded(self, result):
        acq, layer_data = result
        add_or_update_layers(self.viewer, layer_data)
        self.acquisition.value = acq
        name = layer_data[0][1]["metadata"].get(GROUP_KEY) if layer_data else None
        self.status.value = f"read {name or acq.metadata.subject_id or 'acquisition'}: {acq.n_lights} lights, " \
                            f"{', '.join(acq.channels)}"

    # ----------------------------------------------------------------------------- run
    def run(self, *_):
        """Start the reconstruction of the chosen acquisition in a worker thread."""
        from napari.qt.threading import create_worker

        acq, channels = self.acquisition.value, self.selected_channels()
        if acq is None or not channels:
            self._show_error("choose an acquisition and tick at least one channel")
            return
        near = None
        if self.near_light.value is not None:
            from ..reconstruction.near_light import read_leds_txt

            try:
                near = read_leds_txt(self.near_light.value, n_images=acq.n_lights)
            except SkinpsError as exc:
                self._show_error(f"near-light LEDs: {exc}")
                return
        try:
            settings = ReconstructionSettings(channels=tuple(channels), integrator=self.integrator.value,
                                              ps_method=self.ps_method.value, align=self.align.value,
                                              near_light=near)
        except SkinpsError as exc:
            self._show_error(str(exc))
            return
        self.results.value = ""
        self._cancel.clear()
        self._shown.clear()
        self._layers_shown = False
        self.timings, self._pending = {}, []
        self._running_label = next((label for label, a in self._acquisition_choices() if a is acq), None)
        self._t_run = time.perf_counter()
        worker = create_worker(reconstruct_steps, acq, settings, progress=cancellable(self._report, self._cancel),
                               shown=self._shown, in_3d=self.viewer.dims.ndisplay == 3, _ignore_errors=True)
        worker.yielded.connect(self._on_layers)
        self._start(worker, self._on_evaluated, "starting…", busy=False)

    def cancel(self, *_):
        """Ask the running reconstruction to stop at its next step; the viewer is left as it was."""
        if self.worker is not None:
            self._cancel.set()
            self.status.value = "cancelling…"

    def _on_layers(self, result) -> None:
        """A batch of layers is ready (the worker goes on): the first is drawn at once and the wait timed.

        The worker yields the picture first — in 2D the relief alone (opaque, on top), in 3D the visible layers
        with the Surface — then the visible layers under the relief with the Surface, then the hidden ones
        (normals, the other channels' heights), computed once the first is drawn (the worker waits meanwhile: a
        napari layer costs ~0.1 s of the GUI thread to create, visible or not).
        """
        rec, layer_data, surface, timings = result
        if timings is None:  # a later batch
            self._pending.append((layer_data, surface))
            if "wall" in self.timings:
                self._add_pending()
            return
        t = time.perf_counter()
        self.reconstruction = rec
        # results of another acquisition keep their layers: this one's get "[label]" names if they clash
        self._shown_layers = add_or_update_layers(self.viewer, layer_data, owner=self._running_label)
        if surface is not None:
            self.surface3d.set(surface, owner=self._running_label)
        show_scale_bar(self.viewer)
        self.timings = {**timings, "gui": time.perf_counter() - t}
        self._layers_shown = True
        self._update_enabled()
        self.results.value = self._summary({})  # with the picture: its lines may widen the dock (and the canvas)
        self.status.value = "evaluating…"
        QTimer.singleShot(0, self._on_drawn)  # runs once the event loop has drawn the new layers

    def _on_drawn(self) -> None:
        # a zero timer may fire before the paint: deliver the pending repaint (the canvas draw) first
        QCoreApplication.sendPostedEvents(None, QEvent.Type.UpdateRequest)
        self.timings["wall"] = time.perf_counter() - self._t_run
        self._shown.set()
        if self.reconstruction is not None:
            self.results.value = self._summary({}) + "\n" + self.timing_text()
        self._add_pending()

    def _add_pending(self) -> None:
        """Add the batches that came after the first: visible ones under it, hidden ones above the lowest shown."""
        pending, self._pending = self._pending, []
        layers = self.viewer.layers
        for layer_data, surface in pending:
            before = set(map(id, layers))
            batch = add_or_update_layers(self.viewer, layer_data, owner=self._running_label)
            if surface is not None:
                self.surface3d.set(surface, owner=self._running_label)
            added = [ly for ly in batch if id(ly) not in before]
            shown = sorted((layers.index(ly) for ly in self._shown_layers if ly in layers))
            visible = any(kw.get("visible", True) for _, kw, _ in layer_data)
            # the list's order: albedo, normals, other heights, main height, relief (top): visible layers go right
            # under the top one, hidden ones right above the lowest shown (the albedo)
            if added and shown:
                layers.move_multiple([layers.index(ly) for ly in added], shown[-1] if visible else shown[0] + 1)
            if visible:
                self._shown_layers = [*self._shown_layers, *batch]
            else:  # the hidden layers come last
                self.timings["all"] = time.perf_counter() - self._t_run

    def _summary(self, errors) -> str:
        """The pipeline's summary of the last run, and how far its frames moved when they were aligned."""
        rec = self.reconstruction
        return "\n".join(x for x in (summary_text(rec, errors), alignment_summary(rec.parameters.get("alignment")))
                         if x)

    def timing_text(self) -> str:
        """What the user waited beside what was computed (one line), from :attr:`timings`."""
        t = self.timings
        if "wall" not in t:
            return ""
        text = (f"waited {t['wall']:.2f} s from Run to the picture drawn: reconstruction {t['reconstruction']:.2f} s, "
                f"layer data {t['worker'] - t['reconstruction']:.2f} s, drawing {max(t['wall'] - t['worker'], 0.0):.2f} s")
        return text + (f"; all layers in {t['all']:.2f} s" if "all" in t else "")

    def _on_evaluated(self, errors) -> None:
        errors = dict(errors or {})
        if "_failed" in errors:
            self._show_error(errors.pop("_failed"))
        if self.reconstruction is not None:
            self.results.value = "\n".join(x for x in (self._summary(errors), self.timing_text()) if x)
        self.status.value = "done"
        self.progress.value = 100

    def _on_error(self, exc: Exception) -> None:
        self._shown.set()
        if isinstance(exc, Cancelled):
            self.status.value = "cancelled; nothing was changed"
            return
        super()._on_error(exc)

    # ----------------------------------------------------------------------------- 3D view
    def _height_layer(self):
        active = self.viewer.layers.selection.active
        if active is not None and active.metadata.get(KIND_KEY) in ("height", "true_height"):
            return active
        heights = [ly for ly in self.viewer.layers if ly.metadata.get(KIND_KEY) == "height"]
        main = main_channel(self.reconstruction.channels) if self.reconstruction is not None else None
        # in 3D the height layers are hidden behind the Surface: then the channel the Surface shows
        return next((ly for ly in heights if ly.visible), next(
            (ly for ly in heights if ly.metadata.get(CHANNEL_KEY) == main), heights[0] if heights else None))

    def open_3d_view(self, *_):
        """Open the selected (else the visible) height layer in a separate pyvista window."""
        layer = self._height_layer()
        if layer is None:
            self._show_error("no height layer: run the reconstruction first (or select a height layer)")
            return
        height = np.asarray(layer.data, dtype=np.float32)
        try:
            px = pixel_size_of(layer)  # the layer's scale, checked against its metadata
        except ValueError as exc:
            self._show_error(str(exc))
            return
        colors = None
        owner = layer.metadata.get(OWNER_KEY)
        albedo_layer = next((ly for ly in reversed(self.viewer.layers) if ly.metadata.get(KIND_KEY) == "albedo"
                             and ly.metadata.get(OWNER_KEY) == owner), None)  # the same acquisition's albedo
        if albedo_layer is not None:
            albedo = np.asarray(albedo_layer.data, dtype=np.float32)
            if albedo.shape[:2] == height.shape:
                colors = albedo if albedo.ndim == 3 else np.repeat(albedo[..., None], 3, axis=-1)
        extent = max(height.shape) * (px or 1.0)
        zx = auto_z_exaggeration(height, extent)
        try:
            from .viewer3d import open_3d_view

            plotter = open_3d_view(height, pixel_size_mm=px, colors=colors, z_exaggeration=zx,
                                   title=f"napari-skinps — {layer.name}", unit=layer.metadata.get("unit", "mm"))
        except Exception as exc:  # noqa: BLE001 (no VTK/OpenGL: say so in the dock)
            self._show_error(f"3D view failed: {type(exc).__name__}: {exc}")
            return
        self.windows3d.add(plotter)
        self.windows3d.watch(self.window())
        self.error.value = ""

    # ----------------------------------------------------------------------------- teardown
    def event(self, event) -> bool:
        if event.type() == QEvent.Type.ParentChange and self.parent() is None:  # removed from its dock
            self.windows3d.close_all()
        return super().event(event)

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        self.windows3d.close_all()
        self.surface3d.close()
        self._shown.set()  # a running evaluation need not wait for a draw that will not be reported
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            try:
                ev.disconnect(self._refresh_acquisitions)
            except (RuntimeError, ValueError):  # already disconnected
                pass
        super().closeEvent(event)
