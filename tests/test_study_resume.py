"""``--resume`` after failures (issue 17: "a rerun with --resume and no changes does no work"): what failed with
the same input and settings (its key) is reported failed again, with its reason, without running again;
``--retry-failed`` runs it; a change of its key runs it anyway.

The small study (tests/conftest.py) has one corrupt acquisition, S003 V0, that failed alone; a pair failure is
made by a rotation bound the follow-up exceeds (S001 V1 is turned by 0.5°; bound 0.3°).
"""

from __future__ import annotations

import json

import pandas as pd

from napari_skinps.cli.app import main
from napari_skinps.study.run import run_study
from napari_skinps.study.settings import settings_from_dict

SETTINGS = {"measurement": {"cutoff_mm": 2.0}}  # the small study's


def _run(manifest, out, settings=SETTINGS, **kw):
    return run_study(manifest, out, settings_from_dict(settings), workers=1, processes=False, resume=True, **kw)


def test_a_failed_acquisition_is_not_retried_by_resume_but_by_retry_failed(study_copy, capsys, tmp_path):
    manifest, out = study_copy
    before = (out / "failures.csv").read_bytes()
    failed = pd.read_csv(out / "failures.csv")
    reason = failed[failed.kind == "acquisition"].reason.iloc[0]

    again = _run(manifest, out)
    assert again.executed == 0 and again.failed_earlier == 1
    status = {o.row.folder.as_posix(): (o.status, o.earlier, o.reason) for o in again.outcomes}
    assert status["S003/forehead/V0"] == ("failed", True, reason)
    assert [s for s, _, _ in status.values()].count("skipped") == 5
    assert (out / "failures.csv").read_bytes() == before  # still listed, with its reason

    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps(SETTINGS))
    args = ["study", "run", str(manifest), "-o", str(out), "--settings", str(settings), "--workers", "1", "-q"]
    assert main([*args, "--resume"]) == 1  # a failure is still a failure
    printed = capsys.readouterr().out
    assert "0 done, 5 skipped, 1 failed" in printed
    assert "1 failed earlier, skipped; --retry-failed to retry" in printed

    retried = _run(manifest, out, retry_failed=True)
    assert retried.executed == 1 and retried.failed_earlier == 0  # the corrupt one ran again, and failed again
    o = next(o for o in retried.outcomes if o.row.folder.as_posix() == "S003/forehead/V0")
    assert (o.status, o.earlier, o.reason) == ("failed", False, reason)
    assert main([*args, "--retry-failed"]) == 1  # --retry-failed implies --resume (no "exists" refusal)
    assert "0 done, 5 skipped, 1 failed" in capsys.readouterr().out


def test_a_failed_pair_is_not_compared_again_until_its_key_changes(study_copy):
    manifest, out = study_copy
    bounded = {**SETTINGS, "comparison": {"max_rotation_deg": 0.3}}
    first = _run(manifest, out, bounded)  # the comparison settings changed: both pairs again, S001's refused
    assert first.executed == 2
    reasons = {f["row"].subject_id: f["reason"] for f in first.pair_failures}
    refused = [s for s, r in reasons.items() if "max_rotation_deg 0.3" in r]
    assert "S001" in refused and reasons["S003"].startswith("not compared")

    before = (out / "failures.csv").read_bytes()
    again = _run(manifest, out, bounded)
    assert again.executed == 0 and again.failed_earlier == 1 + len(refused)  # S003 V0 and the refused pairs
    assert (out / "failures.csv").read_bytes() == before
    assert {f["row"].subject_id: f["reason"] for f in again.pair_failures} == reasons
    pair_rows = pd.read_csv(out / "failures.csv").query("kind == 'pair'")
    assert set(pair_rows.subject_id) == set(reasons)

    back = _run(manifest, out)  # the default settings: their pair folders are in place (a failure replaces none)
    assert back.executed == 0 and [f["row"].subject_id for f in back.pair_failures] == ["S003"]
    other = _run(manifest, out, {**SETTINGS, "comparison": {"max_rms_ratio": 0.45}})  # another key: compared
    assert other.executed == 2 and [f["row"].subject_id for f in other.pair_failures] == ["S003"]
