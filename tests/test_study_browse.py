"""The Study dock's model (study/browse.py) on a real, small study (conftest ``small_study``: 3 subjects × 2
visits at 64 px, S003 V0 corrupted before the run): each row's status follows from what was done to it — done,
failed with the run's reason, pending (its folder gone), changed (its file rewritten since, or re-run with other
settings) — and a re-run with a changed setting goes through the study's own task and redoes its pair."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil

import pytest

from napari_skinps.study.browse import STATUSES, open_study, rerun_acquisition
from napari_skinps.study.errors import StudyError

S001_V0, S001_V1, S002_V0, S002_V1, S003_V0, S003_V1 = ((s, "forehead", v) for s in ("S001", "S002", "S003")
                                                        for v in ("V0", "V1"))


def test_done_failed_and_pending_rows_with_their_outputs(study_copy):
    manifest, out = study_copy
    shutil.rmtree(out / "acquisitions" / "S001" / "forehead" / "V1")  # as if the run stopped before it
    for view in (open_study(out, manifest=manifest), open_study(out)):  # with and without the manifest
        status = {r.key: r.status for r in view.rows}
        assert status == {S001_V0: "done", S001_V1: "pending", S002_V0: "done", S002_V1: "done",
                          S003_V0: "failed", S003_V1: "done"}
        assert set(status.values()) <= set(STATUSES)
        failed = view.row(S003_V0)
        assert failed.reason and "\n" not in failed.reason and str(out.parent) not in failed.reason
        done = view.row(S001_V0)
        assert (done.correction / "height_corrected.tif").is_file()
        assert (done.reconstruction / "report.json").is_file() and (done.measurement / "corrected.csv").is_file()
        assert done.baseline and not view.row(S003_V1).baseline
        assert view.row(S003_V1).pair is None and view.row(S002_V1).pair.is_dir()  # S003's baseline failed
        assert view.pairs_of(done) == [(done, view.row(S001_V1))]
    # without manifest=, the one study.json names (relative to the study folder, copied along with it) is used
    assert view.row(S001_V0).acquisition == (manifest.parent / "captures" / "S001" / "forehead" /
                                             "V0.skinps.tif").resolve()
    assert view.row(S001_V0).manifest_row is not None


def test_the_study_folder_alone_finds_its_manifest_by_a_relative_path(study_copy, tmp_path):
    """study.json records the manifest relative to the study folder (never absolute: io.privacy); the study opens
    from its folder alone wherever both were moved together, and from its manifest copy when the data is gone."""
    from napari_skinps.study.tables import manifest_reference

    manifest, out = study_copy
    recorded = json.loads((out / "study.json").read_text())["manifest"]
    assert recorded == "../data/manifest.csv" and str(tmp_path) not in (out / "study.json").read_text()
    moved = tmp_path / "lab" / "2026"
    moved.mkdir(parents=True)
    shutil.move(out, moved / "study")
    shutil.move(manifest.parent, moved / "data")
    view = open_study(moved / "study")
    assert view.manifest is not None and view.manifest.path.resolve() == (moved / "data" / "manifest.csv").resolve()
    assert view.row(S002_V1).acquisition == (moved / "data" / "captures" / "S002" / "forehead" /
                                             "V1.skinps.tif").resolve()
    assert view.row(S002_V1).status == "done" and view.row(S003_V0).status == "failed"
    shutil.move(moved / "data", tmp_path / "elsewhere")  # the data gone: the manifest copy's rows, no files
    alone = open_study(moved / "study")
    assert alone.manifest is None and alone.row(S001_V0).acquisition is None
    assert [r.key for r in alone.rows] == [r.key for r in view.rows]
    # only the folders below the common ancestor; none in common but the root: the file name alone
    assert manifest_reference(tmp_path / "a" / "m.csv", tmp_path / "b" / "study") == "../../a/m.csv"
    assert manifest_reference(tmp_path / "study" / "m.csv", tmp_path / "study") == "m.csv"
    assert manifest_reference("/m.csv", tmp_path / "study") == "m.csv"


def test_a_rewritten_acquisition_shows_as_changed_a_touched_one_does_not(study_copy):
    from napari_skinps.io.native import read_acquisition, write_acquisition

    manifest, out = study_copy
    view = open_study(out, manifest=manifest)
    touched, rewritten = view.row(S001_V0).acquisition, view.row(S002_V1).acquisition
    later = os.stat(out / "study.json").st_mtime + 10
    os.utime(touched, (later, later))  # newer than its done.json, same bytes
    acq = read_acquisition(rewritten)
    write_acquisition(acq.replace(metadata=dataclasses.replace(acq.metadata, notes=acq.metadata.notes + ".")),
                      rewritten, overwrite=True)
    os.utime(rewritten, (later, later))
    view = open_study(out, manifest=manifest)
    assert view.row(S001_V0).status == "done"
    assert view.row(S002_V1).status == "changed" and "acquisition file changed" in view.row(S002_V1).reason


def test_rerun_with_a_changed_setting_redoes_the_acquisition_and_its_pair(study_copy):
    manifest, out = study_copy
    view = open_study(out, manifest=manifest)
    row = view.row(S001_V1)
    pair_done = out / "pairs" / "S001" / "forehead" / "V1.done.json"
    old_key, old_pair_key = row.done["key"], json.loads(pair_done.read_text())["key"]
    assert view.settings.reconstruction.ps_method == "lsq"
    settings = dataclasses.replace(view.settings, reconstruction=dataclasses.replace(
        view.settings.reconstruction, ps_method="robust"))
    steps = []
    outcome = rerun_acquisition(view, row, settings, progress=lambda m, f: steps.append(f))
    assert outcome.status == "done" and outcome.pairs == (("S001/forehead/V1", "done", ""),)
    assert steps[0] == 0.0 and steps[-1] == 1.0
    done = json.loads((row.folder / "done.json").read_text())
    assert done["key"] == outcome.key != old_key
    report = json.loads((row.folder / "reconstruction" / "report.json").read_text())
    assert report["parameters"]["ps_method"] == "robust"
    assert json.loads(pair_done.read_text())["key"] != old_pair_key  # the pair was compared again
    again = open_study(out, manifest=manifest)
    assert again.row(S001_V1).status == "changed" and "settings" in again.row(S001_V1).reason
    assert again.row(S001_V0).status == "done"  # the others untouched


def test_rerun_of_the_corrupt_acquisition_fails_alone_and_stays_listed_once(study_copy):
    import csv

    manifest, out = study_copy
    outcome = rerun_acquisition(out, S003_V0, manifest=manifest)
    assert outcome.status == "failed" and outcome.reason and outcome.key is None
    rows = [r for r in csv.DictReader((out / "failures.csv").open()) if r["kind"] == "acquisition"]
    assert [(r["subject_id"], r["visit"]) for r in rows] == [("S003", "V0")]
    assert open_study(out, manifest=manifest).row(S003_V0).status == "failed"


def test_errors_name_the_folder_and_what_is_missing(study_copy, tmp_path):
    manifest, out = study_copy
    (tmp_path / "empty").mkdir()
    with pytest.raises(StudyError, match="not a study folder"):
        open_study(tmp_path / "empty")
    shutil.move(manifest.parent, tmp_path / "elsewhere")  # not where study.json says
    with pytest.raises(StudyError, match="manifest"):
        rerun_acquisition(out, S001_V1)  # no manifest: where the acquisition is is unknown
    with pytest.raises(StudyError, match="no acquisition S009"):
        open_study(out).row(("S009", "forehead", "V0"))
