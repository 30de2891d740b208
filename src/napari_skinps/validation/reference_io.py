"""Files of the reference validation: reference heights, marker files, study manifests, output folders.

The runs themselves (one folder, a study) are in :mod:`napari_skinps.validation.workflow`.

Public objects
--------------
read_reference            a reference height map + pixel size (float32 TIFF from ``io.native.write_height_tiff``, X3P).
read_markers              marker pairs from a CSV file (``ref_row_mm, ref_col_mm, our_row_mm, our_col_mm``).
read_manifest             a study manifest (``subject_id, group, recon_dir, reference`` + optional columns).
reference_scale           the reference's pixel size: the override if given, else the file's (the one rule).
StudyEntry                one manifest row.
check_output_dir          refuse an output folder that would lose data (before the work).
write_subject_validation  table CSV + Markdown + error-map TIFFs + registration JSON, atomically.
write_study               per-subject CSV, summary CSV, Markdown tables, registrations JSON, atomically.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError
from ..io.jsonio import json_text
from .reference import SubjectValidation, ValidationTable
from .metrics import ValidationError

__all__ = ["StudyEntry", "check_output_dir", "read_manifest", "read_markers", "read_reference", "reference_scale",
           "write_study", "write_subject_validation"]

MANIFEST_COLUMNS = ("subject_id", "group", "recon_dir", "reference")
MARKER_COLUMNS = ("ref_row_mm", "ref_col_mm", "our_row_mm", "our_col_mm")
CORRECTED_PREFIX = "corrected:"
CORRECTED_CHANNEL = "corrected"


def read_reference(path, *, pixel_size_mm: float | None = None,
                   height_unit: str | None = None) -> tuple[np.ndarray, float]:
    """Read a reference height map: ``(height (Hr, Wr) float32 mm, pixel_size_mm)``.

    Parameters
    ----------
    path : path-like
        ``.tif``/``.tiff`` written by :func:`napari_skinps.io.native.write_height_tiff` (the pixel size in its
        description) or an ISO 25178-72 ``.x3p`` file; a ``.npy`` array needs ``pixel_size_mm``.
    pixel_size_mm : float, optional
        Overrides (or supplies) the file's pixel size, mm.
    height_unit : str, optional
        Unit of a plain TIFF's heights when the file carries none (``mm``, ``um``, ``m``); converted to mm.

    Raises
    ------
    ValidationError
        Unknown format, or no pixel size in the file and none given.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such reference file")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        from ..io.native import read_height_tiff

        h, px, unit = read_height_tiff(path, height_unit=height_unit)
        if px is not None and unit != "mm":  # without a pixel size the message below says what is missing
            raise ValidationError(f"{path}: heights in {unit!r}; a reference in mm is needed")
    elif suffix == ".x3p":
        from ..io.x3p import read_x3p

        h, px, _meta = read_x3p(path)
    elif suffix == ".npy":
        h, px = np.load(path), None
    else:
        raise ValidationError(f"{path}: unknown reference format {suffix!r}; use a height .tif, .x3p or .npy")
    px = reference_scale(px, pixel_size_mm, source=str(path))
    h = np.asarray(h, dtype=np.float32)
    if h.ndim != 2:
        raise ValidationError(f"{path}: a reference must be a (H, W) height map, got shape {h.shape}")
    return h, px


def reference_scale(file_pixel_size_mm: float | None, override_mm: float | None, *, source: str = "reference"):
    """The reference's pixel size (mm): ``override_mm`` when given, else the file's; neither -> ValidationError
    (its ``setting`` is ``"reference_pixel_size_mm"``: each front end names its own field for it).

    The one scale rule of the validation (``skinps validate``, the Validation dock, study manifests).
    """
    px = override_mm if override_mm is not None else file_pixel_size_mm
    if px is None:
        raise ValidationError(f"{source}: the reference has no pixel size; set reference_pixel_size_mm",
                              setting="reference_pixel_size_mm")
    return float(px)


def read_markers(path) -> tuple[np.ndarray, np.ndarray]:
    """``(reference (N, 2), ours (N, 2))`` napari world coordinates ``(row·px, col·px)`` mm from a CSV file with
    the header ``ref_row_mm,ref_col_mm,our_row_mm,our_col_mm``."""
    path = Path(path)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or any(c not in rows[0] for c in MARKER_COLUMNS):
        raise ValidationError(f"{path}: a marker file needs the columns {', '.join(MARKER_COLUMNS)}")
    try:
        a = np.array([[float(r[c]) for c in MARKER_COLUMNS] for r in rows])
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{path}: marker coordinates must be numbers of mm ({exc})") from None
    return a[:, :2], a[:, 2:]


@dataclass(frozen=True)
class StudyEntry:
    """One subject of a study manifest (paths resolved against the manifest's folder)."""

    subject_id: str
    group: str
    recon_dir: Path
    reference: Path
    reference_pixel_size_mm: float | None = None
    markers: Path | None = None
    corrected: dict = field(default_factory=dict)


