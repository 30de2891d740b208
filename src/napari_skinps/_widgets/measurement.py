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
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton
from qtpy.QtCore import Qt
from qtpy.QtWidgets import (QAbstractItemView, QFileDialog, QSplitter, QTableWidget, QTabWidget,
                            QVBoxLayout, QWidget)
from superqt import QCollapsible

from ..errors import UsageError
from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY, KIND_KEY
from ..roi import roi_masks
from ..roughness.measurement import FORM_CHOICES, MEMBERSHIP_RULES, MeasurementSettings
from ..roughness.workflow import HeightSource, MeasurementOutputs, detect_wrinkles, run_measurement
from ..wrinkles.segmentation import SEGMENTATION_METHODS, SegmentationParams
from ._coords import pixel_size_of, shapes_rois, to_pixels
from ._layer_update import OWNER_KEY, add_or_update_layers
from ._measurement_parts import dock_wording, fill_roi_table, fill_wrinkle_table, param_widgets, read_params
from ._scroll import ScrollArea
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["MeasurementWidget"]

#: layer metadata kind of the wrinkle Labels layer
LABELS_KIND = "wrinkle_labels"
#: rows the results tables show at least (the 1366 × 768 minimum); the splitter gives them the rest
TABLE_MIN_ROWS = 7


def _kind(layer) -> str:
    return type(layer).__name__


def _section(title: str, widgets, *, expanded: bool = True) -> QCollapsible:
    """A collapsible section (superqt, napari's own widget library) holding magicgui widgets."""
    sec = QCollapsible(title)
    sec.addWidget(Container(widgets=list(widgets)).native)
    sec.expand(animate=False) if expanded else sec.collapse(animate=False)
    return sec


