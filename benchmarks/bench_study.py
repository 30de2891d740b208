"""Study benchmark (issue 17): throughput of a study on dask, scaling 1 → 2 workers, memory per worker, resume.

A synthetic study of ``--n`` acquisitions (``--n / 2`` subjects × 2 visits, one zone) at ``--size``² px is
rendered once with :func:`napari_skinps.synthetic.study.make_synthetic_study` (polarised capture, 3 channels,
0.1 mm/px). It is then run with :func:`napari_skinps.study.run.run_study` through a ``LocalCluster`` of 1 and of
2 worker processes (one thread each, 4 GiB limit), started here and given to ``run_study`` as ``scheduler=``
(the path a lab's cluster takes; its start-up is not in the times), each into a fresh study folder:

- wall time of the whole study (acquisitions + pairs + tables + report) and acquisitions per minute;
- the scaling: time with 1 worker / time with 2;
- the peak resident memory of each worker process (``ru_maxrss`` of the worker, asked after the run);
- a ``resume=True`` rerun without changes on the 2-worker study: tasks executed and its time as a fraction of
  the first run's;
- the pairs compared and failed per run (every follow-up must register), and the load average before and after.

Writes ``benchmarks/results/study.md``.

Run:  nice -n 10 .venv/bin/python benchmarks/bench_study.py [--n 100] [--size 500] [--workers 1 2] [--data DIR]

``--data DIR``: a study ``make_synthetic_study`` already rendered there with the same ``--n`` and ``--size`` (its
``manifest.csv``) is used as it is; otherwise it is rendered into DIR (kept) or a temporary folder.
"""

from __future__ import annotations

import argparse
import logging
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

from _results import machine, write_results  # benchmarks/_results.py (this folder is on sys.path)

RESULTS = Path(__file__).parent / "results" / "study.md"


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _run(manifest: Path, out: Path, settings, cluster, *, resume: bool = False):
    """``(result, seconds, peak RSS per worker in MB)`` of one study run on ``cluster``."""
    from dask.distributed import Client

    from napari_skinps.study.run import run_study

    t0 = time.perf_counter()
    result = run_study(manifest, out, settings, scheduler=cluster.scheduler_address, resume=resume)
    seconds = time.perf_counter() - t0
    with Client(cluster) as client:
        rss = sorted(client.run(_peak_rss_mb).values())
    return result, seconds, rss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100, help="acquisitions (even; default 100)")
    ap.add_argument("--size", type=int, default=500, help="image side in px (default 500)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--data", type=Path, help="a rendered study to reuse (or render into and keep)")
    args = ap.parse_args()
    load_before = ", ".join(f"{x:.1f}" for x in os.getloadavg())

    from napari_skinps.study.settings import StudySettings
    from napari_skinps.synthetic.study import make_synthetic_study

    settings = StudySettings()  # the defaults: λc 8 mm needs a field ≥ 8 mm (size · 0.1 mm)
    if args.size * 0.1 < 8.5:
        from napari_skinps.study.settings import settings_from_dict

        settings = settings_from_dict({"measurement": {"cutoff_mm": round(args.size * 0.1 / 3, 2)}})
    root = Path(tempfile.mkdtemp(prefix="bench_study_"))
    try:
        t0, data = time.perf_counter(), args.data or root / "data"
        if (data / "manifest.csv").is_file():
            manifest, t_render = data / "manifest.csv", None
        else:
            manifest = make_synthetic_study(data, n_subjects=max(args.n // 2, 1), n_visits=2, size=args.size)
            t_render = time.perf_counter() - t0
        runs = {}
        for w in args.workers:
            from dask.distributed import LocalCluster

            cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, memory_limit="4GiB",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            try:
                result, secs, rss = _run(manifest, root / f"study{w}", settings, cluster)
                resume = None
                if w == max(args.workers):
                    again, r_secs, _ = _run(manifest, root / f"study{w}", settings, cluster, resume=True)
                    resume = (again.executed, r_secs)
            finally:
                cluster.close()
            runs[w] = (result, secs, rss, resume)
            print(f"{w} worker(s): {secs:.1f} s, {result.count('done')} done, {result.count('failed')} failed, "
                  f"{len(result.pairs)} pairs compared, {len(result.pair_failures)} not, "
                  f"peak RSS per worker {', '.join(f'{m:.0f}' for m in rss)} MB", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)

    n = args.n
    rendered = (f"rendering the study took {t_render:.0f} s (not included)" if t_render is not None
                else "the study was rendered before (`--data`)")
    lines = ["# Study benchmark (`benchmarks/bench_study.py`)", "", machine(), f"(load average {load_before} at the "
             "start)", "",
             f"{n} acquisitions ({n // 2} subjects × 2 visits) at {args.size}² px, 3 channels, polarised capture; "
             f"the whole study (acquisitions, {n // 2} pairs, tables, report) per run; {rendered}.", "",
             "| workers | wall s | acquisitions / min | done | failed | pairs compared | pairs failed "
             "| peak RSS per worker (MB) |",
             "|---:|---:|---:|---:|---:|---:|---:|---|"]
    for w, (result, secs, rss, _) in runs.items():
        lines.append(f"| {w} | {secs:.1f} | {60 * n / secs:.1f} | {result.count('done')} | {result.count('failed')} "
                     f"| {len(result.pairs)} | {len(result.pair_failures)} | {', '.join(f'{m:.0f}' for m in rss)} |")
    if 1 in runs and 2 in runs:
        lines += ["", f"Scaling 1 → 2 workers: **{runs[1][1] / runs[2][1]:.2f}×**."]
    w = max(runs)
    executed, r_secs = runs[w][3]
    lines += ["", f"Resume without changes ({w} workers): {executed} tasks executed, {r_secs:.2f} s = "
              f"**{100 * r_secs / runs[w][1]:.1f} %** of the first run.", "",
              f"Command: `nice -n 10 .venv/bin/python benchmarks/bench_study.py --n {n} --size {args.size} "
              f"--workers {' '.join(map(str, args.workers))}{f' --data {args.data}' if args.data else ''}`"]
    write_results(RESULTS, lines)


if __name__ == "__main__":
    main()
