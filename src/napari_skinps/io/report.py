"""Writing a :class:`napari_skinps.roughness.measurement.MeasurementReport` as CSV and JSON (atomic, no silent overwrite).

Public objects
--------------
report_rows        per-ROI rows ``{roi, group, parameter, value, unit}`` (one per ROI per number, display units).
wrinkle_rows       per-wrinkle rows ``{roi, label, <wrinkle columns>...}`` (one per wrinkle per member ROI; depths µm).
report_to_dict     the JSON document (units, filter settings, ROI geometry in mm, software version, metadata).
write_report       ``report.csv`` + ``report.json`` (+ ``report_wrinkles.csv``) next to each other, atomically.
output_paths       the file names :func:`write_report` would write for a CSV path.
METADATA_FIELDS    the acquisition metadata fields copied into reports (identifiers, never names or notes).
SCHEMA             ``"napari-skinps/measurement-report/1"``, the JSON schema identifier.
ReportError        raised for bad input (a ``ValueError``).

Files (see docs/measurement.md for the full schema)
---------------------------------------------------
``<stem>.csv``
    Header ``roi,group,parameter,value,unit``; value in full precision (``repr`` of the float), NaN written as
    an empty field; in the units a researcher reads (:func:`napari_skinps.roughness.result.display`: heights
    µm, volumes µm³/mm², ``mm²``, ``1/cm²``).
``<stem>_wrinkles.csv``
    Header ``roi,label,<other columns of WRINKLE_COLUMNS>`` (names carry the unit: ``length_mm``, ``volume_mm3``,
    and the depths in µm ``mean_depth_um``, ``max_depth_um``); one row per wrinkle per ROI it belongs to; written
    when the report has wrinkle labels. The JSON keeps the library's names and units (mm, schema ``/1``).
``<stem>.json``
    ``schema``, ``software``, ``created``, ``source``, ``pixel_size_mm``, ``shape``, ``settings`` (filters,
    segmentation), ``metadata``, ``rois`` (name, kind, ``vertices_mm``, ``vertices_px``, clipped, warnings,
    ``parameters`` {name: {value, unit, group}}, notes, wrinkle labels), ``wrinkles`` (columns with units and
    the table), ``warnings``. NaN is written as ``null``.

Privacy: only :data:`METADATA_FIELDS` of the acquisition metadata are written (pseudonymous subject ID, body
site, date, device, calibration file name), by :func:`napari_skinps.io.privacy.export_metadata`, the one export
policy; free-text ``notes``, ``extra`` fields and absolute paths are dropped because they may hold personal names.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import math
import os
from pathlib import Path

import numpy as np

from ..errors import OutputExistsError, SkinpsError
from .jsonio import json_text
from .native import atomic_write
from .privacy import EXPORT_FIELDS, export_metadata

__all__ = ["METADATA_FIELDS", "SCHEMA", "ReportError", "output_paths", "report_rows", "report_to_dict",
           "wrinkle_rows", "write_report"]

SCHEMA = "napari-skinps/measurement-report/1"
#: acquisition metadata keys written to reports (never names / free text): the export policy's fields.
METADATA_FIELDS = EXPORT_FIELDS
CSV_FIELDS = ("roi", "group", "parameter", "value", "unit")


class ReportError(SkinpsError, ValueError):
    """Bad input to the report writers."""


def _check(report):
    from ..roughness.measurement import MeasurementReport

    if not isinstance(report, MeasurementReport):
        raise ReportError(f"report must be a MeasurementReport, got {type(report).__name__}")


def _num(v):
    """JSON-ready scalar: NaN/inf -> None, numpy -> Python."""
    if isinstance(v, (np.generic,)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _csv_value(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else repr(float(v))
    return str(v)


def report_rows(report) -> list[dict]:
    """One dict per ROI per number: ``roi``, ``group``, ``parameter``, ``value`` (float), ``unit``."""
    from ..roughness.result import display

    _check(report)
    rows = []
    for r in report.rois:
        for k, v in r.values.items():
            value, unit = display(k, float(v), r.units[k])
            rows.append({"roi": r.name, "group": r.groups[k], "parameter": k, "value": value, "unit": unit})
    return rows


def _wrinkle_header(report) -> list[str]:
    """Wrinkle-table columns (their names carry the unit: ``length_mm``, ``volume_mm3``, ...)."""
    return [k for k in report.wrinkles if k not in ("label", "rois")]


def _csv_column(name: str) -> tuple[str, float]:
    """CSV name and factor of a wrinkle column: depths in µm (``mean_depth_mm`` -> ``mean_depth_um``)."""
    from ..roughness.result import HEIGHT_AXIS

    return (name[:-3] + "_um", 1000.0) if name in HEIGHT_AXIS and name.endswith("_mm") else (name, 1.0)


def wrinkle_rows(report) -> list[dict]:
    """One dict per wrinkle per ROI it belongs to (``roi`` is empty for wrinkles in no ROI)."""
    _check(report)
    t = report.wrinkles
    cols = _wrinkle_header(report)
    rows = []
    named = {k: _csv_column(k) for k in cols}
    for i, label in enumerate(np.asarray(t.get("label", []))):
        member = str(t["rois"][i]) if "rois" in t else ""
        for roi in (member.split(";") if member else [""]):
            row = {"roi": roi, "label": int(label)}
            row.update({named[k][0]: (t[k][i].item() if hasattr(t[k][i], "item") else t[k][i]) * named[k][1]
                        for k in cols})
            rows.append(row)
    return rows


def report_to_dict(report, *, source: str | None = None, include_provenance: bool = False) -> dict:
    """The JSON document of a report (see the module docstring); NaN -> None. ``include_provenance``: the
    acquisition metadata as stored (``--include-provenance``), not only the export policy's fields."""
    _check(report)
    md = export_metadata(report.metadata, include_provenance=include_provenance)
    dx = report.pixel_size_mm
    rois = []
    for r in report.rois:
        rois.append({
            "name": r.name, "kind": r.roi.kind, "vertices_mm": r.vertices_mm.tolist(),
            "vertices_px": r.roi.vertices_px.tolist(), "coordinates": "(row, col); row down, pixel centres at "
                                                                      "index * pixel_size_mm",
            "clipped": r.clipped, "warnings": list(r.warnings),
            "parameters": {k: {"value": _num(float(v)), "unit": r.units[k], "group": r.groups[k]}
                           for k, v in r.values.items()},
            "notes": {k: _num(v) for k, v in r.notes.items()},
            "wrinkle_labels": list(r.wrinkle_labels)})
    t = report.wrinkles
    table = {k: [_num(x.item() if hasattr(x, "item") else x) for x in np.asarray(v).tolist()]
             for k, v in t.items()}
    return {
        "schema": SCHEMA,
        "software": {"name": "napari-skinps", "version": report.software_version},
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "source": source,
        "pixel_size_mm": dx, "shape": list(report.shape),
        "settings": report.settings.to_dict(),
        "metadata": md,
        "rois": rois,
        "wrinkles": {"n": int(len(t.get("label", []))), "labels": report.labels_source,
                     "units": dict(report.wrinkle_units),
                     "membership": report.settings.membership, "columns": table},
        "warnings": list(report.warnings),
    }


