"""The "Wrinkles & roughness" dock: detect wrinkles into an editable Labels layer, measure ROIs, export.

A thin view over the measurement stage (:mod:`napari_skinps.roughness.workflow`, the same as ``skinps measure``):
"Detect wrinkles" runs :func:`~napari_skinps.roughness.workflow.detect_wrinkles` and "Measure"
:func:`~napari_skinps.roughness.workflow.run_measurement` (both in a napari thread worker), "Export" writes the
report with :class:`~napari_skinps.roughness.workflow.MeasurementOutputs`. Defaults and choices come from
:class:`~napari_skinps.roughness.measurement.MeasurementSettings` and the registries. The detected wrinkles
become a Labels layer with the height layer's scale and translate; the user corrects it with napari's own paint /
erase / fill tools (undoable with Ctrl+Z). "Measure" reads the Labels layer's *current* data, so hand edits
count, and stores the per-wrinkle table as the layer's ``features`` (``index`` = label value, shown in the status
bar on hover).

Seeds (Points layer) and ROIs (Shapes layer: rectangles and polygons, read by :func:`._coords.shapes_rois` as in
the other docks: named by the ``name`` feature, else ``roi1``, ``roi2``, …; other shapes are refused) are mapped to
the height layer's pixels through ``scale`` and ``translate``. ROIs restrict detection (to their union) and are
the evaluation areas of the measurement; without ROIs (no layer, or an empty one) the whole map is one ROI
``"map"``. The pixel size is the height layer's ``scale``
(cross-checked with ``metadata["pixel_size_mm"]`` when present, :func:`._coords.pixel_size_of`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from magicgui.widgets import (CheckBox, ComboBox, Container, FloatSpinBox, Label, LineEdit, ProgressBar,
                              PushButton)
from qtpy.QtWidgets import (QAbstractItemView, QFileDialog, QTableWidget, QTableWidgetItem, QTabWidget,
                            QVBoxLayout, QWidget)

from ..errors import UsageError
from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY, KIND_KEY
from ..roi import roi_masks
from ..roughness.measurement import FORM_CHOICES, MEMBERSHIP_RULES, MeasurementSettings
from ..roughness.workflow import HeightSource, MeasurementOutputs, detect_wrinkles, run_measurement
from ..wrinkles.segmentation import SEGMENTATION_METHODS, SegmentationError, SegmentationParams
from ._coords import pixel_size_of, shapes_rois, to_pixels
from ._layer_update import OWNER_KEY, add_or_update_layers
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["MeasurementWidget"]

#: layer metadata kind of the wrinkle Labels layer
LABELS_KIND = "wrinkle_labels"


#: what None means for the optional segmentation parameters (shown as "0 = …")
_NONE_MEANS = {"smoothing_mm": "off", "ridge_threshold": "method default"}


def _kind(layer) -> str:
    return type(layer).__name__


def _optional(f: dataclasses.Field) -> bool:
    return f.default is None or "None" in str(f.type)


def _field_docs(cls) -> dict[str, str]:
    """``{name: description}`` of the numpydoc "Parameters" of a dataclass (docstring_parser, magicgui's own)."""
    import docstring_parser

    return {p.arg_name: " ".join((p.description or "").split())
            for p in docstring_parser.parse(cls.__doc__ or "").params}


class MeasurementWidget(WorkerDockMixin, QWidget):
    """Dock widget: wrinkle segmentation (editable labels) and per-ROI roughness / wrinkle measurement."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.report = None  #: the last :class:`~napari_skinps.roughness.measurement.MeasurementReport`
        self._source = None  # the HeightSource the last report was measured on

        defaults = MeasurementSettings()
        self.height = ComboBox(label="height", choices=self._height_choices, nullable=True)
        self.method = ComboBox(label="method", choices=list(SEGMENTATION_METHODS),
                               value=defaults.segmentation if defaults.segmentation in SEGMENTATION_METHODS
                               else next(iter(SEGMENTATION_METHODS)),
                               tooltip="watershed: thesis §4.6.3 (Gaussian high-pass + watershed); sato / frangi "
                                       "/ meijering: scikit-image valley filters as well")
        self.param_widgets = self._param_widgets()
        self.seeds = ComboBox(label="seeds", choices=self._layer_choices("Points"), nullable=True,
                              tooltip="optional Points layer: only the wrinkles under the points are detected")
        self.rois = ComboBox(label="ROIs", choices=self._layer_choices("Shapes"), nullable=True,
                             tooltip="optional Shapes layer: rectangles / polygons restrict detection and are "
                                     "the measurement areas (named by a 'name' feature); empty: the whole map")
        self.labels = ComboBox(label="wrinkle labels", choices=self._layer_choices("Labels"), nullable=True,
                               tooltip="Labels layer measured (edit it with napari's paint / erase tools)")
        self.form = ComboBox(label="form removal", choices=list(FORM_CHOICES), value=defaults.form)
        self.short_cutoff = FloatSpinBox(label="λs (mm, 0 = off)", value=defaults.short_cutoff_mm or 0.0, min=0.0,
                                         max=100.0, step=0.01)
        self.cutoff = FloatSpinBox(label="λc (mm, 0 = off)", value=defaults.cutoff_mm or 0.0, min=0.0, max=1000.0,
                                   step=0.1)
        self.fractal = CheckBox(text="fractal dimension", value=bool(defaults.fractal_methods))
        self.membership = ComboBox(label="wrinkle in ROI by", choices=sorted(MEMBERSHIP_RULES),
                                   value=defaults.membership,
                                   tooltip="centroid: the wrinkle's centroid lies in the ROI; overlap: at least "
                                           "half of its pixels do")
        self.detect_button = PushButton(text="Detect wrinkles")
        self.measure_button = PushButton(text="Measure")
        self.export_button = PushButton(text="Export CSV/JSON…", enabled=False)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error):
            label.native.setWordWrap(True)
        params = Container(widgets=list(self.param_widgets.values()), label="parameters")
        self._form = Container(widgets=[
            self.height, Label(value="segmentation"), self.method, params, self.seeds, self.rois,
            self.detect_button, Label(value="measurement"), self.labels, self.form, self.short_cutoff,
            self.cutoff, self.fractal, self.membership, self.measure_button, self.export_button, self.progress,
            self.status, self.error])
        self.roi_table = self._table()
        self.wrinkle_table = self._table()
        self.tabs = QTabWidget()
        self.tabs.addTab(self.roi_table, "ROI parameters")
        self.tabs.addTab(self.wrinkle_table, "wrinkles")
        layout = QVBoxLayout(self)
        layout.addWidget(self._form.native)
        layout.addWidget(self.tabs, stretch=1)

        self.detect_button.changed.connect(self.detect)
        self.measure_button.changed.connect(self.measure)
        self.export_button.changed.connect(self._export_dialog)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh_layers)
        self._refresh_layers()

    # ------------------------------------------------------------------ widgets
    @staticmethod
    def _table() -> QTableWidget:
        t = QTableWidget(0, 0)
        t.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        t.setMinimumHeight(150)
        return t

    @staticmethod
    def _param_widgets() -> dict:
        """One input per :class:`SegmentationParams` field, defaults from the dataclass, tooltips from its
        docstring. Optional fields (``float | None``) read 0 as None (e.g. no smoothing, the method's default
        ridge threshold)."""
        docs = _field_docs(SegmentationParams)
        out = {}
        for f in dataclasses.fields(SegmentationParams):
            default, tip = f.default, docs.get(f.name, "")
            if isinstance(default, tuple):
                out[f.name] = LineEdit(label=f.name, value=", ".join(f"{v:g}" for v in default),
                                       tooltip=f"{tip}\n(comma-separated)")
                continue
            label = f"{f.name} (0 = {_NONE_MEANS.get(f.name, 'default')})" if _optional(f) else f.name
            w = FloatSpinBox(label=label, value=0.0 if default is None else float(default), min=0.0, max=1000.0,
                             step=0.01, tooltip=tip)
            w.native.setDecimals(3)
            out[f.name] = w
        return out

    def segmentation_params(self) -> SegmentationParams:
        """The parameters as typed (raises ``SegmentationError`` on bad values)."""
        optional = {f.name for f in dataclasses.fields(SegmentationParams) if _optional(f)}
        kw = {}
        for name, w in self.param_widgets.items():
            if isinstance(w, LineEdit):
                try:
                    kw[name] = tuple(float(t) for t in w.value.replace(";", ",").split(",") if t.strip())
                except ValueError:
                    raise SegmentationError(f"{name}: expected comma-separated numbers in mm, "
                                            f"got {w.value!r}") from None
            else:
                kw[name] = None if name in optional and w.value == 0 else float(w.value)
        return SegmentationParams(**kw)

    # ------------------------------------------------------------------ layers
    def _height_choices(self, _widget=None):
        images = [ly for ly in self.viewer.layers if _kind(ly) == "Image" and not ly.rgb and ly.ndim == 2]
        kinds = [ly for ly in images if ly.metadata.get(KIND_KEY) in ("height", "true_height")]
        return [(ly.name, ly) for ly in (kinds or images)]

    def _layer_choices(self, kind: str):
        def choices(_widget=None):
            return [(ly.name, ly) for ly in self.viewer.layers if _kind(ly) == kind]
        return choices

    def _refresh_layers(self, *_):
        for combo in (self.height, self.seeds, self.rois, self.labels):
            combo.reset_choices()
        heights = [ly for ly in self.height.choices if ly is not None]
        if self.height.value is None and heights:
            self.height.value = ([ly for ly in heights if ly.visible] or heights)[0]
        self._update_enabled()

    def _update_enabled(self):
        idle = self.worker is None
        self.detect_button.enabled = idle
        self.measure_button.enabled = idle
        self.export_button.enabled = idle and self.report is not None

    # ------------------------------------------------------------------ inputs
    def _inputs(self):
        """``(height layer, HeightSource, [ROI])``; ValueError if bad (checked here, before any worker starts)."""
        layer = self.height.value
        if layer is None:
            raise UsageError("no height layer: open a sample and run the Reconstruction dock first")
        px = pixel_size_of(layer)  # ValueError if non-square or scale ≠ metadata
        if px is None:
            raise UsageError(f"height layer {layer.name!r} has no pixel size (scale 1 and no "
                             f"metadata['pixel_size_mm']); measurements are in mm and need a calibrated map")
        z = np.asarray(layer.data, dtype=np.float32)
        rois = shapes_rois(self.rois.value, layer)  # RoiError (a ValueError) for an ellipse, line or path
        roi_masks(rois, z.shape)  # RoiError now if one is empty or outside the map
        return layer, HeightSource(z, float(px), metadata=self._metadata(), description=layer.name), rois

    def _seeds_px(self, layer):
        points = self.seeds.value
        if points is None:
            return None
        if len(points.data) == 0:
            raise UsageError(f"seed layer {points.name!r} has no points; add points on wrinkles or choose "
                             f"no seed layer")
        return to_pixels(points.data, points, layer)

    def _metadata(self) -> dict:
        """Metadata of the acquisition shown in the viewer, when there is exactly one."""
        acqs = {id(a): a for ly in self.viewer.layers if (a := ly.metadata.get(ACQUISITION_KEY)) is not None}
        return next(iter(acqs.values())).metadata.to_dict() if len(acqs) == 1 else {}

    def measurement_settings(self) -> MeasurementSettings:
        """The dock's settings (segmentation = what "Detect wrinkles" runs; "Measure" takes the Labels layer)."""
        return MeasurementSettings(form=self.form.value, short_cutoff_mm=self.short_cutoff.value or None,
                                   cutoff_mm=self.cutoff.value or None, segmentation=self.method.value,
                                   segmentation_params=self.segmentation_params(), membership=self.membership.value,
                                   fractal_methods=MeasurementSettings().fractal_methods if self.fractal.value
                                   else ())

    # ------------------------------------------------------------------ detect
    def detect(self, *_):
        """Segment the wrinkles of the chosen height (worker thread) into the wrinkle Labels layer."""
        from napari.qt.threading import create_worker

        try:
            layer, source, rois = self._inputs()
            seeds = self._seeds_px(layer)
            settings = self.measurement_settings()
        except ValueError as exc:
            self._show_error(str(exc))
            return
        worker = create_worker(detect_wrinkles, source, settings, rois=rois or None, seeds=seeds, _ignore_errors=True)
        px = source.pixel_size_mm
        self._start(worker, lambda labels: self._on_detected(layer, labels, px),
                    f"detecting wrinkles in {layer.name}…")

    def _on_detected(self, height_layer, labels, px) -> None:
        name = "wrinkles" + (f" {ch}" if (ch := height_layer.metadata.get(CHANNEL_KEY)) else "")
        meta = {KIND_KEY: LABELS_KIND, "source_layer": height_layer.name,
                "pixel_size_mm": px, "method": self.method.value}
        # the height's owner (acquisition): another acquisition's wrinkles are not overwritten (see _layer_update)
        layer, = add_or_update_layers(
            self.viewer, [(labels, {"name": name, "scale": tuple(height_layer.scale),
                                    "translate": tuple(height_layer.translate), "opacity": 0.5, "metadata": meta},
                           "labels")], owner=height_layer.metadata.get(OWNER_KEY))
        name = layer.name
        self.labels.value = layer
        self.status.value = (f"{int(labels.max())} wrinkle(s) in {name!r}; correct them with the paint / erase "
                             f"tools (Ctrl+Z undoes), then Measure")

    # ------------------------------------------------------------------ measure
    def measure(self, *_):
        """Measure the ROIs (or the whole map) with the current labels in a worker thread."""
        from napari.qt.threading import create_worker

        try:
            layer, source, rois = self._inputs()
            # the dock measures the Labels layer (detected, maybe edited), never re-detects: the report says
            # segmentation "none" with the parameters (their cutoff_mm is the reference of the wrinkle depths)
            settings = dataclasses.replace(self.measurement_settings(), segmentation="none")
            labels_layer = self.labels.value
            labels = None
            if labels_layer is not None:
                labels = np.array(labels_layer.data, dtype=np.int32)  # a copy: painting may go on meanwhile
                if labels.shape != source.height.shape:
                    raise UsageError(f"labels layer {labels_layer.name!r} has shape {labels.shape}, the height "
                                     f"{layer.name!r} {source.height.shape}; choose the labels detected on this "
                                     f"height")
        except ValueError as exc:
            self._show_error(str(exc))
            return
        worker = create_worker(run_measurement, source, settings, rois=rois or None, labels=labels,
                               _ignore_errors=True)
        self._start(worker, lambda run: self._on_measured(run, labels_layer), "measuring…")

    def _on_measured(self, run, labels_layer) -> None:
        self.report, self._source = run.report, run.source
        report = run.report
        self._fill_roi_table(report)
        self._fill_wrinkle_table(report)
        if labels_layer is not None and labels_layer in self.viewer.layers:
            features = {"index": np.asarray(report.wrinkles["label"], dtype=np.int64)}
            features.update({k: np.asarray(v) for k, v in report.wrinkles.items() if k != "label"})
            labels_layer.features = features
        n_w = len(report.wrinkles.get("label", ()))
        self.status.value = (f"{len(report.rois)} ROI(s), {n_w} wrinkle(s)"
                             + ("" if labels_layer is not None else "; no wrinkle labels: Detect wrinkles first "
                                                                     "for wrinkle statistics"))
        if report.warnings:
            self.error.value = "\n".join(report.warnings)

    def _fill_roi_table(self, report) -> None:
        t = self.roi_table
        first = report.rois[0]
        names = list(first.values)
        t.clear()
        t.setColumnCount(3 + len(report.rois))
        t.setHorizontalHeaderLabels(["group", "parameter", "unit", *[r.name for r in report.rois]])
        t.setRowCount(len(names))
        for i, name in enumerate(names):
            cells = [first.groups[name], name, first.units[name],
                     *[f"{r.values.get(name, float('nan')):.5g}" for r in report.rois]]
            for j, text in enumerate(cells):
                t.setItem(i, j, QTableWidgetItem(text))
        t.resizeColumnsToContents()

    def _fill_wrinkle_table(self, report) -> None:
        t = self.wrinkle_table
        cols = list(report.wrinkles)
        n = len(report.wrinkles.get("label", ()))
        t.clear()
        t.setColumnCount(len(cols))
        t.setHorizontalHeaderLabels([f"{c} ({u})" if (u := report.wrinkle_units.get(c, "")) not in ("", "1")
                                     else c for c in cols])
        t.setRowCount(n)
        for i in range(n):
            for j, c in enumerate(cols):
                v = report.wrinkles[c][i]
                text = f"{v:.5g}" if isinstance(v, (float, np.floating)) else str(v)
                t.setItem(i, j, QTableWidgetItem(text))
        t.resizeColumnsToContents()

    # ------------------------------------------------------------------ export
    def _export_dialog(self, *_):
        path, _ = QFileDialog.getSaveFileName(self, "Export measurement report", "report.csv", "CSV (*.csv)")
        if path:
            self.export(path)

    def export(self, path) -> dict | None:
        """Write the last report as ``<stem>.csv``, ``<stem>.json`` (+ ``<stem>_wrinkles.csv``).

        When ``<stem>.csv`` exists (the file dialog asked to replace it) its JSON and wrinkle CSV are replaced
        with it; otherwise an existing JSON or wrinkle CSV of that name is an error and nothing is written.
        """
        from ..io.report import output_paths

        if self.report is None:
            self._show_error("nothing to export: click Measure first")
            return None
        path = Path(path)
        if path.suffix.lower() != ".csv":
            path = path.with_suffix(".csv")
        try:
            csv_existed = output_paths(path)["csv"].exists()
            written = MeasurementOutputs(report=path, overwrite=csv_existed).write(self.report, self._source)
        except (OSError, ValueError) as exc:
            self._show_error(f"export failed: {exc}")
            return None
        self.error.value = ""
        self.status.value = "wrote " + ", ".join(p.name for p in written.values())
        return written

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh_layers)
        super().closeEvent(event)
