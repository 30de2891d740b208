"""``run_study``: every acquisition of a manifest through the whole chain on dask.distributed, then the pairs.

Per acquisition one dask task runs what the single-acquisition commands run, through the same library calls:
:func:`~napari_skinps.reconstruction.pipeline.reconstruct` (which applies the calibration the acquisition has
attached, as ``skinps reconstruct`` does) + :func:`~napari_skinps.reconstruction.pipeline.write_reconstruction`,
:func:`~napari_skinps.interreflection.workflow.run_correction` + :func:`~napari_skinps.interreflection.workflow.
write_correction` (acquisitions with red, green and blue), :func:`~napari_skinps.roughness.workflow.
run_measurement` per measured height with the zone's ROIs (``skinps measure``'s files), optionally the
pigmentation stage. It writes into a temporary folder renamed into place at the end
(:func:`napari_skinps.io.output.output_folder`), ``done.json`` last inside it (:mod:`.cache`): an interrupted
run (Ctrl-C, SIGTERM, a killed worker) keeps every finished acquisition and leaves no half-written one. A task
never raises: a failure is its one-line reason, collected into ``failures.csv`` while the others go on.

Scheduling is the same code for a laptop and a cluster: tasks are submitted to a ``dask.distributed.Client``,
of a ``LocalCluster`` (``workers`` processes, one thread each, ``memory_limit`` each) by default, or of the
scheduler at ``scheduler`` (``tcp://host:8786``; its workers must see the acquisitions and the study folder
under the same paths).

Then every later visit of a subject × zone is compared with its baseline (:func:`.compare.compare_pair`,
:func:`.compare.write_pair`, dask tasks too, cached by the pair's key), and the tables, the statistics and
the report are written (:mod:`.tables`, :mod:`.statistics`, :mod:`.report`).

Public objects
--------------
run_study           manifest + settings -> the study folder; returns a :class:`StudyResult`
StudyResult         the study folder, one :class:`AcquisitionOutcome` per acquisition, pairs, tasks executed
AcquisitionOutcome  one acquisition's status (``done`` / ``skipped`` / ``failed``), reason, seconds
process_acquisition the task of one acquisition (module-level, so any worker can unpickle it)
acquisition_jobs    the tasks of a run's acquisitions (target, key, ROIs) and the skipped ones' outcomes
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import OutputExistsError
from .cache import DONE_NAME, FailureLedger, acquisition_key, content_hash, is_done, read_done, settings_hash
from .errors import StudyError, one_line_reason
from .manifest import Manifest, ManifestRow, read_manifest
from .settings import CORRECTED, StudySettings, read_roi_template, read_settings, rois_for_zone

__all__ = ["AcquisitionJob", "AcquisitionOutcome", "StudyResult", "acquisition_jobs", "process_acquisition",
           "run_study"]

ACQUISITIONS, PAIRS = "acquisitions", "pairs"
_DONE_SCHEMA = "napari-skinps/study-acquisition/1"


@dataclass(frozen=True)
class AcquisitionJob:
    """What one acquisition's task needs (picklable: plain records and paths)."""

    row: ManifestRow
    target: Path
    settings: StudySettings
    rois: tuple | None
    key: str
    input_hash: str
    settings_hash: str
    replace: bool = False