def read_manifest(path) -> list[StudyEntry]:
    """Read a study manifest CSV.

    Columns ``subject_id, group, recon_dir, reference`` (required); ``reference_pixel_size_mm``, ``markers``
    (a marker CSV) and ``corrected:<method>`` (a corrected height TIFF on our grid) are optional. Relative
    paths are relative to the manifest's folder.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such manifest")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0]) if rows else []
    missing = [c for c in MANIFEST_COLUMNS if c not in header]
    if not rows or missing:
        raise ValidationError(f"{path}: a manifest needs the columns {', '.join(MANIFEST_COLUMNS)} and at least one "
                              f"row (missing: {', '.join(missing) or 'rows'})")
    base = path.parent

    def resolve(p):
        return Path(p) if Path(p).is_absolute() else base / p

    out, seen = [], set()
    for i, r in enumerate(rows, start=2):
        sid = (r["subject_id"] or "").strip()
        if not sid or sid in seen:
            raise ValidationError(f"{path}, line {i}: subject_id {sid!r} is empty or repeated")
        seen.add(sid)
        px = (r.get("reference_pixel_size_mm") or "").strip()
        out.append(StudyEntry(
            subject_id=sid, group=(r["group"] or "").strip() or "all", recon_dir=resolve(r["recon_dir"]),
            reference=resolve(r["reference"]), reference_pixel_size_mm=float(px) if px else None,
            markers=resolve(r["markers"]) if (r.get("markers") or "").strip() else None,
            corrected={k[len(CORRECTED_PREFIX):]: resolve(v) for k, v in r.items()
                       if k and k.startswith(CORRECTED_PREFIX) and (v or "").strip()}))
    return out


#: What a validate output folder holds: only such a folder is ever replaced (with ``overwrite``).
_OUTPUT_ENTRIES = {"validation.csv", "validation.md", "registration.json", "errors", "study_subjects.csv",
                   "study_summary.csv", "study_tables.md", "registrations.json"}


def _not_a_validation(folder: Path) -> str | None:
    names = {e.name for e in folder.iterdir()}
    if names <= _OUTPUT_ENTRIES and names & {"validation.csv", "study_subjects.csv"}:
        return None
    return f"it holds {', '.join(sorted(names - _OUTPUT_ENTRIES)) or 'no table'}"


def check_output_dir(out_dir, *, overwrite: bool, inputs=()) -> None:
    """Refuse a file, a folder that is or holds one of ``inputs``, the working/home/root folder, and a
    non-empty folder unless ``overwrite`` — and even then anything but a previous validate output (call it
    before the work, too)."""
    from ..io.output import check_output_folder

    check_output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=_not_a_validation,
                        what="'skinps validate'")


def _atomic_dir(out_dir: Path, *, overwrite: bool, inputs=()):
    """The shared output folder (:func:`napari_skinps.io.output.output_folder`) with validate's own check."""
    from ..io.output import output_folder

    return output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=_not_a_validation,
                         what="'skinps validate'")


def write_subject_validation(result: SubjectValidation, out_dir, *, overwrite: bool = False,
                             source: dict | None = None, inputs=()) -> Path:
    """Write ``validation.csv``, ``validation.md``, ``registration.json`` and ``errors/<method>_<channel>_
    {height_error_mm,normal_error}.tif`` (reference grid, float32, NaN where not compared) into ``out_dir``."""
    from ..io.native import write_height_tiff

    table = ValidationTable(tuple(result.rows()))
    with _atomic_dir(Path(out_dir), overwrite=overwrite, inputs=inputs) as tmp:
        (tmp / "validation.csv").write_text(table.to_csv_text())
        (tmp / "validation.md").write_text(f"# Validation of {result.subject_id or 'subject'}\n\n"
                                           + table.to_markdown())
        (tmp / "registration.json").write_text(json_text({"subject_id": result.subject_id, **(source or {}),
                                                           "registration": result.registration.to_dict()}))
        (tmp / "errors").mkdir()
        for (method, channel), cmp in result.comparisons.items():
            for name, arr, unit in (("height_error_mm", cmp.height_error_mm, "mm"),
                                    ("normal_error", cmp.normal_error, "1")):
                write_height_tiff(tmp / "errors" / f"{method}_{channel}_{name}.tif", arr,
                                  pixel_size_mm=result.reference_pixel_size_mm, unit=unit)
    return Path(out_dir)


def write_study(table: ValidationTable, results, out_dir, *, overwrite: bool = False, inputs=()) -> Path:
    """Write ``study_subjects.csv`` (one row per subject × method × channel), ``study_summary.csv`` (mean, SD),
    ``study_tables.md`` (the thesis's table formats: per group, per subject) and ``registrations.json`` into ``out_dir``."""
    with _atomic_dir(Path(out_dir), overwrite=overwrite, inputs=inputs) as tmp:
        (tmp / "study_subjects.csv").write_text(table.to_csv_text())
        (tmp / "study_summary.csv").write_text(table.to_csv_text(summary=True))
        (tmp / "study_tables.md").write_text("# Validation study\n\n## Mean and SD per group (thesis Tables 4.5-4.7)"
                                             "\n\n" + table.to_markdown() + "\n## Per subject (thesis Tables 4.1, "
                                             "4.2)\n\n" + table.subjects_markdown())
        (tmp / "registrations.json").write_text(json_text({r.subject_id: r.registration.to_dict()
                                                            for r in results}))
    return Path(out_dir)
