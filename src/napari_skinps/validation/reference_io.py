"""Files of the reference validation: reference heights, marker files, study manifests, output folders.

Public objects
--------------
read_reference            a reference height map + pixel size (float32 TIFF from ``io.write_height_tiff``, X3P).
read_markers              marker pairs from a CSV file (``ref_row_mm, ref_col_mm, our_row_mm, our_col_mm``).
read_manifest             a study manifest (``subject_id, group, recon_dir, reference`` + optional columns).
StudyEntry                one manifest row.
validate_folder           one reconstruction folder against one reference (what ``skinps validate`` runs).
run_study                 every subject of a manifest → :class:`~napari_skinps.validation.reference.ValidationTable`.
write_subject_validation  table CSV + Markdown + error-map TIFFs + registration JSON, atomically.
write_study               per-subject CSV, summary CSV, Markdown tables, registrations JSON, atomically.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.jsonio import json_text
from .reference import SubjectValidation, ValidationTable, validate_against_reference
from .metrics import ValidationError

__all__ = ["StudyEntry", "check_output_dir", "read_manifest", "read_markers", "read_reference", "run_study", "validate_folder",
           "write_study", "write_subject_validation"]

MANIFEST_COLUMNS = ("subject_id", "group", "recon_dir", "reference")
MARKER_COLUMNS = ("ref_row_mm", "ref_col_mm", "our_row_mm", "our_col_mm")
CORRECTED_PREFIX = "corrected:"
CORRECTED_CHANNEL = "corrected"


def read_reference(path, *, pixel_size_mm: float | None = None) -> tuple[np.ndarray, float]:
    """Read a reference height map: ``(height (Hr, Wr) float32 mm, pixel_size_mm)``.

    Parameters
    ----------
    path : path-like
        ``.tif``/``.tiff`` written by :func:`napari_skinps.io.native.write_height_tiff` (the pixel size in its
        description) or an ISO 25178-72 ``.x3p`` file; a ``.npy`` array needs ``pixel_size_mm``.
    pixel_size_mm : float, optional
        Overrides (or supplies) the file's pixel size, mm.

    Raises
    ------
    ValidationError
        Unknown format, or no pixel size in the file and none given.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such reference file")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        from ..io.native import read_height_tiff

        h, px, unit = read_height_tiff(path)
        if px is not None and unit not in ("mm", None):
            raise ValidationError(f"{path}: heights in {unit!r}; a reference in mm is needed")
    elif suffix == ".x3p":
        from ..io.x3p import read_x3p

        h, px, _meta = read_x3p(path)
    elif suffix == ".npy":
        h, px = np.load(path), None
    else:
        raise ValidationError(f"{path}: unknown reference format {suffix!r}; use a height .tif, .x3p or .npy")
    px = pixel_size_mm if pixel_size_mm is not None else px
    if px is None:
        raise ValidationError(f"{path}: the reference has no pixel size; pass it (--reference-pixel-size MM; in a "
                              "validate --study manifest, a reference_pixel_size_mm column)")
    h = np.asarray(h, dtype=np.float32)
    if h.ndim != 2:
        raise ValidationError(f"{path}: a reference must be a (H, W) height map, got shape {h.shape}")
    return h, float(px)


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
        raise FileNotFoundError(f"{path}: no such manifest")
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


def _corrected_height(name: str, path: Path, shape) -> np.ndarray:
    from ..io.native import read_height_tiff

    if path.is_dir():  # a `skinps correct` output folder
        path = path / "height_corrected.tif"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no corrected height {name!r} there")
    h, _px, _unit = read_height_tiff(path)
    if h.shape != tuple(shape):
        raise ValidationError(f"{path}: corrected height {name!r} is {h.shape}, the reconstruction is {tuple(shape)}")
    return h


def validate_folder(recon_dir, reference, *, reference_pixel_size_mm: float | None = None, channels=None,
                    corrected: dict | None = None, include_ps: bool = True, markers=None, subject_id: str = "",
                    group: str = "", progress=None, **register_options) -> SubjectValidation:
    """Validate one reconstruction folder against one reference file.

    Parameters
    ----------
    recon_dir : path-like
        A reconstruction output folder (:func:`napari_skinps.io.results.read_reconstruction`).
    reference : path-like
        Reference height file (:func:`read_reference`).
    reference_pixel_size_mm : float, optional
        Supplies or overrides the reference's pixel size, mm.
    channels : sequence of str, optional
        PS channels to compare (default: all in the folder).
    corrected : dict of str to path-like, optional
        ``{method: height TIFF or a ``skinps correct`` output folder}`` corrected heights on our grid (compared
        as channel ``"corrected"``).
    include_ps : bool
        Compare the PS channel heights (method ``"ps"``).
    markers : path-like or (ref, ours) pair, optional
        A marker CSV (:func:`read_markers`) or the arrays; selects the marker coarse registration.
    subject_id, group : str
        Row labels (default subject: the folder's metadata subject ID, else its name).
    **register_options
        Passed to :func:`~napari_skinps.validation.registration.register`.
    """
    from ..io.results import read_reconstruction

    rec = read_reconstruction(recon_dir, channels=channels)
    if rec.pixel_size_mm is None:
        raise ValidationError(f"{recon_dir}: the reconstruction has no pixel size; validation works in mm")
    ref, rps = read_reference(reference, pixel_size_mm=reference_pixel_size_mm)
    heights = {"ps": dict(rec.heights)} if include_ps else {}
    for name, path in (corrected or {}).items():
        heights[name] = {CORRECTED_CHANNEL: _corrected_height(name, Path(path), rec.shape)}
    if not heights:
        raise ValidationError("nothing to validate: include the PS heights or pass corrected heights")
    if markers is not None and not isinstance(markers, tuple):
        markers = read_markers(markers)
    register_on = ("ps", "red") if include_ps and "red" in rec.heights else None
    return validate_against_reference(
        heights, ref, pixel_size_mm=rec.pixel_size_mm, reference_pixel_size_mm=rps, register_on=register_on,
        subject_id=subject_id or rec.metadata.subject_id or Path(recon_dir).name, group=group, progress=progress,
        markers=markers, **register_options)


def run_study(manifest, *, channels=None, progress=None, **register_options):
    """Validate every subject of a manifest: ``(ValidationTable, [SubjectValidation, ...])``.

    A subject whose registration does not converge raises (its ID in the message): no table is built on it.
    """
    from .registration import RegistrationError

    entries = read_manifest(manifest)
    results = []
    for i, e in enumerate(entries):
        if progress is not None:
            progress(f"subject {e.subject_id} ({i + 1}/{len(entries)})", i / len(entries))
        try:
            results.append(validate_folder(
                e.recon_dir, e.reference, reference_pixel_size_mm=e.reference_pixel_size_mm, channels=channels,
                corrected=e.corrected, markers=e.markers, subject_id=e.subject_id, group=e.group,
                **register_options))
        except (RegistrationError, ValidationError) as exc:
            raise type(exc)(f"subject {e.subject_id}: {exc}") from None
    return ValidationTable(tuple(r for res in results for r in res.rows())), results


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
