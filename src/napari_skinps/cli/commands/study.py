"""``skinps study run | compare | check``: a whole study from a manifest, on dask (docs/studies.md).

``skinps study run MANIFEST.csv -o STUDY_DIR [--settings FILE] [--workers N | --scheduler ADDRESS] [--resume]
[--retry-failed] [--overwrite] [-q]`` runs every acquisition's chain (:func:`napari_skinps.study.run.run_study`),
one progress line per acquisition and pair, then prints done / skipped / failed; exit 1 when any failed
(``failures.csv`` names them). ``--resume`` does not run again what failed with unchanged input and settings
(it says how many; ``--retry-failed`` does). ``skinps study compare BASELINE FOLLOWUP -o DIR`` compares one pair
(:func:`napari_skinps.study.compare.compare_pair`, :func:`~napari_skinps.study.compare.write_pair`).
``skinps study check MANIFEST.csv`` validates a manifest and lists every problem (exit 1 when there is one).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ...errors import UsageError


def add_parser(subparsers):
    from ..app import quiet_parent

    p = subparsers.add_parser("study", help="run a study (manifest of subjects × visits × zones), compare pairs",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="study_command", required=True, metavar="STEP")
    r = sub.add_parser("run", help="every acquisition of a manifest, then the pairs, tables and report",
                       parents=[quiet_parent()])
    r.add_argument("manifest", type=Path, metavar="MANIFEST.csv",
                   help="columns subject_id, visit, zone, acquisition (+ group, baseline, covariates)")
    r.add_argument("-o", "--output", type=Path, required=True, metavar="STUDY_DIR", help="the study folder")
    r.add_argument("--settings", type=Path, metavar="FILE", help="study settings JSON (default: every stage's "
                   "defaults, correction 'auto'; docs/studies.md)")
    where = r.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local dask workers (default: the settings' 2)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler, e.g. tcp://host:8786 "
                       "(its workers must see the same paths)")
    r.add_argument("--resume", action="store_true", help="continue STUDY_DIR: skip finished acquisitions whose "
                   "input and settings are unchanged, redo the others")
    r.add_argument("--retry-failed", action="store_true", help="with --resume (implied): also run again the "
                   "acquisitions and pairs that failed with unchanged input and settings")
    r.add_argument("--overwrite", action="store_true", help="redo every acquisition of an existing STUDY_DIR")
    c = sub.add_parser("compare", help="register a follow-up to its baseline and tabulate the changes",
                       parents=[quiet_parent()])
    c.add_argument("baseline", type=Path, metavar="BASELINE", help="acquisition study folder, correction or "
                   "reconstruction output folder, or height file")
    c.add_argument("followup", type=Path, metavar="FOLLOWUP")
    c.add_argument("-o", "--output", type=Path, required=True, metavar="DIR", help="the pair's output folder")
    c.add_argument("--settings", type=Path, metavar="FILE", help="study settings JSON (its measurement section)")
    c.add_argument("--channel", default=None, help="'corrected' or a reconstruction channel (default: corrected "
                   "when present, else the recommended channel)")
    c.add_argument("--overwrite", action="store_true", help="replace a previous pair folder")
    k = sub.add_parser("check", help="validate a manifest: every problem with its line and column")
    k.add_argument("manifest", type=Path, metavar="MANIFEST.csv")
    return p


def _problems(err) -> int:
    """Print every problem of a manifest (the one-line error of ``skinps`` would show only the count)."""
    print(f"skinps: error: {str(err).splitlines()[0]}", file=sys.stderr)
    for problem in err.problems:
        print(f"  {problem}", file=sys.stderr)
    return 1


def _check(args) -> int:
    from ...study.manifest import check_manifest

    manifest, problems = check_manifest(args.manifest)
    for problem in problems:
        print(f"{args.manifest}: {problem}")
    if problems:
        print(f"{len(problems)} problem(s)", file=sys.stderr)
        return 1
    unreadable = [r for r in manifest.rows if r.header_problem]
    for r in unreadable:
        print(f"{args.manifest}: line {r.line}: warning: {r.header_problem} (this acquisition will fail alone)")
    pairs = manifest.pairs()
    print(f"{args.manifest}: {len(manifest.rows)} acquisitions, {len({r.subject_id for r in manifest.rows})} subjects, "
          f"{len(pairs)} follow-up pairs; covariates: {', '.join(manifest.covariates) or 'none'}")
    return 0


def _run(args) -> int:
    from ...study.errors import ManifestError
    from ...study.run import run_study
    from ..app import Progress, Terminated

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be ≥ 1")
    progress = Progress(args.quiet)
    try:
        result = run_study(args.manifest, args.output, args.settings, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume or args.retry_failed, overwrite=args.overwrite, progress=progress,
                           retry_failed=args.retry_failed)
    except ManifestError as err:
        return _problems(err)
    except KeyboardInterrupt as exc:  # the finished acquisitions are in place: say so (not "nothing written")
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"skinps: {how}; finished acquisitions are kept in {args.output}; continue with --resume",
              file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    n_fail = result.count("failed") + len(result.pair_failures)
    print(f"{result.count('done')} done, {result.count('skipped')} skipped, {result.count('failed')} failed; "
          f"{len(result.pairs)} pairs compared, {len(result.pair_failures)} not; study in {result.out_dir}")
    if result.failed_earlier:
        print(f"{result.failed_earlier} failed earlier, skipped; --retry-failed to retry")
    if n_fail:
        print(f"failures: {result.out_dir / 'failures.csv'}", file=sys.stderr)
    return 1 if n_fail else 0


def _compare(args) -> int:
    from ...study.compare import compare_pair, write_pair
    from ...study.settings import StudySettings, read_settings
    from ..app import Progress

    settings = read_settings(args.settings) if args.settings else StudySettings()
    pair = compare_pair(args.baseline, args.followup, measurement=settings.measurement, channel=args.channel,
                        comparison=settings.comparison, progress=Progress(args.quiet))
    out = write_pair(pair, args.output, overwrite=args.overwrite)
    reg = pair.registration
    print(f"{pair.followup} onto {pair.baseline}: rotation {reg['rotation_deg']:.2f}°, shift "
          f"({reg['shift_mm'][0]:.3f}, {reg['shift_mm'][1]:.3f}) mm, overlap {100 * reg['overlap_fraction']:.0f} %")
    for row in pair.rows:
        if row["parameter"] in ("Sa", "Sq"):
            print(f"  {row['roi']} {row['parameter']}: {row['change_percent']:+.1f} %")
    print(f"wrote {out}")
    return 0


def run(args) -> int:
    return {"run": _run, "compare": _compare, "check": _check}[args.study_command](args)
