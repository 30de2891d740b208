"""The study's tidy tables and records: measurements (CSV + Parquet), failures, study.json, software versions.

``measurements.csv`` / ``measurements.parquet``: one row per acquisition × ROI × channel × parameter, read back
from every finished acquisition's ``measurement/<channel>.csv`` (so a resumed run tabulates what it skipped):

``subject_id, group, zone, visit, baseline`` (bool), the manifest's covariates, ``acquisition`` (its file name),
``channel`` (``corrected`` or the reconstruction channel; ``pigmentation`` for that stage's rows), ``roi``,
``family`` (the parameter's family: height, spatial, ..., wrinkles), ``parameter``, ``value``, ``unit``
(the report's display units: heights µm, areas mm², ...).

``failures.csv``: ``kind`` (acquisition / pair), ``subject_id, zone, visit, acquisition, reason`` (one line).
``study.json``: schema, status, the settings (every field, paths as file names), software versions, the
manifest's path relative to the study folder (:func:`manifest_reference`), the copy ``manifest.csv``
(acquisitions by file name) and the counts. No output of the study holds an absolute path or a name (:mod:`napari_skinps.io.privacy`: IDs and file names only).

Public objects
--------------
software_versions    napari-skinps, python, numpy, scipy, scikit-image, dask, distributed, pandas, pyarrow, ...
measurements_table   the tidy table of the finished acquisitions (pandas DataFrame)
failures_table       the failed acquisitions and pairs (DataFrame)
write_tables         every table, then the statistics and the report; returns ``{name: path}``
tables_state         what the tables are made of (a resumed run without changes rewrites none: tables_current)
write_rows_csv       rows of dicts -> CSV, atomically
write_study_json     study.json (and the manifest copy)
manifest_reference   the manifest's path as study.json records it (relative to the study folder)
read_study_json      study.json of a folder, or None
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

__all__ = ["FAILURE_COLUMNS", "failures_table", "manifest_reference", "measurements_table", "read_study_json",
           "software_versions", "tables_current", "tables_state", "write_rows_csv", "write_study_json", "write_tables"]

STUDY_SCHEMA = "napari-skinps/study/1"
FAILURE_COLUMNS = ("kind", "subject_id", "zone", "visit", "acquisition", "reason")
_KEYS = ("subject_id", "group", "zone", "visit", "baseline")


def software_versions() -> dict:
    """The versions every study output records (the reconstruction report's, plus the study's own stack)."""
    import importlib.metadata as md

    from ..reconstruction.pipeline import _versions

    out = _versions()
    for pkg in ("dask", "distributed", "pandas", "pyarrow"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def _atomic_text(path: Path, text: str) -> Path:
    from ..io.native import atomic_write

    with atomic_write(path, overwrite=True) as tmp:  # a rerun replaces the study's tables
        Path(tmp).write_text(text, encoding="utf-8")
    return path


def write_rows_csv(path, rows, columns) -> Path:
    """Rows (dicts) as CSV with ``columns`` (floats in full precision, NaN empty), atomically."""
    import math

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else repr(v) if isinstance(v, float)
                        else v) for k, v in r.items()})
    return _atomic_text(Path(path), buf.getvalue())


def measurements_table(out_dir, manifest, outcomes):
    """One row per finished acquisition × ROI × channel × parameter (module docstring)."""
    import pandas as pd

    from .run import ACQUISITIONS

    frames = []
    for o in outcomes:
        if not o.ok:
            continue
        folder = Path(out_dir) / ACQUISITIONS / o.row.folder / "measurement"
        for csv_path in sorted(folder.glob("*.csv")):
            if csv_path.name.endswith("_wrinkles.csv"):
                continue
            df = pd.read_csv(csv_path, dtype={"roi": str, "group": str, "parameter": str, "unit": str})
            df = df.rename(columns={"group": "family"})
            keys = {**o.row.keys(), "acquisition": Path(o.row.acquisition_name).name, "channel": csv_path.stem}
            for i, (k, v) in enumerate(keys.items()):
                df.insert(i, k, v)
            frames.append(df)
    columns = [*_KEYS, *manifest.covariates, "acquisition", "channel", "roi", "family", "parameter", "value", "unit"]
    if not frames:
        return pd.DataFrame(columns=columns)
    return pd.concat(frames, ignore_index=True)[columns]


def failures_table(outcomes, pair_failures):
    """The failed acquisitions and the pairs not compared or failed (``kind`` says which)."""
    import pandas as pd

    rows = [{"kind": "acquisition", **_where(o.row), "reason": o.reason} for o in outcomes if o.status == "failed"]
    rows += [{"kind": "pair", **_where(f["row"]), "reason": f["reason"]} for f in pair_failures]
    return pd.DataFrame(rows, columns=list(FAILURE_COLUMNS))


def _where(row) -> dict:
    return {"subject_id": row.subject_id, "zone": row.zone, "visit": row.visit,
            "acquisition": Path(row.acquisition_name).name}


def _write_frame(df, path: Path, parquet: bool = False) -> Path:
    from ..io.native import atomic_write

    with atomic_write(path, overwrite=True) as tmp:
        if parquet:
            df.to_parquet(tmp, engine="pyarrow", index=False)
        else:
            df.to_csv(tmp, index=False, lineterminator="\n")
    return path


def _settings_record(settings) -> dict:
    """The settings as study.json and the report show them: every field, paths reduced to file names."""
    from ..io.privacy import export_path
    from .settings import settings_to_dict

    d = settings_to_dict(settings)
    d["roi_template"] = export_path(d.get("roi_template"))
    d["correction"]["weight_from"] = export_path(d["correction"].get("weight_from"))
    return d


def write_tables(out_dir, manifest, outcomes, pairs, pair_failures, settings) -> dict:
    """measurements.csv/.parquet, failures.csv, changes.csv, statistics.csv and report.html; ``{name: path}``."""
    import pandas as pd

    out_dir = Path(out_dir)
    written = {}
    meas = measurements_table(out_dir, manifest, outcomes)
    written["measurements.csv"] = _write_frame(meas, out_dir / "measurements.csv")
    written["measurements.parquet"] = _write_frame(meas, out_dir / "measurements.parquet", parquet=True)
    failures = failures_table(outcomes, pair_failures)
    written["failures.csv"] = _write_frame(failures, out_dir / "failures.csv")
    from .statistics import changes_table, statistics_table

    changes = changes_table(pairs) if pairs else pd.DataFrame()
    stats = statistics_table(changes) if len(changes) else pd.DataFrame()
    written["changes.csv"] = _write_frame(changes, out_dir / "changes.csv")
    written["statistics.csv"] = _write_frame(stats, out_dir / "statistics.csv")
    from .report import write_report
    from .run import PAIRS

    images = {f"{p.followup} vs {p.baseline}": out_dir / PAIRS / k["subject_id"] / k["zone"] / k["visit"] /
              "difference.png" for k, p in pairs}
    written["report.html"] = write_report(out_dir / "report.html", settings=_settings_record(settings),
                                          versions=software_versions(), measurements=meas, changes=changes,
                                          statistics=stats, failures=failures, pair_images=images)
    return written


def _manifest_copy(manifest) -> str:
    """The manifest as the study ran it: acquisitions by file name (no paths), baselines resolved."""
    cols = ["subject_id", "visit", "zone", "acquisition", "group", "baseline", *manifest.covariates]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in manifest.rows:
        w.writerow({**r.keys(), "acquisition": Path(r.acquisition_name).name, "baseline": "yes" if r.baseline else ""})
    return buf.getvalue()


_TABLES = ("measurements.csv", "measurements.parquet", "failures.csv", "changes.csv", "statistics.csv", "report.html")


def tables_state(out_dir, manifest, outcomes, pair_failures, settings) -> str:
    """sha256 of what the tables are made of: the manifest as run, the settings, each acquisition's key (or its
    failure) and the pairs' failures; a resumed run with the same state and the tables in place rewrites none."""
    import hashlib

    from .cache import read_done, settings_hash
    from .run import ACQUISITIONS

    parts = [_manifest_copy(manifest), settings_hash(settings)]
    for o in outcomes:
        key = (read_done(Path(out_dir) / ACQUISITIONS / o.row.folder) or {}).get("key") if o.ok else o.reason
        parts.append(f"{o.row.folder.as_posix()}:{o.ok}:{key}")  # done now or skipped: the same outputs
    parts += [f"{f['row'].folder.as_posix()}:{f['reason']}" for f in pair_failures]
    return hashlib.sha256("\n".join(parts).encode("utf-8", "surrogateescape")).hexdigest()


