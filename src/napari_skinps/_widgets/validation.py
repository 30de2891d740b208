"""The "Validation" dock: load a reference height map, register it onto our heights, show the overlay and table.

A thin view over :func:`napari_skinps.validation.reference_io.read_reference` and
:func:`napari_skinps.validation.workflow.run_validation` (run in a napari thread worker; the CLI's
``skinps validate`` runs the same, with the same :class:`~napari_skinps.validation.workflow.ValidationSettings`). After
registration the reference layer gets the transform (``Registration.napari_transform``: scale, rotate,
translate) that lays it over our height layers, and the height-error map of the registered channel is added
with the same transform, in µm, with a colour bar and symmetric limits never below the *error map floor*
(:func:`~napari_skinps.validation.reference.error_map_limit_um`; default the PRIMOS 4's 2 µm resolution). Errors
name the dock's own fields (:data:`FIELD_NAMES`, the dock's spelling of the settings a library error names). Markers: Points layers ``"reference markers"`` and ``"our markers"`` (≥ 3 points
each, in the same order) replace the automatic coarse step when "use markers" is ticked.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton
from qtpy.QtWidgets import QFileDialog, QTableWidget, QTableWidgetItem, QWidget

from ..errors import SkinpsError, UsageError
from .._napari.layers import CHANNEL_KEY, GROUP_KEY, KIND_KEY, RECONSTRUCTION_KEY
from ..validation.errors import message_for
from ..validation.reference import ERROR_MAP_FLOOR_UM, error_map_limit_um, method_label
from ..validation.workflow import COARSE_CHOICES, ICP_CHOICES, ValidationSettings
from ._coords import pixel_size_of
from ._layer_update import add_or_update_layers, viewer_units
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["ValidationWidget", "error_layer_name"]

FILE_FILTER = "Reference heights (*.tif *.tiff *.x3p *.npy);;All files (*)"
REFERENCE_LAYER = "reference"
REF_MARKERS, OUR_MARKERS = "reference markers", "our markers"
ERROR_KIND = "reference_error"
#: The dock's spelling of the settings a library error names (validation.errors.message_for).
FIELD_NAMES = {"reference_pixel_size_mm": "the 'reference px (mm)' field",
               "error_map_floor_um": "the 'error map floor (µm)' field"}
TABLE_COLUMNS = ("method", "channel", "RMS height error (µm)", "l2-norm normal error", "mean angle (°)", "pixels")


def error_layer_name(channel: str) -> str:
    """The name of the height-error layer of a registered channel."""
    return f"height error {channel} (vs reference, µm)"


class ValidationWidget(WorkerDockMixin, QWidget):
    """Dock widget: accuracy of the shown height layers against a reference device's height map."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.worker = None
        self.reference = None  #: (height (Hr, Wr) float32 mm, pixel_size_mm) once loaded
        self.result = None  #: the last SubjectValidation
        self._registered_on = None  # (method, channel) of the last run
        self._run_reference = None  # the reference the running registration uses (re-shown if its layer went)
        self._method_params = {}  # {method: reconstruction / correction parameters} for the method labels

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
        self.floor = FloatSpinBox(label="error map floor (µm)", value=ERROR_MAP_FLOOR_UM, min=0.1, max=100.0,
                                  step=0.5, tooltip="the error map's colour scale spans at least ± this: the "
                                                    "reference device's noise (PRIMOS 4: 2 µm)")
        self.run_button = PushButton(text="Register and compare")
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status, self.error, self.legend = Label(value=""), Label(value=""), Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error, self.legend):
            label.native.setWordWrap(True)
        self.table = QTableWidget(0, len(TABLE_COLUMNS))
        self.table.setHorizontalHeaderLabels(TABLE_COLUMNS)
        self._form = Container(widgets=[self.height, self.open_button, self.pixel_size, self.coarse, self.icp,
                                        self.with_scale, self.use_markers, self.markers_button, self.floor,
                                        self.run_button, self.progress, self.status, self.error, self.legend])
        layout = scrolled_layout(self)
        layout.addWidget(self._form.native, 0)
        layout.addWidget(self.table, 1)  # the table takes the remaining height, the form keeps its own

        self.open_button.changed.connect(self._open_file)
        self.markers_button.changed.connect(self.add_marker_layers)
        self.run_button.changed.connect(self.run)
        self.floor.changed.connect(self._show_limits)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._refresh()

    # ----------------------------------------------------------------------------- choices
    def _height_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.viewer.layers
                if type(ly).__name__ == "Image" and ly.metadata.get(KIND_KEY) == "height"]

    def _refresh(self, *_):
        if self.reference is not None and REFERENCE_LAYER not in self.viewer.layers:
            self.reference = None  # deleted by the user: nothing left to register (the run's copy stays)
            self.status.value = f"the '{REFERENCE_LAYER}' layer was deleted: open the reference again"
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
        self.result = None
        self.table.setRowCount(0)
        self._show_reference(height, px)
        self.reference = (height, px)  # after the layer is there (see _refresh)
        self.status.value = f"reference {height.shape[1]} × {height.shape[0]} px at {px:g} mm"

    def _show_reference(self, height, px, transform=None):
        finite = height[np.isfinite(height)]
        kwargs = {"scale": (px, px), "rotate": 0.0, "translate": (0.0, 0.0), "colormap": "magma",
                  "opacity": 0.6, "blending": "translucent",
                  "contrast_limits": tuple(np.percentile(finite, [1, 99])) if finite.size else (0, 1),
                  "metadata": {KIND_KEY: "reference_height", "pixel_size_mm": px, "unit": "mm"}}
        # a reloaded reference replaces the data and drops the last registration's transform (scale, rotate,
        # translate); the user's colormap and opacity stay
        add_or_update_layers(self.viewer, [(height, {"name": REFERENCE_LAYER, **kwargs, **(transform or {})},
                                            "image")])

    def add_marker_layers(self, *_):
        """Empty Points layers for the marker pairs (click the same features, in the same order, on each)."""
        for name, colour in ((REF_MARKERS, "cyan"), (OUR_MARKERS, "yellow")):
            if name not in self.viewer.layers:
                # the markers are in the maps' mm world coordinates: the viewer's units, or napari drops mm
                self.viewer.add_points(np.empty((0, 2)), name=name, face_color=colour, size=0.3,
                                       units=viewer_units(self.viewer, 2) or ("pixel", "pixel"))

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
        reconstruction, and corrected heights (Interreflection correction dock) of the same shape; the methods'
        parameters (for their labels) go to ``_method_params``."""
        chosen = self.height.value
        group = chosen.metadata.get(GROUP_KEY)
        out = {"ps": {}}
        recs = [ly.metadata[RECONSTRUCTION_KEY] for ly in self.viewer.layers
                if ly.metadata.get(RECONSTRUCTION_KEY) is not None and ly.data.shape[:2] == chosen.data.shape]
        self._method_params = {"ps": getattr(recs[0], "parameters", None) if recs else None}
        for _, ly in self._height_choices():
            if ly.data.shape != chosen.data.shape:
                continue
            ch = ly.metadata.get(CHANNEL_KEY, ly.name)
            if ch == "corrected":
                method = (ly.metadata.get("correction") or {}).get("method", "corrected")
                out.setdefault(method, {})["corrected"] = np.asarray(ly.data)
                self._method_params[method] = ly.metadata.get("correction")
            elif ly.metadata.get(GROUP_KEY) == group:
                out["ps"][ch] = np.asarray(ly.data)
        return {m: v for m, v in out.items() if v}

    def run(self, *_):
        """Register the reference onto the chosen height and compare every channel (worker thread)."""
        from napari.qt.threading import create_worker

        from ..validation.workflow import run_validation

        chosen = self.height.value
        if self.reference is None or chosen is None or REFERENCE_LAYER not in self.viewer.layers:
            self.error.value = ("open a reference (Open reference…) and choose a height layer under 'register on' "
                                "first")
            return
        try:
            px = pixel_size_of(chosen)  # ValueError if non-square or scale ≠ metadata
            if px is None:
                raise UsageError(f"the layer under 'register on', {chosen.name!r}, has no pixel size (its scale is "
                                 "1 per pixel); validation works in mm: set the layer's scale to its pixel size")
            markers = self._markers() if self.use_markers.value else None
            settings = self.settings()
        except ValueError as exc:
            self.error.value = str(exc)
            return
        heights = self._heights()
        channel = chosen.metadata.get(CHANNEL_KEY, chosen.name)
        key = next((m, c) for m, chans in heights.items() for c in chans
                   if (m == "ps" and c == channel) or (m != "ps" and channel == "corrected"))
        self._registered_on, self._run_reference = key, self.reference
        worker = create_worker(run_validation, heights, self.reference, pixel_size_mm=px, settings=settings,
                               markers=markers, register_on=key, subject_id=str(chosen.metadata.get(GROUP_KEY) or ""),
                               _ignore_errors=True)
        self._start(worker, self._on_validated, "registering…")

    def _on_validated(self, result):
        self.result = result
        reg = result.registration
        transform = reg.napari_transform(result.reference_pixel_size_mm)
        note = ""
        if REFERENCE_LAYER in self.viewer.layers:
            layer = self.viewer.layers[REFERENCE_LAYER]
            layer.scale, layer.rotate, layer.translate = (transform[k] for k in ("scale", "rotate", "translate"))
        else:  # deleted while registering: shown again, registered
            self._show_reference(*self._run_reference, transform=transform)
            self.reference = self._run_reference
            note = f"; the deleted '{REFERENCE_LAYER}' layer is shown again"
        err = result.comparisons[self._registered_on].height_error_mm
        kwargs = {"name": error_layer_name(self._registered_on[1]), "colormap": "coolwarm", "contrast_limits": (-1.0, 1.0), **transform,
                  "metadata": {KIND_KEY: ERROR_KIND, "unit": "µm"}}
        add_or_update_layers(self.viewer, [((1000.0 * err).astype(np.float32), kwargs, "image")])
        self._show_limits()
        self._fill_table(result)
        self.status.value = (f"registered: rotation {reg.rotation_deg:.2f}°, scale {reg.scale:.4f}, tilt "
                             f"{reg.tilt_deg:.2f}°, ICP {reg.iterations} it., RMS {reg.rms_mm * 1000:.2f} µm" + note)

    def error_layer(self):
        """The height-error layer of the last registration (None before one, or once deleted)."""
        if self._registered_on is None or self.result is None:
            return None
        name = error_layer_name(self._registered_on[1])
        return self.viewer.layers[name] if name in self.viewer.layers else None

    def _show_limits(self, *_):
        """Symmetric limits ±L µm (never below the floor) and the colour bar on the last error layer only."""
        layer = self.error_layer()
        if layer is None:
            return
        lim = error_map_limit_um(self.result.comparisons[self._registered_on].height_error_mm, self.floor.value)
        layer.contrast_limits_range = layer.contrast_limits = (-lim, lim)
        for ly in self.viewer.layers:
            if ly.metadata.get(KIND_KEY) == ERROR_KIND:
                ly.colorbar.visible = ly is layer
        self.legend.value = (f"error map ({layer.name}): −{lim:g} µm (blue, ours lower) to +{lim:g} µm (red, "
                             f"ours higher); the scale never goes below ± {self.floor.value:g} µm")

    def _fill_table(self, result):
        rows = result.rows()
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            label = method_label(r["method"], self._method_params.get(r["method"]))
            cells = (label, r["channel"], f"{r['rms_height_mm'] * 1000:.2f}", f"{r['l2_normal_error']:.4f}",
                     f"{r['mean_angle_deg']:.2f}", str(r["n_pixels"]))
            for j, text in enumerate(cells):
                self.table.setItem(i, j, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()

    def _on_error(self, exc: Exception) -> None:
        self.table.setRowCount(0)  # never a table next to a failed registration
        self.result = None
        if isinstance(exc, SkinpsError):  # a refusal: its message in the dock's words, no class name
            self._show_error(message_for(exc, FIELD_NAMES))
            self.status.value = "failed"
        else:
            super()._on_error(exc)

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        super().closeEvent(event)
