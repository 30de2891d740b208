"""The study manifest: one CSV row per acquisition, validated up front with every problem listed at once.

Columns
-------
``subject_id``   pseudonymous code (the acquisitions' rule, :data:`napari_skinps.acquisition.SUBJECT_ID_RULE`)
``visit``        visit name (``V0``, ``week4``, ``0``); visits are ordered naturally (``V2`` < ``V10``)
``zone``         body zone (``forehead``, ``left_cheek``); visit and zone name folders, so they follow the same rule
``acquisition``  the acquisition (``.skinps.tif``, DiLiGenT / image folder, UW list), relative to the manifest's folder
``group``        optional: treatment group (statistics are per group)
``baseline``     optional: ``yes`` on the baseline row of each subject × zone (default: its first visit)
any other        kept as covariates (age, skin type, ...) in every output table

Problems (all of them, each naming its line and column): a missing column, an empty required field, a name instead
of a pseudonymous ID, a covariate column of personal data or free text (``name``, ``notes``, ``comment``,
``email``, ``date_of_birth``, ...: covariates go into every output), a zone or visit that cannot name a folder, a
missing acquisition, two rows of one subject × zone × visit, pixel sizes that differ between acquisitions without a
calibration attached (read from the headers only, never the pixels), a missing or doubled baseline. A header that
cannot be read is not a manifest problem: that acquisition fails alone when the study runs (``failures.csv``).

Public objects
--------------
read_manifest    path -> :class:`Manifest`, or :class:`~.errors.ManifestError` with every problem
check_manifest   path -> the list of :class:`ManifestProblem` (empty when the manifest is valid)
Manifest         rows, covariate names, baselines per subject × zone, the (baseline, follow-up) pairs
ManifestRow      one acquisition: its line, keys, resolved path, group, covariates, baseline flag, header facts
ManifestProblem  line, column, message
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputNotFoundError
from .errors import ManifestError

__all__ = ["BASELINE_NO", "BASELINE_YES", "OPTIONAL_COLUMNS", "REQUIRED_COLUMNS", "Manifest", "ManifestProblem",
           "ManifestRow", "check_manifest", "read_manifest", "visit_order"]

REQUIRED_COLUMNS = ("subject_id", "visit", "zone", "acquisition")
OPTIONAL_COLUMNS = ("group", "baseline")
BASELINE_YES = ("yes", "y", "true", "1", "x", "baseline")
BASELINE_NO = ("", "no", "n", "false", "0")
#: relative difference of two pixel sizes taken as the same (a header's float printed and read back)
_PIXEL_RTOL = 1e-6


@dataclass(frozen=True)
class ManifestProblem:
    """One problem: the manifest line (1 = the header) and column it is in (None: the whole manifest)."""

    line: int | None
    column: str | None
    message: str

    def __str__(self) -> str:
        where = ", ".join(p for p in (f"line {self.line}" if self.line else "",
                                      f"column {self.column}" if self.column else "") if p)
        return f"{where}: {self.message}" if where else self.message


@dataclass(frozen=True)
class ManifestRow:
    """One acquisition of the study.

    Attributes
    ----------
    line : int
        Its line in the manifest (the header is line 1).
    subject_id, visit, zone, group : str
    acquisition : Path
        Resolved (relative paths are relative to the manifest's folder); only ever used to read.
    acquisition_name : str
        As the manifest writes it (outputs carry only its file name, :mod:`napari_skinps.io.privacy`).
    covariates : dict
        The other columns, as text.
    baseline : bool
        Whether this row is its subject × zone's baseline.
    pixel_size_mm : float or None
        From the header (None: none stored, or the header was unreadable).
    calibration : str
        The calibration the header names ("" for none).
    header_problem : str or None
        Why the header could not be read (the acquisition will fail alone).
    """

    line: int
    subject_id: str
    visit: str
    zone: str
    acquisition: Path
    acquisition_name: str
    group: str = ""
    covariates: dict = field(default_factory=dict)
    baseline: bool = False
    pixel_size_mm: float | None = None
    calibration: str = ""
    header_problem: str | None = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.subject_id, self.zone, self.visit)

    @property
    def folder(self) -> Path:
        """``<subject>/<zone>/<visit>``: where its outputs go under ``acquisitions/`` (and its pair's under ``pairs/``)."""
        return Path(self.subject_id, self.zone, self.visit)

    def keys(self) -> dict:
        """Its identifying columns and covariates, as the output tables carry them."""
        return {"subject_id": self.subject_id, "group": self.group, "zone": self.zone, "visit": self.visit,
                "baseline": self.baseline, **self.covariates}


@dataclass(frozen=True)
class Manifest:
    """A validated manifest: ``rows`` in manifest order, the covariate column names."""

    path: Path
    rows: tuple[ManifestRow, ...]
    covariates: tuple[str, ...] = ()

    def baselines(self) -> dict[tuple[str, str], ManifestRow]:
        """``{(subject, zone): baseline row}``."""
        return {(r.subject_id, r.zone): r for r in self.rows if r.baseline}

    def pairs(self) -> list[tuple[ManifestRow, ManifestRow]]:
        """``(baseline, follow-up)`` for every later visit of each subject × zone, in visit order."""
        base = self.baselines()
        rows = sorted((r for r in self.rows if not r.baseline), key=lambda r: (r.subject_id, r.zone,
                                                                                visit_order(r.visit)))
        return [(base[(r.subject_id, r.zone)], r) for r in rows if (r.subject_id, r.zone) in base]


def visit_order(visit: str):
    """Natural sort key of a visit name: digits compare as numbers (``V2`` < ``V10``, ``week4`` < ``week12``)."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.findall(r"\d+|\D+", visit)]


def _folder_name_problem(value: str, column: str) -> str | None:
    from ..acquisition import _SUBJECT_ID  # the one rule of codes (subject IDs, folder names)

    if not _SUBJECT_ID.fullmatch(value):
        return (f"{column} {value!r} cannot name an output folder: use letters, digits, '_', '.' and '-', starting "
                f"with a letter or digit, at most 32 characters (e.g. {'left_cheek' if column == 'zone' else 'V1'})")
    return None


def _subject_problem(value: str) -> str | None:
    from ..acquisition import _subject_id_problem  # AcquisitionMetadata's rule: pseudonymous codes, never names

    return _subject_id_problem(value)


#: covariate column names that hold personal data or free text (copied into every table and the report: refused)
_PERSONAL = re.compile(r"((first|last|full|patient|subject)_?)?names?|surname|patient|initials|free_?text|e_?mail|"
                       r"phone|address|birth_?date|date_of_birth|dob|(\w+_)?(notes?|comments?|remarks?)")


def _personal_column_problem(column: str) -> str | None:
    if _PERSONAL.fullmatch(re.sub(r"[^a-z0-9]+", "_", column.strip().lower()).strip("_")):
        return (f"covariate column {column!r} looks like personal data or free text; covariates are copied into "
                "every output table and the report, which carry pseudonymous codes only: remove the column (keep "
                "coded covariates such as age, sex, skin_type)")
    return None


def _header_facts(path: Path) -> tuple[float | None, str, str | None]:
    """``(pixel size, calibration named, problem)`` from the acquisition's header only (no pixel is read)."""
    from ..io.importers import describe_acquisition

    try:
        d = describe_acquisition(path)
    except InputNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 (a damaged file: that acquisition fails alone at run time)
        return None, "", str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return d["pixel_size_mm"], d["metadata"].calibration, None


def _read_rows(path: Path, problems: list) -> tuple[list[dict], list[str]]:
    """``([{"line", **columns}], header)``; a missing required column is a problem (the rows are still read)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ManifestError(path, [ManifestProblem(None, None, f"not UTF-8 text ({exc.reason} at byte "
                                                               f"{exc.start})")]) from None
    reader = csv.reader(text.splitlines())
    header = [h.strip() for h in next(reader, [])]
    for col in REQUIRED_COLUMNS:
        if col not in header:
            problems.append(ManifestProblem(1, col, f"required column {col!r} is missing (the header has "
                                                    f"{', '.join(header) or 'nothing'})"))
    for col in header:
        why = col not in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) and _personal_column_problem(col)
        if why:
            problems.append(ManifestProblem(1, col, why))
    dup = sorted({h for h in header if header.count(h) > 1})
    for col in dup:
        problems.append(ManifestProblem(1, col, f"column {col!r} appears twice"))
    rows = []
    for values in reader:
        if not any(v.strip() for v in values):
            continue
        line = reader.line_num
        if len(values) != len(header):
            problems.append(ManifestProblem(line, None, f"{len(values)} fields; the header has {len(header)}"))
        rows.append({"line": line, **{h: (values[i].strip() if i < len(values) else "")
                                      for i, h in enumerate(header)}})
    if not rows:
        problems.append(ManifestProblem(None, None, "no acquisition rows"))
    return rows, header


def _check_row(d: dict, base: Path, problems: list) -> ManifestRow | None:
    """The row's own problems (every column it has); the row, or None when it cannot be used."""
    line = d["line"]
    bad = any(col not in d for col in REQUIRED_COLUMNS)  # reported once, on the header
    for col in REQUIRED_COLUMNS:
        if col in d and not d[col]:
            problems.append(ManifestProblem(line, col, f"{col} is empty"))
            bad = True
    for col, why in (("subject_id", d.get("subject_id") and _subject_problem(d["subject_id"])),
                     ("zone", d.get("zone") and _folder_name_problem(d["zone"], "zone")),
                     ("visit", d.get("visit") and _folder_name_problem(d["visit"], "visit"))):
        if why:
            problems.append(ManifestProblem(line, col, why))
            bad = True
    flag = d.get("baseline", "").lower()
    if flag not in BASELINE_YES + BASELINE_NO:
        problems.append(ManifestProblem(line, "baseline", f"{d['baseline']!r} is not yes/no (mark the baseline "
                                                          f"row with {BASELINE_YES[0]!r}, leave the others empty)"))
    px = calibration = header_problem = None
    acq = Path(d["acquisition"]) if d.get("acquisition") else None
    if acq is not None:
        acq = acq if acq.is_absolute() else base / acq
        if not acq.exists():
            problems.append(ManifestProblem(line, "acquisition", f"{d['acquisition']}: no such file or folder "
                                                                 f"(relative to {base.name or base}/)"))
            bad = True
        else:
            px, calibration, header_problem = _header_facts(acq)
    if bad:
        return None
    covariates = {k: v for k, v in d.items() if k not in ("line", *REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)}
    return ManifestRow(line=line, subject_id=d["subject_id"], visit=d["visit"], zone=d["zone"],
                       acquisition=acq.resolve(), acquisition_name=d["acquisition"], group=d.get("group", ""),
                       covariates=covariates, baseline=flag in BASELINE_YES, pixel_size_mm=px,
                       calibration=calibration or "", header_problem=header_problem)


def _check_duplicates(raw: list[dict], problems: list) -> None:
    """Two rows of one subject × zone × visit (whatever else is wrong with them)."""
    first: dict = {}
    for d in raw:
        key = tuple(d.get(c, "") for c in ("subject_id", "zone", "visit"))
        if not all(key):
            continue
        if key in first:
            problems.append(ManifestProblem(d["line"], "visit", f"subject {key[0]} × zone {key[1]} × visit "
                                                                f"{key[2]} is already on line {first[key]}"))
        else:
            first[key] = d["line"]


def _check_pixel_sizes(rows: list[ManifestRow], problems: list) -> None:
    """Without a calibration (which sets the pixel size), every acquisition needs the same stored pixel size."""
    plain = [r for r in rows if not r.calibration and r.header_problem is None]
    for r in plain:
        if r.pixel_size_mm is None:
            problems.append(ManifestProblem(r.line, "acquisition", f"{r.acquisition_name}: no pixel size stored "
                                                                   "and no calibration attached (roughness is in mm)"))
    sizes = [r.pixel_size_mm for r in plain if r.pixel_size_mm is not None]
    if not sizes:
        return
    common = max(set(sizes), key=sizes.count)  # the majority is taken as right; the others are named
    for r in plain:
        if r.pixel_size_mm is not None and abs(r.pixel_size_mm - common) > _PIXEL_RTOL * common:
            problems.append(ManifestProblem(r.line, "acquisition", f"{r.acquisition_name}: pixel size "
                                                                   f"{r.pixel_size_mm:g} mm differs from the "
                                                                   f"{common:g} mm of the others and no "
                                                                   "calibration is attached (skinps calibrate "
                                                                   "attach)"))


def _set_baselines(rows: list[ManifestRow], marked: bool, problems: list) -> list[ManifestRow]:
    """Each subject × zone's baseline: the marked row (with a ``baseline`` column), else its first visit."""
    from dataclasses import replace

    groups: dict[tuple, list[ManifestRow]] = {}
    for r in rows:
        groups.setdefault((r.subject_id, r.zone), []).append(r)
    chosen = set()
    for (subject, zone), members in groups.items():
        flagged = [r for r in members if r.baseline]
        lines = ", ".join(str(r.line) for r in members)
        if marked and not flagged:
            problems.append(ManifestProblem(members[0].line, "baseline", f"subject {subject} × zone {zone} (lines "
                                                                         f"{lines}) has no baseline row marked"))
        elif len(flagged) > 1:
            problems.append(ManifestProblem(flagged[1].line, "baseline", f"subject {subject} × zone {zone} has "
                                                                         f"{len(flagged)} baselines (lines "
                                                                         f"{', '.join(str(r.line) for r in flagged)})"))
        elif not marked:
            flagged = [min(members, key=lambda r: visit_order(r.visit))]
        chosen.update(r.line for r in flagged[:1])
    return [replace(r, baseline=r.line in chosen) for r in rows]


def check_manifest(path: str | os.PathLike) -> tuple[Manifest | None, list[ManifestProblem]]:
    """``(manifest or None, problems)``: every problem of the manifest at ``path`` (module docstring).

    Raises
    ------
    InputNotFoundError
        No manifest at ``path``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such manifest")
    problems: list[ManifestProblem] = []
    raw, header = _read_rows(path, problems)
    base = path.resolve().parent
    rows = [r for r in (_check_row(d, base, problems) for d in raw) if r is not None]
    _check_duplicates(raw, problems)
    _check_pixel_sizes(rows, problems)
    rows = _set_baselines(rows, "baseline" in header, problems)
    problems.sort(key=lambda p: (p.line or 0))
    covariates = tuple(h for h in header if h not in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS))
    return (None if problems else Manifest(path=path, rows=tuple(rows), covariates=covariates)), problems


def read_manifest(path: str | os.PathLike) -> Manifest:
    """The validated manifest at ``path``.

    Raises
    ------
    InputNotFoundError
        No manifest at ``path``.
    ManifestError
        Any problem; ``.problems`` lists every one (module docstring).
    """
    manifest, problems = check_manifest(path)
    if problems:
        raise ManifestError(path, problems)
    return manifest