class MeasurementWidget(WorkerDockMixin, QWidget):
    """Dock widget: wrinkle segmentation (editable labels) and per-ROI roughness / wrinkle measurement.

    Layout: the inputs in a scroll area (sections "Detect wrinkles", "Detection parameters" -- collapsed --,
    "Measure") above the results tables, split by a draggable splitter that gives the tables the extra height,
    so the dock fits 1366 × 768 and the tables show ≥ 6 rows there (≥ 12 at 1920 × 1080).
    """

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.report = None  #: the last :class:`~napari_skinps.roughness.measurement.MeasurementReport`
        self._source = None  # the HeightSource the last report was measured on
        self._height_chosen = False  # the user picked a height: layer changes no longer re-choose it

        defaults = MeasurementSettings()
        self.height = ComboBox(label="height", choices=self._height_choices, nullable=True,
                               tooltip="height layer measured (default: a corrected height, else the channel "
                                       "least flattened by interreflection: blue > green > white > red)")
        self.method = ComboBox(label="method", choices=list(SEGMENTATION_METHODS),
                               value=defaults.segmentation if defaults.segmentation in SEGMENTATION_METHODS
                               else next(iter(SEGMENTATION_METHODS)),
                               tooltip="watershed: thesis §4.6.3 (Gaussian high-pass + watershed); sato / frangi "
                                       "/ meijering: scikit-image valley filters as well")
        self.param_widgets = param_widgets()
        self.seeds = ComboBox(label="seeds", choices=self._layer_choices("Points"), nullable=True,
                              tooltip="optional Points layer: only the wrinkles under the points are detected")
        self.rois = ComboBox(label="ROIs", choices=self._layer_choices("Shapes"), nullable=True,
                             tooltip="optional Shapes layer: rectangles / polygons restrict detection and are "
                                     "the measurement areas (named by a 'name' feature); empty: the whole map")
        self.labels = ComboBox(label="wrinkle labels", choices=self._layer_choices("Labels"), nullable=True,
                               tooltip="Labels layer measured (edit it with napari's paint / erase tools)")
        self.form = ComboBox(label="form removal", choices=list(FORM_CHOICES), value=defaults.form,
                             tooltip="F-operator fitted per ROI and subtracted before the filters")
        self.short_cutoff = FloatSpinBox(label="λs (mm, 0 = off)", value=defaults.short_cutoff_mm or 0.0, min=0.0,
                                         max=100.0, step=0.01,
                                         tooltip="S-filter: Gaussian low-pass removing wavelengths shorter than "
                                                 "λs (noise), mm; 0 = none")
        self.cutoff = FloatSpinBox(label="λc (mm, 0 = off)", value=defaults.cutoff_mm or 0.0, min=0.0, max=1000.0,
                                   step=0.1,
                                   tooltip=f"L-filter: Gaussian high-pass removing wavelengths longer than λc "
                                           f"(form, waviness), mm; default {defaults.cutoff_mm:g} mm (ISO 4288 "
                                           f"for skin, Ra 10–80 µm); at most the ROI's shorter side; 0 = none")
        self.fractal = CheckBox(text="fractal dimension", value=bool(defaults.fractal_methods))
        self.membership = ComboBox(label="wrinkle in ROI by", choices=sorted(MEMBERSHIP_RULES),
                                   value=defaults.membership,
                                   tooltip="which whole wrinkles an ROI counts: centroid -- the wrinkle's "
                                           "centroid lies in it; overlap -- at least half of its pixels do "
                                           "(lengths and volumes 'in ROI' are clipped to it either way)")
        self.detect_button = PushButton(text="Detect wrinkles")
        self.measure_button = PushButton(text="Measure")
        self.export_button = PushButton(text="Export CSV/JSON…", enabled=False)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        self.notes = Label(value="")  # the report's warnings (numbers not reported, clipped ROIs): not errors
        self.notes.native.setStyleSheet("color: #e0a040")
        for label in (self.status, self.error, self.notes):
            label.native.setWordWrap(True)

        self.sections = {
            "detect": _section("1. Detect wrinkles", [self.method, self.seeds, self.rois, self.detect_button]),
            "parameters": _section("Detection parameters", self.param_widgets.values(), expanded=False),
            "measure": _section("2. Measure", [self.labels, self.form, self.short_cutoff, self.cutoff,
                                               self.fractal, self.membership]),
        }
        buttons = Container(widgets=[self.measure_button, self.export_button], layout="horizontal", labels=False)
        buttons.margins = (0, 0, 0, 0)
        inputs = QWidget()
        col = QVBoxLayout(inputs)
        col.setContentsMargins(0, 0, 0, 0)
        col.addWidget(Container(widgets=[self.height]).native)
        for sec in self.sections.values():
            col.addWidget(sec)
        col.addWidget(Container(widgets=[buttons, self.progress, self.status, self.error, self.notes],
                                labels=False).native)
        col.addStretch(1)
        self.scroll = ScrollArea(inputs, min_height=160, content_width=False)  # as wide as the results

        self.roi_table = self._table()
        self.wrinkle_table = self._table()
        self.tabs = QTabWidget()
        self.tabs.addTab(self.roi_table, "ROI parameters")
        self.tabs.addTab(self.wrinkle_table, "wrinkles")
        self.splitter = QSplitter(Qt.Orientation.Vertical)
        self.splitter.addWidget(self.scroll)
        self.splitter.addWidget(self.tabs)
        self.splitter.setChildrenCollapsible(False)
        self.splitter.setStretchFactor(0, 0)
        self.splitter.setStretchFactor(1, 1)  # extra height goes to the results
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.splitter)

        self.detect_button.changed.connect(self.detect)
        self.measure_button.changed.connect(self.measure)
        self.export_button.changed.connect(self._export_dialog)
        self.height.changed.connect(self._on_height_picked)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh_layers)
        self._refresh_layers()

    # ------------------------------------------------------------------ widgets
    def showEvent(self, event):  # noqa: N802 (Qt API)
        """First shown: the inputs get their height up to 55 % of the dock, the tables the rest (≥ 45 %)."""
        super().showEvent(event)
        total = self.splitter.height()
        if not getattr(self, "_sized", False) and total > 0:
            self._sized = True
            top = min(self.scroll.widget().sizeHint().height() + 2, int(0.55 * total))
            self.splitter.setSizes([top, total - top])

    @staticmethod
    def _table() -> QTableWidget:
        t = QTableWidget(0, 0)
        t.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        t.setMinimumHeight(t.horizontalHeader().sizeHint().height() + 2 * t.frameWidth()
                           + TABLE_MIN_ROWS * t.verticalHeader().defaultSectionSize())
        return t

    def segmentation_params(self) -> SegmentationParams:
        """The parameters as typed (raises ``SegmentationError`` naming the field by its label)."""
        return read_params(self.param_widgets)

    def _show_error(self, message: str) -> None:
        self.error.value = dock_wording(message)

    def _on_error(self, exc: Exception) -> None:
        # the message alone, in the dock's words (napari's worker also posts a notification with the class)
        self._show_error(str(exc))
        self.status.value = "failed"

    # ------------------------------------------------------------------ layers
    def _height_choices(self, _widget=None):
        images = [ly for ly in self.viewer.layers if _kind(ly) == "Image" and not ly.rgb and ly.ndim == 2]
        kinds = [ly for ly in images if ly.metadata.get(KIND_KEY) in ("height", "true_height")]
        return [(ly.name, ly) for ly in (kinds or images)]

    def _layer_choices(self, kind: str):
        def choices(_widget=None):
            return [(ly.name, ly) for ly in self.viewer.layers if _kind(ly) == kind]
        return choices

    def _recommended_height(self, heights):
        """A corrected height when present, else the channel :func:`~napari_skinps.interreflection.recommend.
        recommended_channel` names, else the first visible height."""
        from ..interreflection.recommend import recommended_channel

        by_channel = {}
        for ly in heights:
            by_channel.setdefault(ly.metadata.get(CHANNEL_KEY), ly)
        if "corrected" in by_channel:
            return by_channel["corrected"]
        channels = [c for c in by_channel if c]
        if channels:
            return by_channel[recommended_channel(channels)[0]]
        return ([ly for ly in heights if ly.visible] or heights)[0]

    def _refresh_layers(self, *_):
        with self.height.changed.blocked():  # a layer event is not the user's pick
            self.height.reset_choices()
        for combo in (self.seeds, self.rois, self.labels):
            combo.reset_choices()
        heights = [ly for ly in self.height.choices if ly is not None]
        if heights and (self.height.value is None or not self._height_chosen):
            best = self._recommended_height(heights)
            if best is not self.height.value:
                with self.height.changed.blocked():
                    self.height.value = best
        self._update_enabled()

    def _on_height_picked(self, *_):
        self._height_chosen = self.height.value is not None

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

        self.notes.value = ""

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
        fill_roi_table(self.roi_table, report)
        fill_wrinkle_table(self.wrinkle_table, report)
        if labels_layer is not None and labels_layer in self.viewer.layers:
            features = {"index": np.asarray(report.wrinkles["label"], dtype=np.int64)}
            features.update({k: np.asarray(v) for k, v in report.wrinkles.items() if k != "label"})
            labels_layer.features = features
        n_w = len(report.wrinkles.get("label", ()))
        self.status.value = (f"{len(report.rois)} ROI(s), {n_w} wrinkle(s)"
                             + ("" if labels_layer is not None else "; no wrinkle labels: Detect wrinkles first "
                                                                     "for wrinkle statistics"))
        self.notes.value = dock_wording("\n".join(report.warnings))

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