@dataclass(frozen=True)
class AcquisitionOutcome:
    """One acquisition of the run: ``status`` ``"done"`` (processed now), ``"skipped"`` (resumed) or ``"failed"``;
    ``earlier``: a failure of a previous run with the same key, not run again (``retry_failed`` would)."""

    row: ManifestRow
    status: str
    reason: str = ""
    seconds: float = 0.0
    earlier: bool = False

    @property
    def ok(self) -> bool:
        return self.status in ("done", "skipped")


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` did; ``executed`` counts the tasks that ran (acquisitions + pairs)."""

    out_dir: Path
    outcomes: tuple[AcquisitionOutcome, ...]
    pairs: tuple = ()
    pair_failures: tuple = ()
    executed: int = 0
    tables: dict = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def failed_earlier(self) -> int:
        """Acquisitions and pairs that failed in a previous run with the same key and were not run again."""
        return sum(o.earlier for o in self.outcomes) + sum(bool(f.get("earlier")) for f in self.pair_failures)

    @property
    def failures(self) -> tuple:
        return tuple(o for o in self.outcomes if o.status == "failed")


def _heights(rec, corrected):
    """``{name: (height, mask, unit)}`` of the measurable heights of a reconstruction (+ the corrected one)."""
    import numpy as np

    out = {ch: (r.height, r.mask, r.height_unit) for ch, r in rec.results.items()}
    if corrected is not None:
        mask = rec.results["red"].mask & np.isfinite(corrected)
        out[CORRECTED] = (corrected, mask, "mm")
    return out


def _measure_all(job: AcquisitionJob, acq, rec, corrected, tmp: Path) -> list[str]:
    """Measure every requested height into ``tmp/measurement/<name>.csv`` (+ .json, _wrinkles.csv)."""
    from ..interreflection.recommend import recommended_channel
    from ..io.privacy import export_metadata
    from ..roughness.workflow import HeightSource, MeasurementOutputs, run_measurement

    available = _heights(rec, corrected)
    names = list(job.settings.heights)
    if CORRECTED in names and corrected is None:  # no red/green/blue: the least biased channel instead
        names[names.index(CORRECTED)] = recommended_channel(list(rec.channels))[0]
    missing = [n for n in names if n not in available]
    if missing:
        raise StudyError(f"heights {', '.join(missing)} not available; this acquisition has "
                         f"{', '.join(available)}")
    (tmp / "measurement").mkdir()
    meta = export_metadata(acq.metadata)
    for name in dict.fromkeys(names):
        z, mask, unit = available[name]
        src = HeightSource(z, rec.pixel_size_mm, unit, mask, meta, f"{job.row.folder.as_posix()} [{name}]")
        run_measurement(src, job.settings.measurement, rois=job.rois,
                        outputs=MeasurementOutputs(report=tmp / "measurement" / f"{name}.csv"))
    return list(dict.fromkeys(names))


def _pigmentation(rec, tmp: Path) -> str | None:
    """The optional pigmentation stage into ``tmp/pigmentation`` and its rows as ``measurement/pigmentation.csv``.

    Only the statistics that compare across acquisitions join the study's tables
    (``result.comparable_statistics``): uncalibrated maps are relative to each image (the layered method pins
    its median), so their means would read "no change" whatever the truth. Returns ``result.reference``, or
    None when the stage is not installed.
    """
    import importlib.util

    if importlib.util.find_spec("napari_skinps.pigmentation") is None:
        return None
    from .. import pigmentation
    from .tables import write_rows_csv

    result = pigmentation.run_pigmentation(rec, pigmentation.PigmentationSettings(), rois=None)
    pigmentation.write_pigmentation(result, tmp / "pigmentation")
    comparable = result.comparable_statistics
    rows = [{"roi": s["roi"], "group": "pigmentation", "parameter": f"{s['chromophore']}_{s['statistic']}",
             "value": s["value"], "unit": s["unit"]} for s in result.statistics
            if s["statistic"] in comparable.get(s["chromophore"], ())]
    write_rows_csv(tmp / "measurement" / "pigmentation.csv", rows, ("roi", "group", "parameter", "value", "unit"))
    return result.reference


def _chain(job: AcquisitionJob, tmp: Path) -> dict:
    """The whole chain of one acquisition into the temporary folder ``tmp``; returns the ``done.json`` record."""
    from ..interreflection.workflow import run_correction, write_correction
    from ..io.importers import load_acquisition
    from ..reconstruction.pipeline import reconstruct, write_reconstruction
    from .tables import software_versions

    s, path = job.settings, job.row.acquisition
    acq = load_acquisition(path)
    if acq.metadata.subject_id != job.row.subject_id:  # the manifest's checked code, never an old file's name
        acq = acq.replace(metadata=dataclasses.replace(acq.metadata, subject_id=job.row.subject_id))
    rec = reconstruct(acq, s.reconstruction)  # applies an attached calibration, as `skinps reconstruct`
    figures = None
    if s.figures:
        from ..io.figures import write_figures as figures
    write_reconstruction(rec, tmp / "reconstruction", source=path.name, inputs=(path,), figures=figures)
    corrected, chosen = None, None
    if {"red", "green", "blue"} <= set(rec.channels):
        corr = run_correction(rec, s.correction)
        write_correction(corr, tmp / "correction")
        corrected = corr.result.height_mm
        chosen = corr.record.get("auto", {}).get("chosen", s.correction.method)
    measured = _measure_all(job, acq, rec, corrected, tmp)
    pigmented = _pigmentation(rec, tmp) if s.pigmentation else None
    return {"schema": _DONE_SCHEMA, "key": job.key, "input_sha256": job.input_hash,
            "settings_sha256": job.settings_hash, **{k: v for k, v in job.row.keys().items()
                                                     if k in ("subject_id", "zone", "visit", "group")},
            "acquisition": path.name, "correction": chosen, "heights": measured, "pigmentation": pigmented is not None,
            "pigmentation_reference": pigmented,
            "pixel_size_mm": rec.pixel_size_mm, "software": software_versions(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _not_an_acquisition_output(folder) -> str | None:
    return None if (Path(folder) / DONE_NAME).is_file() else f"no {DONE_NAME} in it"


def process_acquisition(job: AcquisitionJob) -> dict:
    """Run one acquisition's chain into ``job.target`` atomically; never raises.

    Returns
    -------
    dict
        ``{"status": "done", "seconds": s}`` or ``{"status": "failed", "reason": one line, "seconds": s}``.
    """
    from ..io.jsonio import json_text
    from ..io.output import output_folder

    t0 = time.perf_counter()
    try:
        with output_folder(job.target, overwrite=job.replace, not_ours=_not_an_acquisition_output,
                           what="study acquisition") as tmp:
            record = _chain(job, tmp)
            record["seconds"] = round(time.perf_counter() - t0, 3)
            (tmp / DONE_NAME).write_text(json_text(record), encoding="utf-8")  # last: the folder is complete
    except Exception as exc:  # noqa: BLE001 (one acquisition's failure must not stop the study)
        reason = one_line_reason(exc, (str(job.row.acquisition), job.row.acquisition_name),
                                 (str(job.target), job.row.folder.as_posix()))
        return {"status": "failed", "reason": reason, "seconds": time.perf_counter() - t0}
    return {"status": "done", "seconds": time.perf_counter() - t0}


@contextlib.contextmanager
def dask_client(*, workers: int, scheduler: str | None = None, processes: bool = True,
                memory_limit: str = "2GiB"):
    """A ``Client`` of the scheduler at ``scheduler``, or of a new ``LocalCluster`` (closed on exit)."""
    import logging
    import warnings

    from dask.distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    with warnings.catch_warnings():  # no dashboard; its HTTP server's "port 8787 in use" would say otherwise
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        # thread workers share this process: dask would measure the whole process's memory against each
        # worker's limit and pause them all (a hang) once the host process is big, so they get no limit
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                               memory_limit=memory_limit if processes else 0, dashboard_address=None,
                               silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client


def _study_marker(out_dir: Path) -> str | None:
    from .tables import read_study_json

    return None if read_study_json(out_dir) is not None else "no napari-skinps study.json in it"


def _check_study_dir(out_dir: Path, *, resume: bool, overwrite: bool) -> None:
    """An existing non-empty study folder only with ``resume`` or ``overwrite``, and only a previous study."""
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExistsError(f"{out_dir} is a file, not a study folder")
    if not (out_dir.is_dir() and any(out_dir.iterdir())):
        return
    if not (resume or overwrite):
        raise OutputExistsError(f"{out_dir} exists and is not empty; pass --resume to continue that study or "
                                "--overwrite to redo it")
    why = _study_marker(out_dir)
    if why:
        raise OutputExistsError(f"{out_dir} is not a study folder ({why}); refusing to write into it")


def _remove_stale_parts(out_dir: Path) -> None:
    """Temporary folders a killed run left (``.<visit>.<random>.part``, io.output's names): never complete."""
    import shutil

    for pattern in (f"{ACQUISITIONS}/*/*/.*.part", f"{PAIRS}/*/*/.*.part"):
        for p in out_dir.glob(pattern):
            shutil.rmtree(p, ignore_errors=True)


def acquisition_jobs(manifest: Manifest, out_dir: Path, settings: StudySettings, *, resume: bool,
                     overwrite: bool, retry_failed: bool = False) -> tuple[list, list]:
    """``(tasks to run, outcomes of the skipped)``: each manifest row's :class:`AcquisitionJob` (target folder,
    key = input hash + settings hash, ROIs) for :func:`process_acquisition`, unless ``resume`` (and not
    ``overwrite``) and its ``done.json`` holds that key, or (and not ``retry_failed``) it failed with that key
    before (:class:`~.cache.FailureLedger`; outcome ``failed``, ``earlier``). A one-row manifest re-runs one
    acquisition (the dock)."""
    template = read_roi_template(settings.roi_template) if settings.roi_template else None
    digest = settings_hash(settings)
    ledger = FailureLedger(out_dir)
    jobs, skipped = [], []
    for row in manifest.rows:
        target = out_dir / ACQUISITIONS / row.folder
        input_hash = content_hash(row.acquisition)
        key = acquisition_key(input_hash, digest)
        if resume and not overwrite and is_done(target, key):
            skipped.append(AcquisitionOutcome(row, "skipped", seconds=(read_done(target) or {}).get("seconds", 0)))
            continue
        earlier = ledger.earlier("acquisition", row.folder.as_posix(), key)
        if resume and not overwrite and not retry_failed and earlier is not None:
            skipped.append(AcquisitionOutcome(row, "failed", earlier, earlier=True))
            continue
        jobs.append(AcquisitionJob(row=row, target=target, settings=settings, rois=rois_for_zone(template, row.zone),
                                   key=key, input_hash=input_hash, settings_hash=digest,
                                   replace=target.exists()))
    return jobs, skipped


def _gather(client, fn, items, label, progress, done_before: int, total: int):
    """Submit ``fn(item)`` for each item, yield ``(item, result or exception)`` as they finish."""
    from dask.distributed import as_completed

    futures = {client.submit(fn, item, pure=False): item for item in items}
    finished = done_before
    try:
        for fut in as_completed(futures):
            item = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001 (a killed worker, a task that raised: that item fails)
                result = exc
            finished += 1
            if progress is not None:
                progress(label(item, result), finished / max(total, 1))
            yield item, result
    finally:
        client.cancel(list(futures))


def _label(job: AcquisitionJob, result) -> str:
    status = result.get("status", "failed") if isinstance(result, dict) else "failed"
    secs = f" ({result['seconds']:.1f} s)" if isinstance(result, dict) and "seconds" in result else ""
    reason = f": {result.get('reason')}" if status == "failed" and isinstance(result, dict) else ""
    return f"{job.row.folder.as_posix()} {status}{secs}{reason}"


def run_study(manifest, out_dir, settings=None, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, progress=None, processes: bool = True,
              retry_failed: bool = False) -> StudyResult:
    """Run a study (module docstring) into ``out_dir``.

    Parameters
    ----------
    manifest : path or Manifest
        The manifest CSV (:func:`.manifest.read_manifest`: every problem raised at once) or one already read.
    out_dir : path
        The study folder; new or empty, or a previous study with ``resume`` / ``overwrite``.
    settings : StudySettings or path, optional
        Default ``StudySettings()``; a path is read with :func:`.settings.read_settings`.
    workers : int, optional
        Local workers (default ``settings.workers``); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running dask scheduler to use instead of a local cluster.
    resume : bool
        Skip acquisitions whose ``done.json`` holds the current key, and acquisitions and pairs that failed with
        the current key (still reported as failed, with their reason); redo the changed ones.
    overwrite : bool
        Redo every acquisition of a previous study (each replaced only when its new outputs are complete).
    progress : callable(message, fraction), optional
        Called as each acquisition and pair finishes.
    processes : bool
        Local workers as processes (default) or threads of this process (quicker to start, shares the GIL).
    retry_failed : bool
        With ``resume``: run the acquisitions and pairs that failed earlier again too.

    Returns
    -------
    StudyResult

    Raises
    ------
    ManifestError, StudyError, OutputExistsError
        Before any work: a bad manifest or settings, an existing folder without ``resume`` / ``overwrite``.
    """
    from .pairs import run_pairs
    from .tables import read_study_json, tables_current, tables_state, write_study_json, write_tables

    manifest = manifest if isinstance(manifest, Manifest) else read_manifest(manifest)
    settings = (StudySettings() if settings is None else settings if isinstance(settings, StudySettings)
                else read_settings(settings))
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise StudyError(f"workers must be a positive integer, got {workers!r}")
    out_dir = Path(out_dir).resolve()
    _check_study_dir(out_dir, resume=resume, overwrite=overwrite)
    jobs, outcomes = acquisition_jobs(manifest, out_dir, settings, resume=resume, overwrite=overwrite,
                                      retry_failed=retry_failed)
    ledger = FailureLedger(out_dir)
    recorded = (read_study_json(out_dir) or {}).get("tables_state")  # before "running" replaces it
    _remove_stale_parts(out_dir)
    (out_dir / ACQUISITIONS).mkdir(parents=True, exist_ok=True)
    write_study_json(out_dir, manifest, settings, status="running")
    pair_list = manifest.pairs()
    total = len(manifest.rows) + len(pair_list)
    executed, pairs, pair_failures = 0, (), ()
    with dask_client(workers=workers or settings.workers, scheduler=scheduler, processes=processes,
                     memory_limit=settings.memory_limit) as client:
        if progress is not None:
            for o in outcomes:
                why = f"failed earlier: {o.reason}" if o.earlier else "done, unchanged"
                progress(f"{o.row.folder.as_posix()} skipped ({why})", 0.0)
        for job, result in _gather(client, process_acquisition, jobs, _label, progress, len(outcomes), total):
            executed += 1
            if isinstance(result, BaseException):
                result = {"status": "failed", "reason": one_line_reason(result)}
            outcomes.append(AcquisitionOutcome(job.row, result["status"], result.get("reason", ""),
                                               result.get("seconds", 0.0)))
            ledger.note("acquisition", job.row.folder.as_posix(), job.key,
                        None if result["status"] == "done" else result.get("reason", "failed"))
        ok = {o.row.key for o in outcomes if o.ok}
        pairs, pair_failures, n = run_pairs(client, out_dir, pair_list, ok, settings, resume=resume and not overwrite,
                                            gather=lambda fn, items, label: _gather(client, fn, items, label,
                                                                                    progress, len(outcomes), total),
                                            retry_failed=retry_failed)
        executed += n
    order = {r.key: i for i, r in enumerate(manifest.rows)}
    outcomes = tuple(sorted(outcomes, key=lambda o: order[o.row.key]))
    state = tables_state(out_dir, manifest, outcomes, pair_failures, settings)
    current = resume and tables_current(out_dir, state, recorded)  # nothing changed: the tables stand
    tables = {} if current else write_tables(out_dir, manifest, outcomes, pairs, pair_failures, settings)
    write_study_json(out_dir, manifest, settings, status="finished", outcomes=outcomes, tables_state=state)
    return StudyResult(out_dir, outcomes, tuple(pairs), tuple(pair_failures), executed, tables)

