"""Parts of the "Wrinkles & roughness" dock: the detection-parameter fields, error wording, result tables.

Public objects
--------------
PARAM_LABELS      :class:`~napari_skinps.wrinkles.segmentation.SegmentationParams` field -> (label, unit) shown.
param_widgets     one magicgui input per field: the label a user understands, a tooltip with the unit and what it does.
read_params       the inputs -> ``SegmentationParams`` (errors name the fields by their labels).
dock_wording      a library message in the dock's own words: field names become the labels the dock shows.
fill_roi_table    per-ROI numbers -> QTableWidget (display units: µm heights, µm³/mm² volumes, mm², 1/cm²).
fill_wrinkle_table  per-wrinkle table -> QTableWidget, headers ``name (unit)`` without a repeated unit.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
from magicgui.widgets import FloatSpinBox, LineEdit
from qtpy.QtWidgets import QTableWidgetItem

from ..roughness.result import display, display_name
from ..wrinkles.segmentation import SegmentationError, SegmentationParams

__all__ = ["PARAM_LABELS", "dock_wording", "fill_roi_table", "fill_wrinkle_table", "param_widgets", "read_params"]

#: field -> (label, unit): what the detection parameters mean to a user; the unit goes into label and tooltip.
PARAM_LABELS = {
    "cutoff_mm": ("reference surface cut-off", "mm"),
    "smoothing_mm": ("depth smoothing (0 = off)", "mm"),
    "depth_threshold_mm": ("minimum wrinkle depth", "mm"),
    "hysteresis_fraction": ("keep shallower parts down to", "× minimum depth"),
    "extent_fraction": ("wrinkle edge at", "× centre depth"),
    "max_width_mm": ("maximum wrinkle width", "mm"),
    "exclusion_mm": ("bridging margin", "mm"),
    "min_length_mm": ("minimum wrinkle length", "mm"),
    "min_area_mm2": ("minimum wrinkle area", "mm²"),
    "sigmas_mm": ("ridge filter scales σ", "mm, comma-separated"),
    "ridge_threshold": ("ridge threshold (0 = method default)", "× strongest response"),
    "line_fraction": ("share of core on the ridge", "fraction"),
    "seed_radius_mm": ("seed snap radius", "mm"),
    "seed_min_depth_mm": ("seed minimum depth", "mm"),
}
#: library wording -> the dock's (the measurement section's fields; the λc of a *segmentation* is the reference
#: surface cut-off above)
_MEASUREMENT_WORDS = {"short_cutoff_mm (λs)": "λs", "cutoff_mm (λc)": "λc", "wrinkle_reference_cutoff_mm":
                      "wrinkle depth reference cut-off", "form_degree": "form degree"}


def _label(name: str) -> str:
    text, unit = PARAM_LABELS[name]
    return f"{text} ({unit.split(',')[0]})"


def _field_docs(cls) -> dict[str, str]:
    """``{name: description}`` of the numpydoc "Parameters" of a dataclass (docstring_parser, magicgui's own)."""
    import docstring_parser

    return {p.arg_name: " ".join((p.description or "").split())
            for p in docstring_parser.parse(cls.__doc__ or "").params}


def param_widgets() -> dict:
    """One input per :class:`SegmentationParams` field: label from :data:`PARAM_LABELS`, default from the
    dataclass, tooltip = unit + its docstring. Optional fields (``float | None``) read 0 as None."""
    docs = _field_docs(SegmentationParams)
    out = {}
    for f in dataclasses.fields(SegmentationParams):
        default = f.default
        tip = f"Unit: {PARAM_LABELS[f.name][1]}. {docs.get(f.name, '')}"
        if isinstance(default, tuple):
            out[f.name] = LineEdit(label=_label(f.name), value=", ".join(f"{v:g}" for v in default), tooltip=tip)
            continue
        w = FloatSpinBox(label=_label(f.name), value=0.0 if default is None else float(default), min=0.0,
                         max=1000.0, step=0.01, tooltip=tip)
        w.native.setDecimals(3)
        out[f.name] = w
    return out


def _optional(f: dataclasses.Field) -> bool:
    return f.default is None or "None" in str(f.type)


def read_params(widgets: dict) -> SegmentationParams:
    """The parameters as typed; a bad value raises ``SegmentationError`` naming the field by its label."""
    optional = {f.name for f in dataclasses.fields(SegmentationParams) if _optional(f)}
    kw = {}
    for name, w in widgets.items():
        if isinstance(w, LineEdit):
            try:
                kw[name] = tuple(float(t) for t in w.value.replace(";", ",").split(",") if t.strip())
            except ValueError:
                raise SegmentationError(f"{_label(name)}: expected comma-separated numbers in mm, "
                                        f"got {w.value!r}") from None
        else:
            kw[name] = None if name in optional and w.value == 0 else float(w.value)
    try:
        return SegmentationParams(**kw)
    except SegmentationError as exc:
        raise SegmentationError(dock_wording(str(exc))) from None


def dock_wording(message: str) -> str:
    """``message`` with the library's field names replaced by the labels the dock shows (quoted)."""
    message = message.replace("SegmentationParams.", "")
    for word, label in _MEASUREMENT_WORDS.items():
        message = message.replace(word, label)
    for name in sorted(PARAM_LABELS, key=len, reverse=True):
        message = re.sub(rf"(?<![\w\"]){re.escape(name)}\b", f'"{_label(name)}"', message)
    return message


def fill_roi_table(table, report) -> None:
    """Rows = numbers, columns ``group, parameter, unit, <ROI>...``, in display units."""
    first = report.rois[0]
    names = list(first.values)
    table.clear()
    table.setColumnCount(3 + len(report.rois))
    table.setHorizontalHeaderLabels(["group", "parameter", "unit", *[r.name for r in report.rois]])
    table.setRowCount(len(names))
    for i, name in enumerate(names):
        unit = display(name, 0.0, first.units[name])[1]
        cells = [first.groups[name], name, unit,
                 *[f"{display(name, r.values.get(name, float('nan')), r.units[name])[0]:.5g}" for r in report.rois]]
        for j, text in enumerate(cells):
            table.setItem(i, j, QTableWidgetItem(text))
    table.resizeColumnsToContents()


def fill_wrinkle_table(table, report) -> None:
    """One row per wrinkle; headers ``length (mm)``, ``mean depth (µm)``, ``volume (mm³)``."""
    cols = list(report.wrinkles)
    n = len(report.wrinkles.get("label", ()))
    units = {c: display(c, 0.0, report.wrinkle_units.get(c, ""))[1] for c in cols}
    table.clear()
    table.setColumnCount(len(cols))
    table.setHorizontalHeaderLabels([display_name(c).replace("_", " ") + (f" ({units[c]})" if units[c] not in
                                                                           ("", "1") else "") for c in cols])
    table.setRowCount(n)
    for i in range(n):
        for j, c in enumerate(cols):
            v = report.wrinkles[c][i]
            text = (f"{display(c, float(v), report.wrinkle_units.get(c, ''))[0]:.5g}"
                    if isinstance(v, (float, np.floating)) else str(v))
            table.setItem(i, j, QTableWidgetItem(text))
    table.resizeColumnsToContents()
