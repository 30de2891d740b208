"""The "Validation" dock: load a reference height map, register it onto our heights, show the overlay and table.

A thin view over :func:`napari_skinps.validation.reference_io.read_reference` and
:func:`napari_skinps.validation.workflow.run_validation` (run in a napari thread worker; the CLI's
``skinps validate`` runs the same, with the same :class:`~napari_skinps.validation.workflow.ValidationSettings`). After
registration the reference layer gets the transform (``Registration.napari_transform``: scale, rotate,
translate) that lays it over our height layers, and the height-error map of the registered channel is added
with the same transform. Markers: Points layers ``"reference markers"`` and ``"our markers"`` (≥ 3 points
each, in the same order) replace the automatic coarse step when "use markers" is ticked.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton
from qtpy.QtWidgets import QFileDialog, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget

from ..errors import UsageError
from .._napari.layers import CHANNEL_KEY, GROUP_KEY, KIND_KEY
from ..validation.workflow import COARSE_CHOICES, ICP_CHOICES, ValidationSettings
from ._coords import pixel_size_of
from ._layer_update import add_or_update_layers
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["ValidationWidget"]

FILE_FILTER = "Reference heights (*.tif *.tiff *.x3p *.npy);;All files (*)"
REFERENCE_LAYER = "reference"
REF_MARKERS, OUR_MARKERS = "reference markers", "our markers"
TABLE_COLUMNS = ("method", "channel", "RMS height error (µm)", "l2-norm normal error", "mean angle (°)", "pixels")


class ValidationWidget(WorkerDockMixin, QWidget):
    """Dock widget: accuracy of the shown height layers against a reference device's height map."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.worker = None
        self.reference = None  #: (height (Hr, Wr) float32 mm, pixel_size_mm) once loaded
        self.result = None  #: the last SubjectValidation
        self._registered_on = None  # (method, channel) of the last run

        self.height = ComboBox(label="register on", choices=self._height_choices, nullable=True,
                               tooltip="our height layer used for the registration (all height layers of the "
                                       "same reconstruction are compared)")
        self.open_button = PushButton(text="Open reference…")
        defaults = ValidationSettings()
        self.pixel_size = FloatSpinBox(label="reference px (mm)", value=defaults.reference_pixel_size_mm or 0.0,
                                       min=0.0, max=10.0, step=0.001,
                                       tooltip="0: from the file; else overrides it (needed for .npy)")
        self.pixel_size.native.setDecimals(4)
        self.coarse = ComboBox(label="coarse", choices=list(COARSE_CHOICES), value=defaults.coarse,
                               tooltip="auto: log-polar estimate, then every angle if no clear match")
        self.icp = ComboBox(label="ICP", choices=list(ICP_CHOICES), value=defaults.icp,
                            tooltip="point_to_point is rigid (no lateral scale)")
        self.with_scale = CheckBox(text="estimate lateral scale", value=defaults.with_scale)
        self.use_markers = CheckBox(text=f"use markers ('{REF_MARKERS}', '{OUR_MARKERS}')", value=False)
        self.markers_button = PushButton(text="Add marker layers")
        self.run_button = PushButton(text="Register and compare")
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status, self.error = Label(value=""), Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error):
            label.native.setWordWrap(True)
        self.table = QTableWidget(0, len(TABLE_COLUMNS))
        self.table.setHorizontalHeaderLabels(TABLE_COLUMNS)
        self._form = Container(widgets=[self.height, self.open_button, self.pixel_size, self.coarse, self.icp,
                                        self.with_scale, self.use_markers, self.markers_button, self.run_button,
                                        self.progress, self.status, self.error])
        layout = QVBoxLayout(self)
        layout.addWidget(self._form.native, 0)
        layout.addWidget(self.table, 1)  # the table takes the remaining height, the form keeps its own

        self.open_button.changed.connect(self._open_file)
        self.markers_button.changed.connect(self.add_marker_layers)
        self.run_button.changed.connect(self.run)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._refresh()

    # ----------------------------------------------------------------------------- choices
    def _height_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.viewer.layers
                if type(ly).__name__ == "Image" and ly.metadata.get(KIND_KEY) == "height"]

    def _refresh(self, *_):
        self.height.reset_choices()
        layers = [ly for ly in self.height.choices if ly is not None]
        if self.height.value is None and layers:
            red = [ly for ly in layers if ly.metadata.get(CHANNEL_KEY) == "red"]
            self.height.value = (red or layers)[0]
        self._update_enabled()

    def _update_enabled(self):
        idle = self.worker is None
        self.open_button.enabled = idle
        self.run_button.enabled = idle and self.reference is not None and self.height.value is not None

    def settings(self) -> ValidationSettings:
        """The dock's registration settings (the pixel size 0 means: the reference file's)."""
        return ValidationSettings(reference_pixel_size_mm=self.pixel_size.value or None, coarse=self.coarse.value,
                                  icp=self.icp.value, with_scale=self.with_scale.value)

    # ----------------------------------------------------------------------------- reference
    def _open_file(self, *_):
        path, _ = QFileDialog.getOpenFileName(self, "Open reference height map", "", FILE_FILTER)
        if path:
            self.load(path)

    def load(self, path):
        """Read a reference height file in a worker and show it (at its own pixel size) as an image layer."""
        from napari.qt.threading import create_worker

        from ..validation.reference_io import read_reference

        px = self.settings().reference_pixel_size_mm
        self._start(create_worker(read_reference, path, pixel_size_mm=px, _ignore_errors=True), self._on_loaded,
                    f"reading {path}…")

    def _on_loaded(self, result):
        height, px = result
        self.reference = (height, px)
        self.result = None
        self.table.setRowCount(0)
        finite = height[np.isfinite(height)]
        kwargs = {"scale": (px, px), "rotate": 0.0, "translate": (0.0, 0.0), "colormap": "magma",
                  "opacity": 0.6, "blending": "translucent",
                  "contrast_limits": tuple(np.percentile(finite, [1, 99])) if finite.size else (0, 1),
                  "metadata": {KIND_KEY: "reference_height", "pixel_size_mm": px, "unit": "mm"}}
        # a reloaded reference replaces the data and drops the last registration's transform (scale, rotate,
        # translate); the user's colormap and opacity stay
        add_or_update_layers(self.viewer, [(height, {"name": REFERENCE_LAYER, **kwargs}, "image")])
        self.status.value = f"reference {height.shape[1]} × {height.shape[0]} px at {px:g} mm"

    def add_marker_layers(self, *_):
        """Empty Points layers for the marker pairs (click the same features, in the same order, on each)."""
        for name, colour in ((REF_MARKERS, "cyan"), (OUR_MARKERS, "yellow")):
            if name not in self.viewer.layers:
                self.viewer.add_points(np.empty((0, 2)), name=name, face_color=colour, size=0.3)

    def _markers(self):
        """``(reference (N, 2), ours (N, 2))`` in each map's mm coordinates, from the marker layers."""
        if not all(n in self.viewer.layers for n in (REF_MARKERS, OUR_MARKERS)):
            raise UsageError(f"markers: add Points layers '{REF_MARKERS}' and '{OUR_MARKERS}' (button above)")
        ref_layer, ours = self.viewer.layers[REFERENCE_LAYER], self.height.value
        ref_w, our_w = (np.asarray(self.viewer.layers[n].data, dtype=np.float64) for n in (REF_MARKERS, OUR_MARKERS))
        from ..validation.reference_io import reference_scale

        ref_px = reference_scale(self.reference[1], self.settings().reference_pixel_size_mm)  # what the run uses
        our_px = pixel_size_of(ours)
        to_data = lambda layer, w: np.array([layer.world_to_data(p) for p in w]).reshape(-1, 2)  # noqa: E731
        return to_data(ref_layer, ref_w) * ref_px, to_data(ours, our_w) * our_px

    # ----------------------------------------------------------------------------- run
    def _heights(self):
        """``{"ps": {channel: data}, <method>: {"corrected": data}}``: the height layers of the chosen layer's
        reconstruction, and corrected heights (Interreflection correction dock) of the same shape."""
        chosen = self.height.value
        group = chosen.metadata.get(GROUP_KEY)
        out = {"ps": {}}
        for _, ly in self._height_choices():
            if ly.data.shape != chosen.data.shape:
                continue
            ch = ly.metadata.get(CHANNEL_KEY, ly.name)
            if ch == "corrected":
                method = (ly.metadata.get("correction") or {}).get("method", "corrected")
                out.setdefault(method, {})["corrected"] = np.asarray(ly.data)
            elif ly.metadata.get(GROUP_KEY) == group:
                out["ps"][ch] = np.asarray(ly.data)
        return {m: v for m, v in out.items() if v}

    def run(self, *_):
        """Register the reference onto the chosen height and compare every channel (worker thread)."""
        from napari.qt.threading import create_worker

        from ..validation.workflow import run_validation

        chosen = self.height.value
        if self.reference is None or chosen is None:
            self.error.value = "open a reference and choose a height layer first"
            return
        try:
            px = pixel_size_of(chosen)  # ValueError if non-square or scale ≠ metadata
            if px is None:
                raise UsageError(f"layer {chosen.name!r} has no pixel size (scale 1 and no "
                                 f"metadata['pixel_size_mm']); validation works in mm")
            markers = self._markers() if self.use_markers.value else None
            settings = self.settings()
        except ValueError as exc:
            self.error.value = str(exc)
            return
        heights = self._heights()
        channel = chosen.metadata.get(CHANNEL_KEY, chosen.name)
        key = next((m, c) for m, chans in heights.items() for c in chans
                   if (m == "ps" and c == channel) or (m != "ps" and channel == "corrected"))
        self._registered_on = key
        worker = create_worker(run_validation, heights, self.reference, pixel_size_mm=px, settings=settings,
                               markers=markers, register_on=key, subject_id=str(chosen.metadata.get(GROUP_KEY) or ""),
                               _ignore_errors=True)
        self._start(worker, self._on_validated, "registering…")

    def _on_validated(self, result):
        self.result = result
        reg = result.registration
        transform = reg.napari_transform(result.reference_pixel_size_mm)
        layer = self.viewer.layers[REFERENCE_LAYER]
        layer.scale, layer.rotate, layer.translate = transform["scale"], transform["rotate"], transform["translate"]
        err = result.comparisons[self._registered_on].height_error_mm
        name = f"height error {self._registered_on[1]} (vs reference)"
        lim = float(np.nanpercentile(np.abs(err), 99)) or 1e-3
        kwargs = {"name": name, "colormap": "coolwarm", "contrast_limits": (-lim, lim), **transform,
                  "metadata": {KIND_KEY: "reference_error", "unit": "mm"}}
        add_or_update_layers(self.viewer, [(err, kwargs, "image")])
        self._fill_table(result)
        self.status.value = (f"registered: rotation {reg.rotation_deg:.2f}°, scale {reg.scale:.4f}, tilt "
                             f"{reg.tilt_deg:.2f}°, ICP {reg.iterations} it., RMS {reg.rms_mm * 1000:.2f} µm")

    def _fill_table(self, result):
        rows = result.rows()
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            cells = (r["method"], r["channel"], f"{r['rms_height_mm'] * 1000:.2f}", f"{r['l2_normal_error']:.4f}",
                     f"{r['mean_angle_deg']:.2f}", str(r["n_pixels"]))
            for j, text in enumerate(cells):
                self.table.setItem(i, j, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()

    def _on_error(self, exc: Exception) -> None:
        self.table.setRowCount(0)  # never a table next to a failed registration
        self.result = None
        super()._on_error(exc)

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        super().closeEvent(event)
