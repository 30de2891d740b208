"""A finished (or interrupted) study folder as a table to browse, and one acquisition re-run (the Study dock's model).

:func:`open_study` reads what :func:`~.run.run_study` leaves in ``STUDY_DIR`` — ``study.json`` (the settings),
the manifest copy ``manifest.csv``, each acquisition's ``done.json``, ``failures.csv`` and ``pairs/`` — into one
:class:`StudyRow` per subject × zone × visit with its status:

``done``      finished with the study's settings, its acquisition unchanged;
``failed``    in ``failures.csv`` (the last run's one-line reason in ``reason``);
``pending``   in the manifest but never finished (an interrupted run, a row added since);
``changed``   finished, but its acquisition file changed since (content hash, checked only when the file is newer
              than its ``done.json``), or it was last run with other settings than the study's (a re-run with
              changed settings): ``skinps study run --resume`` would redo it.

The study folder holds no absolute path (:mod:`napari_skinps.io.privacy`), so where the acquisitions are comes
from the study's manifest: ``manifest=``, else the one study.json records by its path relative to the study
folder (:func:`~.tables.manifest_reference`). When neither is there the rows come from the manifest copy, and
the acquisition files can be neither opened, checked for changes nor re-run.

:func:`rerun_acquisition` re-runs one acquisition with (changed) settings through the study's own task,
:func:`~.run.process_acquisition` (its job built by the run's job builder: atomic, ``done.json`` last), then its
pair(s) through :func:`~.pairs.run_pairs` (cached by the two acquisitions' keys, so only a pair whose side
changed is compared again), and updates ``failures.csv`` for that row. The study's tables (``measurements.csv``,
``changes.csv``, ...) are left as the last full run wrote them.

Public objects
--------------
StudyRow           one subject × zone × visit: status, reason, the paths of its outputs, its ``done.json``
StudyView          the study: settings, ``study.json``, rows, the pairs of a row
RerunOutcome       what :func:`rerun_acquisition` did: status, reason, the new key, the pairs compared
open_study         STUDY_DIR (+ its manifest) -> :class:`StudyView`
rerun_acquisition  one row re-run with settings, then its pairs -> :class:`RerunOutcome`
STATUSES           ``("done", "failed", "pending", "changed")``
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SkinpsError
from .cache import DONE_NAME, FailureLedger, content_hash, read_done, settings_hash
from .errors import StudyError

__all__ = ["STATUSES", "RerunOutcome", "StudyRow", "StudyView", "open_study", "rerun_acquisition"]

STATUSES = ("done", "failed", "pending", "changed")


@dataclass(frozen=True)
class StudyRow:
    """One acquisition of a study (module docstring for ``status``).

    Attributes
    ----------
    subject_id, zone, visit, group : str
    baseline : bool
    status : str
        One of :data:`STATUSES`.
    reason : str
        Why it failed (the last run's one line) or what changed; "" when done or pending.
    acquisition_name : str
        The acquisition's file name (as the manifest copy records it).
    acquisition : Path or None
        The acquisition file (None without the study's manifest).
    folder : Path
        ``STUDY_DIR/acquisitions/<subject>/<zone>/<visit>`` (may not exist: pending).
    pair : Path or None
        ``STUDY_DIR/pairs/<subject>/<zone>/<visit>`` when that pair was written (follow-ups only).
    done : dict or None
        Its ``done.json``.
    manifest_row : ManifestRow or None
        Its row of the study's manifest (what a re-run needs).
    """

    subject_id: str
    zone: str
    visit: str
    group: str = ""
    baseline: bool = False
    status: str = "pending"
    reason: str = ""
    acquisition_name: str = ""
    acquisition: Path | None = None
    folder: Path = Path()
    pair: Path | None = None
    done: dict | None = None
    manifest_row: object = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.subject_id, self.zone, self.visit)

    @property
    def label(self) -> str:
        """``subject/zone/visit`` (layer names, messages)."""
        return "/".join(self.key)

    def _part(self, name: str) -> Path | None:
        p = self.folder / name
        return p if p.is_dir() else None

    @property
    def reconstruction(self) -> Path | None:
        return self._part("reconstruction")

    @property
    def correction(self) -> Path | None:
        return self._part("correction")

    @property
    def measurement(self) -> Path | None:
        return self._part("measurement")


@dataclass(frozen=True)
class StudyView:
    """A study folder read by :func:`open_study`."""

    study_dir: Path
    record: dict
    settings: object
    rows: tuple[StudyRow, ...]
    manifest: object = None
    pair_failures: dict = field(default_factory=dict)

    def row(self, key) -> StudyRow:
        """The row of ``(subject, zone, visit)`` (or of a row's key)."""
        key = key.key if isinstance(key, StudyRow) else tuple(key)
        for r in self.rows:
            if r.key == key:
                return r
        raise StudyError(f"{self.study_dir.name}: no acquisition {'/'.join(key)} in the study")

    def baseline_of(self, row: StudyRow) -> StudyRow | None:
        """The baseline row of ``row``'s subject × zone (None: none in the study)."""
        return next((r for r in self.rows if r.baseline and r.key[:2] == row.key[:2]), None)

    def pairs_of(self, row: StudyRow) -> list[tuple[StudyRow, StudyRow]]:
        """``(baseline, follow-up)`` rows ``row`` is part of: its own pair, or every pair of a baseline."""
        base = self.baseline_of(row)
        if base is None:
            return []
        follows = [r for r in self.rows if r.key[:2] == row.key[:2] and not r.baseline]
        return [(base, f) for f in follows if row.baseline or f.key == row.key]

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.rows)


@dataclass(frozen=True)
class RerunOutcome:
    """One re-run: ``status`` ``"done"`` / ``"failed"``, its reason, the ``done.json`` key now, seconds, and per
    pair ``(follow-up label, "done" | "failed", reason)``."""

    row: tuple
    status: str
    reason: str = ""
    key: str | None = None
    seconds: float = 0.0
    pairs: tuple = ()


def _read_csv(path: Path) -> list[dict]:
    try:
        with path.open(encoding="utf-8", newline="") as f:
            return list(csv.DictReader(f))
    except OSError:
        return []


def _failures(study_dir: Path) -> tuple[dict, dict]:
    """``({key: reason} of acquisitions, {key: reason} of pairs)`` from failures.csv."""
    acq, pair = {}, {}
    for r in _read_csv(study_dir / "failures.csv"):
        key = (r.get("subject_id", ""), r.get("zone", ""), r.get("visit", ""))
        (pair if r.get("kind") == "pair" else acq)[key] = r.get("reason", "")
    return acq, pair


def _newest_mtime(path: Path) -> float:
    if path.is_dir():
        return max((p.stat().st_mtime for p in path.rglob("*") if p.is_file()), default=0.0)
    return path.stat().st_mtime


def _changed(acq: Path | None, folder: Path, done: dict, digest: str | None) -> str:
    """What changed since the row's run ("" when nothing): its file (hashed only when newer than done.json)."""
    if acq is not None:
        if not acq.exists():
            return f"{acq.name}: the acquisition is gone"
        if _newest_mtime(acq) > (folder / DONE_NAME).stat().st_mtime and \
                content_hash(acq) != done.get("input_sha256"):
            return "the acquisition file changed since its run"
    if digest is not None and done.get("settings_sha256") != digest:
        return "run with other settings than the study's (a re-run)"
    return ""


def _study_settings(record: dict, base_dir: Path):
    from .settings import settings_from_dict

    d = {k: v for k, v in (record.get("settings") or {}).items()}
    try:
        return settings_from_dict(d, base_dir=base_dir)
    except SkinpsError as exc:
        raise StudyError(f"study.json: its settings cannot be read ({exc})") from None


def _recorded_manifest(study_dir: Path, record: dict):
    """The manifest study.json names (relative to the study folder), or None when it is not there any more or
    no longer valid (e.g. its acquisitions moved): the study then opens from its manifest copy."""
    from .manifest import read_manifest

    name = record.get("manifest")
    if not isinstance(name, str) or not name or Path(name).is_absolute():
        return None
    path = study_dir / name
    if not path.is_file() or path.resolve() == (study_dir / "manifest.csv").resolve():  # not the copy itself
        return None
    try:
        return read_manifest(path)
    except (OSError, SkinpsError):  # a ManifestError too
        return None


def open_study(study_dir, *, manifest=None, check_inputs: bool = True) -> StudyView:
    """Read a study folder (module docstring).

    Parameters
    ----------
    study_dir : path
        A folder :func:`~.run.run_study` wrote (with its ``study.json``).
    manifest : path or Manifest, optional
        The study's manifest: the acquisitions' locations (opening, change checks, re-runs). Its rows replace
        the manifest copy's. Default: the manifest study.json records (its path relative to the study folder)
        when it is still there and valid, else none.
    check_inputs : bool
        Check whether each finished acquisition's file changed since its run.

    Raises
    ------
    StudyError
        Not a study folder, unreadable settings; a bad manifest (:class:`~.errors.ManifestError`).
    """
    from .manifest import Manifest, read_manifest
    from .run import ACQUISITIONS, PAIRS
    from .tables import read_study_json

    study_dir = Path(study_dir).resolve()
    record = read_study_json(study_dir)
    if record is None:
        raise StudyError(f"{study_dir}: not a study folder (no napari-skinps study.json in it; "
                         "`skinps study run` makes one)")
    if manifest is None:
        manifest = _recorded_manifest(study_dir, record)
    elif not isinstance(manifest, Manifest):
        manifest = read_manifest(manifest)
    settings = _study_settings(record, manifest.path.resolve().parent if manifest is not None else study_dir)
    try:
        digest = settings_hash(settings)
    except (OSError, SkinpsError):  # a ROI template the study folder names but this machine does not have
        digest = None
    failed, pair_failed = _failures(study_dir)
    if manifest is not None:
        source = [(r.subject_id, r.zone, r.visit, r.group, r.baseline, r.acquisition_name, r.acquisition, r)
                  for r in manifest.rows]
    else:
        source = [(d["subject_id"], d["zone"], d["visit"], d.get("group", ""), bool(d.get("baseline")),
                   d.get("acquisition", ""), None, None) for d in _read_csv(study_dir / "manifest.csv")]
    rows = []
    for subject, zone, visit, group, is_base, name, acq, mrow in source:
        key = (subject, zone, visit)
        folder = study_dir / ACQUISITIONS / subject / zone / visit
        done = read_done(folder)
        if key in failed:
            status, reason = "failed", failed[key]
        elif done is None:
            status, reason = "pending", ""
        else:
            reason = _changed(acq if check_inputs else None, folder, done, digest)
            status = "changed" if reason else "done"
        pair = study_dir / PAIRS / subject / zone / visit
        rows.append(StudyRow(subject, zone, visit, group, is_base, status, reason, Path(name).name, acq, folder,
                             pair if pair.is_dir() else None, done, mrow))
    return StudyView(study_dir, record, settings, tuple(rows), manifest, pair_failed)


def _record_failures(study_dir: Path, kind: str, key: tuple, reason: str | None) -> None:
    """Replace ``key``'s ``kind`` row of failures.csv by ``reason`` (None: remove it)."""
    from .tables import FAILURE_COLUMNS, write_rows_csv

    path = study_dir / "failures.csv"
    rows = [r for r in _read_csv(path) if not (r.get("kind") == kind and
                                               (r.get("subject_id"), r.get("zone"), r.get("visit")) == key)]
    if reason is not None:
        return write_rows_csv(path, [*rows, {"kind": kind, **dict(zip(("subject_id", "zone", "visit"), key)),
                                             "reason": reason}], FAILURE_COLUMNS)
    if path.is_file():
        write_rows_csv(path, rows, FAILURE_COLUMNS)


def rerun_acquisition(study_dir, row, settings=None, *, manifest=None, progress=None) -> RerunOutcome:
    """Re-run one acquisition of a study with ``settings``, then its pairs (module docstring).

    Parameters
    ----------
    study_dir : path or StudyView
        The study folder, or a view of it from :func:`open_study` (with its manifest).
    row : StudyRow or (subject, zone, visit)
    settings : StudySettings, optional
        Default: the study's (``study.json``).
    manifest : path or Manifest, optional
        The study's manifest (needed unless ``study_dir`` is a view opened with it).
    progress : callable(message, fraction), optional

    Returns
    -------
    RerunOutcome
        A failing acquisition or pair is reported there, not raised (as in a study run).

    Raises
    ------
    StudyError
        The row is not in the study, or its acquisition is unknown (no manifest).
    """
    from .manifest import Manifest
    from .pairs import run_pairs
    from .run import acquisition_jobs, process_acquisition  # the run's own job builder: same key, target, ROIs

    view = study_dir if isinstance(study_dir, StudyView) else open_study(study_dir, manifest=manifest,
                                                                         check_inputs=False)
    row = view.row(row)
    if row.manifest_row is None:
        raise StudyError(f"{row.label}: where its acquisition is is unknown; open the study with its manifest")
    settings = view.settings if settings is None else settings
    report = progress or (lambda message, fraction: None)
    t0 = time.perf_counter()
    report(f"re-running {row.label}…", 0.0)
    one = Manifest(path=view.manifest.path, rows=(row.manifest_row,), covariates=view.manifest.covariates)
    (job,), _ = acquisition_jobs(one, view.study_dir, settings, resume=False, overwrite=True)
    result = process_acquisition(job)
    failed = result["status"] != "done"
    FailureLedger(view.study_dir).note("acquisition", row.manifest_row.folder.as_posix(), job.key,
                                       result.get("reason", "failed") if failed else None)
    _record_failures(view.study_dir, "acquisition", row.key, result.get("reason") if failed else None)
    if failed:
        report(f"{row.label} failed", 1.0)
        return RerunOutcome(row.key, "failed", result.get("reason", ""), None, time.perf_counter() - t0)
    report(f"{row.label} done; comparing its pairs…", 0.6)
    pair_list = [(b.manifest_row, f.manifest_row) for b, f in view.pairs_of(row)]
    ok = {r.manifest_row.key for r in view.rows if r.manifest_row is not None and r.status != "failed"
          and read_done(r.folder) is not None}
    sequential = lambda fn, items, label: ((item, fn(item)) for item in items)  # noqa: E731 (this thread)
    _, failures, _ = run_pairs(None, view.study_dir, pair_list, ok, settings, resume=True, gather=sequential,
                               retry_failed=True)  # what the user re-runs is run, even if it failed before
    fail_by = {f["row"].key: f["reason"] for f in failures}
    outcome_pairs = []
    for _, follow in pair_list:
        reason = fail_by.get(follow.key)
        _record_failures(view.study_dir, "pair", follow.key, reason)
        outcome_pairs.append(("/".join(follow.key), "failed" if reason else "done", reason or ""))
    report(f"{row.label} re-run", 1.0)
    return RerunOutcome(row.key, "done", "", (read_done(row.folder) or {}).get("key"),
                        time.perf_counter() - t0, tuple(outcome_pairs))
