"""Studies at scale: many acquisitions (subjects × visits × zones × groups) through the whole chain, on dask.

A study is a manifest CSV (one row per acquisition) and one settings file. :func:`~.run.run_study` runs every
acquisition's calibration (when attached), reconstruction, interreflection correction, wrinkle segmentation and
per-ROI roughness in parallel on dask.distributed (a ``LocalCluster`` or an existing scheduler: the same code),
resumably, then registers every follow-up visit to its baseline, tabulates the changes, tests them and writes a
self-contained report. ``skinps study run | compare | check`` and docs/studies.md.

Modules
-------
errors.py       StudyError (root of the stage's errors), ManifestError (every problem of a manifest, ``.problems``),
                one_line_reason (a failure's one line for failures.csv, absolute paths reduced)
manifest.py     read_manifest / check_manifest: the manifest CSV validated up front (every problem at once, with
                its line and column), Manifest (rows, baselines, pairs), ManifestRow, ManifestProblem
settings.py     StudySettings (reconstruction, correction, measurement, ROI template, pigmentation, workers),
                read_settings / write_settings (JSON, generic over the dataclasses' fields), rois_for_zone
cache.py        content_hash (sha256 of the acquisition's file(s)), settings_hash, done.json read / write
run.py          run_study: the acquisitions as dask tasks (atomic per acquisition, resumable), then the pairs,
                tables and report; StudyResult, AcquisitionOutcome
pairs.py        run_pairs: every follow-up vs its baseline as dask tasks, cached by the two acquisitions' keys
tables.py       the tidy measurements table (CSV + Parquet), failures.csv, study.json, software versions
compare.py      compare_pair / write_pair: a follow-up registered to its baseline, measured in the overlap (S2)
statistics.py   changes_table, statistics_table: per-pair changes and the paired statistics per group (S2)
report.py       write_report: the self-contained HTML report (S2)
browse.py       open_study / rerun_acquisition: the study folder as rows with their status (done, failed,
                pending, changed) and outputs, one acquisition re-run then its pairs (the Study dock's model)

Study folder layout
-------------------
``STUDY_DIR/acquisitions/<subject>/<zone>/<visit>/{reconstruction,correction,measurement}/, done.json``;
``STUDY_DIR/pairs/<subject>/<zone>/<visit>/``; ``measurements.csv``, ``measurements.parquet``, ``changes.csv``,
``statistics.csv``, ``failures.csv``, ``report.html``, ``study.json``.
"""
