"""Tables of Torrance–Sparrow skin specular lobes by skin type (Qt-free): rows with their source, CSV in and out,
and the mean and SD of many fits per skin type.

Used through :mod:`napari_skinps.polarisation.skin_specular` (which re-exports these names and holds the built-in table and
the fit): ``skinps specular-table`` builds a table from fitted subjects, ``skinps polarisation --specular-table``
uses one.

Public objects
--------------
TABLE_COLUMNS             the CSV columns, in order
MANIFEST_COLUMNS          the columns of a fit manifest
SpecularTableRow          one skin type: ρs, m, η, SDs, number of fits, source
SpecularTable             rows by skin type; ``params(skin_type)``, CSV and Markdown text
read_specular_table       read and validate a table CSV (errors name the file and line)
write_specular_table      write one atomically (never over an existing file unless asked)
specular_table_from_fits  mean and SD of ρs and m per skin type
read_fit_manifest         the fitted lobes listed by a manifest of ``skinps polarisation`` outputs
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError
from ..reflectance import SKIN_REFRACTIVE_INDEX, TorranceSparrowParams
from .separation import PolarisationError

__all__ = ["MANIFEST_COLUMNS", "TABLE_COLUMNS", "SpecularTable", "SpecularTableRow", "read_fit_manifest",
           "read_specular_table", "specular_table_from_fits", "write_specular_table"]

#: Columns of a specular table CSV, in order.
TABLE_COLUMNS = ("skin_type", "rho_s", "m", "eta", "rho_s_sd", "m_sd", "n", "source")


@dataclass(frozen=True)
class SpecularTableRow:
    """Torrance–Sparrow lobe of one skin type.

    Parameters
    ----------
    skin_type : str
        Free label (e.g. a Fitzpatrick type ``"III"`` or ``"asian"``); matched case-insensitively.
    rho_s, m, eta : float
        ρs ≥ 0 (images' units, see the module docstring), Beckmann RMS slope m in (0, 2], refractive index η > 1.
    rho_s_sd, m_sd : float
        Standard deviations over the fits (NaN for a single value).
    n : int
        Number of fits averaged (0 for a stated default).
    source : str
        Where the values come from (required, never empty).
    """

    skin_type: str
    rho_s: float
    m: float
    eta: float = SKIN_REFRACTIVE_INDEX
    rho_s_sd: float = math.nan
    m_sd: float = math.nan
    n: int = 0
    source: str = ""

    def __post_init__(self):
        if not str(self.skin_type).strip():
            raise PolarisationError("a specular table row needs a skin_type")
        if not (math.isfinite(self.rho_s) and self.rho_s >= 0 and 0 < self.m <= 2 and math.isfinite(self.eta)
                and 1 < self.eta < 4):
            raise PolarisationError(f"skin type {self.skin_type!r}: need finite rho_s >= 0, 0 < m <= 2, 1 < eta < 4; "
                                    f"got rho_s {self.rho_s}, m {self.m}, eta {self.eta}")
        for name in ("rho_s_sd", "m_sd"):
            v = getattr(self, name)
            if not (math.isnan(v) or (math.isfinite(v) and v >= 0)):
                raise PolarisationError(f"skin type {self.skin_type!r}: {name} must be >= 0 or empty, got {v}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 0:
            raise PolarisationError(f"skin type {self.skin_type!r}: n must be a count >= 0, got {self.n!r}")
        if not str(self.source).strip():
            raise PolarisationError(f"skin type {self.skin_type!r}: every row needs its source")


@dataclass(frozen=True)
class SpecularTable:
    """Specular lobes by skin type (:class:`SpecularTableRow`, one per type)."""

    rows: tuple

    def __post_init__(self):
        if not self.rows:
            raise PolarisationError("a specular table needs at least one row")
        names = [r.skin_type.lower() for r in self.rows]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise PolarisationError(f"skin types must be unique in a specular table; repeated: {', '.join(dup)}")

    @property
    def skin_types(self) -> tuple:
        return tuple(r.skin_type for r in self.rows)

    def row(self, skin_type: str) -> SpecularTableRow:
        for r in self.rows:
            if r.skin_type.lower() == str(skin_type).lower():
                return r
        raise PolarisationError(f"no specular parameters for skin type {skin_type!r} in this table; it has: "
                                f"{', '.join(self.skin_types)}")

    def params(self, skin_type: str, *, fresnel: str = "exact") -> TorranceSparrowParams:
        r = self.row(skin_type)
        return TorranceSparrowParams(rho_s=r.rho_s, m=r.m, eta=r.eta, fresnel=fresnel)

    def to_csv_text(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TABLE_COLUMNS)
        for r in self.rows:
            w.writerow([r.skin_type, f"{r.rho_s:.6g}", f"{r.m:.6g}", f"{r.eta:.6g}", _num(r.rho_s_sd),
                        _num(r.m_sd), r.n, r.source])
        return buf.getvalue()

    def to_markdown(self) -> str:
        lines = ["| skin type | ρs | SD | m | SD | η | n | source |", "|---|---:|---:|---:|---:|---:|---:|---|"]
        lines += [f"| {r.skin_type} | {r.rho_s:.4f} | {_num(r.rho_s_sd, 4)} | {r.m:.4f} | {_num(r.m_sd, 4)} | "
                  f"{r.eta:.3f} | {r.n} | {r.source} |" for r in self.rows]
        return "\n".join(lines) + "\n"


def _csv_rows(path: Path, columns, what: str):
    """``(line, row)`` of a CSV that must exist and have ``columns``; values stripped, a short row's missing ones
    empty (errors name the file and, for text that is not UTF-8, the line)."""
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such {what}")
    i = 1
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # -sig: spreadsheets write a byte-order mark
            reader = csv.DictReader(f)
            missing = [c for c in columns if c not in (reader.fieldnames or [])]
            if missing:
                raise PolarisationError(f"{path}: a {what} needs the columns {', '.join(columns)}; missing "
                                        f"{', '.join(missing)}")
            for i, row in enumerate(reader, start=2):
                yield i, {k: (v or "").strip() for k, v in row.items() if k is not None}
    except UnicodeDecodeError:
        raise PolarisationError(f"{path}, after line {i}: not UTF-8 text (save the {what} as UTF-8 CSV)") from None


def _num(v: float, digits: int = 6) -> str:
    return "" if not math.isfinite(v) else f"{v:.{digits}g}"


def read_specular_table(path) -> SpecularTable:
    """Read a specular table CSV (columns :data:`TABLE_COLUMNS`; SDs may be empty).

    Raises
    ------
    InputNotFoundError
        No such file.
    PolarisationError
        Missing columns, a bad value or text that is not UTF-8; the message names the file and the row.
    """
    p = Path(path)
    rows = []
    for i, r in _csv_rows(p, TABLE_COLUMNS, "specular table"):
        try:
            rows.append(SpecularTableRow(
                r.get("skin_type", ""), float(r.get("rho_s", "")), float(r.get("m", "")), float(r.get("eta", "")),
                float(r["rho_s_sd"]) if r.get("rho_s_sd") else math.nan,
                float(r["m_sd"]) if r.get("m_sd") else math.nan, int(r.get("n") or 0), r.get("source", "")))
        except (TypeError, ValueError) as exc:
            raise PolarisationError(f"{p}, line {i}: {exc}") from None
    try:
        return SpecularTable(tuple(rows))
    except ValueError as exc:
        raise PolarisationError(f"{p}: {exc}") from None


def write_specular_table(table: SpecularTable, path, *, overwrite: bool = False) -> Path:
    """Write ``table`` as CSV, atomically; an existing file is kept unless ``overwrite``."""
    from ..io.native import atomic_write

    with atomic_write(path, overwrite=overwrite) as tmp:
        Path(tmp).write_text(table.to_csv_text(), encoding="utf-8")
    return Path(path)


def specular_table_from_fits(fits, skin_types, *, source: str | dict) -> SpecularTable:
    """Mean and SD of ρs and m per skin type.

    Parameters
    ----------
    fits : sequence of TorranceSparrowFit or TorranceSparrowParams
        One per acquisition (e.g. one subject's forehead); η must agree within a skin type.
    skin_types : sequence of str
        The skin type of each fit.
    source : str or dict of str to str
        Provenance written into every row (e.g. the study, the manifest, the date), or one per skin type; the
        number of fits is added.

    Raises
    ------
    PolarisationError
        Lengths differ, nothing given, or η differs within a type.
    """
    fits, skin_types = list(fits), [str(t).strip() for t in skin_types]
    if not fits or len(fits) != len(skin_types):
        raise PolarisationError(f"need one skin type per fit; got {len(fits)} fits and {len(skin_types)} skin types")
    params = [getattr(f, "params", f) for f in fits]  # TorranceSparrowFit or TorranceSparrowParams
    groups: dict = {}
    for t, prm in zip(skin_types, params):
        groups.setdefault(t, []).append(prm)
    rows = []
    for t, ps in groups.items():
        etas = {round(p.eta, 6) for p in ps}
        if len(etas) != 1:
            raise PolarisationError(f"skin type {t!r}: the fits use different refractive indices {sorted(etas)}")
        rho = np.array([p.rho_s for p in ps])
        m = np.array([p.m for p in ps])
        sd = (lambda a: float(a.std(ddof=1)) if a.size > 1 else math.nan)  # noqa: E731
        if isinstance(source, dict) and t not in source:
            raise PolarisationError(f"source names no provenance for skin type {t!r}")
        src = source[t] if isinstance(source, dict) else source
        rows.append(SpecularTableRow(t, float(rho.mean()), float(m.mean()), ps[0].eta, sd(rho), sd(m), len(ps),
                                     f"{src} ({len(ps)} fit{'s' if len(ps) != 1 else ''})"))
    return SpecularTable(tuple(rows))


#: Columns of a fit manifest (``skinps specular-table MANIFEST``).
MANIFEST_COLUMNS = ("subject_id", "skin_type", "polarisation_dir")


def read_fit_manifest(manifest, channel: str) -> tuple[list[TorranceSparrowParams], list[str], list[str]]:
    """The converged Torrance–Sparrow fits listed by a manifest, with their skin types and subject IDs.

    Parameters
    ----------
    manifest : path-like
        CSV with the columns :data:`MANIFEST_COLUMNS`, one acquisition per row; ``polarisation_dir`` (relative to
        the manifest's folder) is a ``skinps polarisation --shape-from-specular --fit-specular`` output whose
        ``report.json`` holds the fitted ρs, m and η per channel.
    channel : str
        The channel whose fits are read.

    Returns
    -------
    fits : list of TorranceSparrowParams
    skin_types, subject_ids : list of str
        One per row, in the manifest's order.

    Raises
    ------
    InputNotFoundError
        The manifest or a row's ``report.json`` does not exist.
    PolarisationError
        Missing columns or values, no (converged) fit of ``channel`` in a report, or no rows; the message names
        the manifest line and the report.
    """
    manifest = Path(manifest)
    fits, types, subjects = [], [], []
    for i, row in _csv_rows(manifest, MANIFEST_COLUMNS, "manifest"):
        if not all(row.get(c) for c in MANIFEST_COLUMNS):
            raise PolarisationError(f"{manifest}, line {i}: subject_id, skin_type and polarisation_dir must not be "
                                    "empty")
        # manifest.parent / an absolute path is that absolute path
        fits.append(_report_fit(manifest.parent / row["polarisation_dir"], channel, f"{manifest}, line {i}"))
        types.append(row["skin_type"])
        subjects.append(row["subject_id"])
    if not fits:
        raise PolarisationError(f"{manifest}: no rows")
    return fits, types, subjects


def _report_fit(folder: Path, channel: str, where: str) -> TorranceSparrowParams:
    """The converged ``channel`` fit recorded in a polarisation output's ``report.json``."""
    report = folder / "report.json"
    if not report.is_file():
        raise InputNotFoundError(f"{where}: {report} not found (a skinps polarisation output)")
    try:
        fit = json.loads(report.read_text(encoding="utf-8"))["shape_from_specular"]["channels"][channel]["fit"]
    except (KeyError, TypeError, ValueError):  # ValueError: not JSON, or not UTF-8
        raise PolarisationError(f"{where}: {report} holds no {channel} fit; run skinps polarisation "
                                "--shape-from-specular --fit-specular") from None
    if not isinstance(fit, dict):
        raise PolarisationError(f"{where}: {report} holds no {channel} fit record")
    if "eta" not in fit or "success" not in fit:
        raise PolarisationError(f"{where}: {report} was written before fits recorded η and convergence; run "
                                "skinps polarisation --fit-specular again")
    if not fit["success"]:
        raise PolarisationError(f"{where}: the {channel} fit in {report} did not converge; refit or leave the "
                                "row out")
    try:
        return TorranceSparrowParams(rho_s=float(fit["rho_s"]), m=float(fit["m"]), eta=float(fit["eta"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise PolarisationError(f"{where}: the {channel} fit in {report} has a bad value ({exc})") from None
