"""The study's before/after pairs as dask tasks, cached like the acquisitions.

For each subject × zone every later visit is compared with the baseline by :func:`.compare.compare_pair` (both
sides' study folders, the study's measurement settings and the zone's ROIs) and written by
:func:`.compare.write_pair` into ``pairs/<subject>/<zone>/<visit>/``. The pair's key is the sha256 of its two
acquisitions' keys (so of both inputs and the settings), of the comparison settings and of the pair format; it is
recorded in ``pairs/<subject>/<zone>/<visit>.done.json`` once the pair folder is in place, and ``--resume`` reads
an unchanged pair back instead of registering again. A pair whose baseline or follow-up failed is not compared (the
acquisition is in ``failures.csv``); a pair that fails (e.g. a registration that does not converge) fails alone,
with its reason, recorded with its key (:class:`~.cache.FailureLedger`): ``--resume`` reports it failed again
without comparing it, unless its key changed or ``retry_failed``.

Public objects
--------------
PairJob       one pair's task input (picklable)
compare_task  the task: compare, write, record the key; never raises
read_pair     a written pair back as a :class:`~.compare.PairComparison`
run_pairs     submit the pairs that need work, read the others; returns ``(pairs, failures, tasks executed)``
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from .cache import FailureLedger, read_done
from .errors import one_line_reason
from .settings import read_roi_template, rois_for_zone

__all__ = ["PairJob", "compare_task", "read_pair", "run_pairs"]

_PAIR_DONE = ".done.json"
#: in every pair's key: a pair written by a version with other rows (e.g. units before the display units) is redone
_PAIR_FORMAT = "napari-skinps/study-pair/2"


@dataclass(frozen=True)
class PairJob:
    """One pair: both acquisition folders, the pair folder, the settings, its key and whether to replace."""

    baseline_row: object
    followup_row: object
    baseline: Path
    followup: Path
    out: Path
    measurement: object
    rois: tuple | None
    key: str
    replace: bool = False
    comparison: object = None

    @property
    def done_path(self) -> Path:
        return self.out.with_name(self.out.name + _PAIR_DONE)


def compare_task(job: PairJob) -> dict:
    """Compare, write the pair folder, then its key; ``{"status": "done", "pair"}`` or ``{"status": "failed",
    "reason"}`` (never raises)."""
    from ..io.jsonio import write_json
    from .compare import compare_pair, write_pair

    try:
        pair = compare_pair(job.baseline, job.followup, measurement=job.measurement, rois=job.rois,
                            comparison=job.comparison)
        write_pair(pair, job.out, overwrite=job.replace)
        write_json(job.done_path, {"key": job.key, "baseline": pair.baseline, "followup": pair.followup},
                   overwrite=True)
    except Exception as exc:  # noqa: BLE001 (one pair's failure must not stop the others)
        root = str(job.out.parents[3])
        return {"status": "failed", "reason": one_line_reason(exc, (root + "/", ""))}
    return {"status": "done", "pair": pair}


def read_pair(folder: Path):
    """A written pair (``registration.json``, ``changes.csv``, ``difference.tif``) as a PairComparison."""
    import json

    from .compare import PairComparison, read_difference, read_pair_rows

    record = json.loads((folder / "registration.json").read_text(encoding="utf-8"))
    diff, _ = read_difference(folder)
    return PairComparison(baseline=record["baseline"], followup=record["followup"],
                          registration=record["registration"], difference_um=diff,
                          pixel_size_mm=record["pixel_size_mm"], rows=read_pair_rows(folder),
                          channel=record.get("channel", ""), settings=record.get("settings", {}))


def _pair_key(base_dir: Path, follow_dir: Path, settings) -> str | None:
    from ..io.jsonio import json_text
    from .settings import settings_to_dict

    keys = [(read_done(d) or {}).get("key") for d in (base_dir, follow_dir)]
    if None in keys:
        return None
    bounds = json_text(settings_to_dict(settings)["comparison"], indent=None, sort_keys=True)
    return hashlib.sha256(":".join([_PAIR_FORMAT, *keys, bounds]).encode()).hexdigest()


def _keys(base, follow) -> dict:
    """The follow-up's identifying columns and covariates, and its baseline visit (the changes' keys)."""
    keys = {k: v for k, v in follow.keys().items() if k != "baseline"}
    return {**keys, "baseline_visit": base.visit}


def run_pairs(client, out_dir: Path, pair_list, ok_keys: set, settings, *, resume: bool, gather,
              retry_failed: bool = False):
    """Compare every pair whose two acquisitions succeeded (module docstring); with ``resume``, not those whose
    pair folder or failure holds the current key (unless ``retry_failed``: failed ones again).

    Returns
    -------
    (list of (keys, PairComparison), list of failure dicts, int)
        The pairs in manifest order, the failed or not compared pairs (``row``, ``reason``; ``earlier``: a
        previous run's failure with the same key, not compared again), tasks executed.
    """
    from .run import ACQUISITIONS, PAIRS

    template = read_roi_template(settings.roi_template) if settings.roi_template else None
    ledger = FailureLedger(out_dir)
    done, failures, jobs = {}, [], []
    for base, follow in pair_list:
        if not {base.key, follow.key} <= ok_keys:
            which = "baseline" if base.key not in ok_keys else "follow-up"
            failures.append({"row": follow, "reason": f"not compared: the {which} acquisition failed"})
            continue
        b_dir, f_dir = (out_dir / ACQUISITIONS / r.folder for r in (base, follow))
        out = out_dir / PAIRS / follow.folder
        key = _pair_key(b_dir, f_dir, settings)
        job = PairJob(base, follow, b_dir, f_dir, out, settings.measurement, rois_for_zone(template, follow.zone),
                      key, replace=out.exists(), comparison=settings.comparison)
        recorded = _read_key(job.done_path)
        if resume and recorded == key and out.is_dir():
            try:
                done[follow.key] = (_keys(base, follow), read_pair(out))
                continue
            except (OSError, ValueError, KeyError):
                pass  # unreadable: compared again
        earlier = ledger.earlier("pair", follow.folder.as_posix(), key)
        if resume and not retry_failed and earlier is not None:
            failures.append({"row": follow, "reason": earlier, "earlier": True})
            continue
        jobs.append(job)
    executed = 0
    for job, result in gather(compare_task, jobs, _label):
        executed += 1
        where = job.followup_row.folder.as_posix()
        if isinstance(result, dict) and result.get("status") == "done":
            done[job.followup_row.key] = (_keys(job.baseline_row, job.followup_row), result["pair"])
            ledger.note("pair", where, job.key, None)
        else:
            # a task the scheduler could not run (worker lost): its one line, absolute paths reduced (privacy)
            reason = result.get("reason") if isinstance(result, dict) else one_line_reason(result)
            failures.append({"row": job.followup_row, "reason": reason})
            ledger.note("pair", where, job.key, reason)
    ordered = [done[f.key] for _, f in pair_list if f.key in done]
    order = {f.key: i for i, (_, f) in enumerate(pair_list)}  # manifest order: a resume's tables state is the same
    return ordered, sorted(failures, key=lambda f: order[f["row"].key]), executed


def _read_key(path: Path) -> str | None:
    import json

    try:
        return json.loads(path.read_text(encoding="utf-8")).get("key")
    except (OSError, ValueError, AttributeError):
        return None


def _label(job: PairJob, result) -> str:
    status = result.get("status", "failed") if isinstance(result, dict) else "failed"
    reason = f": {result.get('reason')}" if status == "failed" and isinstance(result, dict) else ""
    return f"pair {job.followup_row.folder.as_posix()} vs {job.baseline_row.visit} {status}{reason}"