def tables_current(out_dir, state: str, recorded: str | None) -> bool:
    """Whether the tables in place were written from ``state`` (``recorded``: the state study.json held)."""
    return recorded == state and all((Path(out_dir) / n).is_file() for n in _TABLES)


def write_study_json(out_dir, manifest, settings, *, status: str, outcomes=(), tables_state: str = "") -> Path:
    """study.json (module docstring) and the manifest copy ``manifest.csv``; replaced on every run."""
    from ..io.jsonio import json_text

    out_dir = Path(out_dir)
    _atomic_text(out_dir / "manifest.csv", _manifest_copy(manifest))
    counts = {s: sum(o.status == s for o in outcomes) for s in ("done", "skipped", "failed")}
    record = {"schema": STUDY_SCHEMA, "status": status, "manifest": manifest_reference(manifest.path, out_dir),
              "manifest_copy": "manifest.csv", "acquisitions": len(manifest.rows), "counts": counts,
              "covariates": list(manifest.covariates), "settings": _settings_record(settings),
              "software": software_versions(), "tables_state": tables_state}
    return _atomic_text(out_dir / "study.json", json_text(record))


def manifest_reference(manifest_path, out_dir) -> str:
    """The manifest as study.json records it: its path relative to the study folder (POSIX separators), so that
    the study opens from its folder alone (:func:`~.browse.open_study`) and moves with its data.

    Never absolute (:mod:`napari_skinps.io.privacy`): the relative path holds only the folders below the two
    paths' common ancestor; when they have none but the root (or another drive) only the file name is recorded.
    """
    m, out = Path(manifest_path).resolve(), Path(out_dir).resolve()
    try:
        common = Path(os.path.commonpath([m, out]))
    except ValueError:  # different drives
        return m.name
    if common == Path(common.anchor):
        return m.name
    return Path(os.path.relpath(m, out)).as_posix()


def read_study_json(out_dir) -> dict | None:
    """The study.json of ``out_dir`` (None: absent, unreadable or not a study's)."""
    try:
        d = json.loads((Path(out_dir) / "study.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("schema") == STUDY_SCHEMA else None
