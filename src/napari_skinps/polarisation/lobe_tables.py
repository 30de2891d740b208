"""Tables of Torrance–Sparrow skin specular lobes by skin type (Qt-free): rows with their source, CSV in and out,
and the mean and SD of many fits per skin type.

Used through :mod:`napari_skinps.polarisation.skin_specular` (which re-exports these names and holds the built-in table and
the fit): ``skinps specular-table`` builds a table from fitted subjects, ``skinps polarisation --specular-table``
uses one.

Public objects
--------------
TABLE_COLUMNS             the CSV columns, in order
SpecularTableRow          one skin type: ρs, m, η, SDs, number of fits, source
SpecularTable             rows by skin type; ``params(skin_type)``, CSV and Markdown text
read_specular_table       read and validate a table CSV (errors name the file and line)
write_specular_table      write one atomically (never over an existing file unless asked)
specular_table_from_fits  mean and SD of ρs and m per skin type
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..reflectance import SKIN_REFRACTIVE_INDEX, TorranceSparrowParams
from .separation import PolarisationError

__all__ = ["TABLE_COLUMNS", "SpecularTable", "SpecularTableRow", "read_specular_table", "specular_table_from_fits",
           "write_specular_table"]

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


def _num(v: float, digits: int = 6) -> str:
    return "" if not math.isfinite(v) else f"{v:.{digits}g}"


def read_specular_table(path) -> SpecularTable:
    """Read a specular table CSV (columns :data:`TABLE_COLUMNS`; SDs may be empty).

    Raises
    ------
    PolarisationError
        Missing columns or a bad value; the message names the file and the row.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such specular table")
    with p.open(newline="", encoding="utf-8-sig") as f:  # -sig: spreadsheets write a byte-order mark
        reader = csv.DictReader(f)
        missing = [c for c in TABLE_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise PolarisationError(f"{p}: a specular table needs the columns {', '.join(TABLE_COLUMNS)}; missing "
                                    f"{', '.join(missing)}")
        rows = []
        for i, r in enumerate(reader, start=2):
            r = {k: (v or "").strip() for k, v in r.items() if k is not None}  # short rows: missing = empty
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