def output_paths(csv_path: str | os.PathLike) -> dict[str, Path]:
    """``{"csv": <stem>.csv, "json": <stem>.json, "wrinkles": <stem>_wrinkles.csv}`` beside ``csv_path``."""
    p = Path(csv_path)
    if p.suffix.lower() != ".csv":
        raise ReportError(f"output {p} must end in .csv (the JSON and wrinkle CSV are written beside it)")
    return {"csv": p, "json": p.with_suffix(".json"), "wrinkles": p.with_name(p.stem + "_wrinkles.csv")}


def _write_csv(tmp: Path, header, rows):
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(header), extrasaction="raise")
        w.writeheader()
        for row in rows:
            w.writerow({k: _csv_value(v) for k, v in row.items()})


def write_report(report, csv_path: str | os.PathLike, *, overwrite: bool = False,
                 source: str | None = None, extra: dict | None = None,
                 include_provenance: bool = False) -> dict[str, Path]:
    """Write ``<stem>.csv``, ``<stem>.json`` and (with wrinkle labels) ``<stem>_wrinkles.csv``.

    Parameters
    ----------
    report : MeasurementReport
    csv_path : path-like
        The per-ROI CSV (must end in ``.csv``); the others are written beside it (:func:`output_paths`).
    overwrite : bool
        Replace existing files; otherwise any existing target raises before anything is written.
    source : str, optional
        Input description stored in the JSON (e.g. the height file name).
    extra : dict of str to (path, callable), optional
        Further files written in the same all-or-none step: ``{key: (path, write(temporary_path))}`` (the
        ``skinps measure`` X3P and mesh).
    include_provenance : bool
        The full acquisition metadata in the JSON (``--include-provenance``); default the export policy's fields.

    Returns
    -------
    dict of str to Path
        The files written (keys ``"csv"``, ``"json"``, and ``"wrinkles"`` when written).

    Raises
    ------
    FileExistsError
        A target exists and ``overwrite`` is False (nothing is written).
    FileNotFoundError
        The folder does not exist.
    """
    _check(report)
    paths = output_paths(csv_path)
    if report.labels is None:
        del paths["wrinkles"]
    extra = dict(extra or {})
    paths.update({k: Path(p) for k, (p, _write) in extra.items()})
    if not overwrite:
        existing = [str(p) for p in paths.values() if p.exists()]
        if existing:
            raise OutputExistsError(f"{', '.join(existing)} exist(s); refusing to overwrite (pass overwrite=True / "
                                  f"--overwrite)")
    doc = report_to_dict(report, source=source, include_provenance=include_provenance)
    # every file is first written to a temporary beside its target; all are moved into place only after all
    # temporaries were written, so a failure leaves no partial report behind
    with contextlib.ExitStack() as stack:
        tmps = {k: stack.enter_context(atomic_write(p, overwrite=overwrite)) for k, p in paths.items()}
        _write_csv(tmps["csv"], CSV_FIELDS, report_rows(report))
        tmps["json"].write_text(json_text(doc, indent=1), encoding="utf-8")
        if "wrinkles" in tmps:
            _write_csv(tmps["wrinkles"], ["roi", "label", *(_csv_column(k)[0] for k in _wrinkle_header(report))],
                       wrinkle_rows(report))
        for k, (_path, write) in extra.items():
            write(tmps[k])
    return paths
