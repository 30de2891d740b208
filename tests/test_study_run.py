"""A whole study end to end on a LocalCluster of 2 workers (threads: ``processes=False``, quicker to start than
processes on this 2-core machine; the scheduling code is the same): the study layout, the tidy measurements
with covariates and units, resume doing no work, a changed acquisition redone alone, a corrupt one failing
alone, and the change of the relief the synthetic study was rendered with (S2's builder: follow-ups of treated
subjects exactly 20 % shallower, repositioned by ≤ 4 px and ≤ 2°)."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from napari_skinps.errors import OutputExistsError
from napari_skinps.study.run import run_study
from napari_skinps.study.settings import settings_from_dict
from napari_skinps.synthetic.study import make_synthetic_study

#: 64 px at 0.1 mm: a 6.4 mm field, so λc 2 mm (the default 8 mm needs a field ≥ 8 mm)
SETTINGS = {"measurement": {"cutoff_mm": 2.0}}


def _run(manifest, out, **kw):
    return run_study(manifest, out, settings_from_dict(SETTINGS), workers=2, processes=False, **kw)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    manifest = make_synthetic_study(root / "data", n_subjects=2, n_visits=2, size=64, seed=3)
    rows = list(csv.DictReader(manifest.open()))
    with manifest.open("w", newline="") as f:  # a covariate column, kept through every table
        w = csv.DictWriter(f, fieldnames=[*rows[0], "age"], lineterminator="\n")
        w.writeheader()
        w.writerows({**r, "age": 30 + i} for i, r in enumerate(rows))
    _plant_personal_data(manifest.parent / rows[0]["acquisition"])
    result = _run(manifest, root / "out")
    return root, manifest, result


#: planted in a source acquisition's free-text notes, extra fields and source path: no output may carry it
PLANTED = "Zorglub"


def _plant_personal_data(path):
    import dataclasses

    from napari_skinps.io.native import read_acquisition, write_acquisition

    acq = read_acquisition(path)
    md = dataclasses.replace(acq.metadata, notes=f"patient Jeanne {PLANTED}, itching", source=f"/home/{PLANTED}/raw",
                             extra={**acq.metadata.extra, "operator": f"J. {PLANTED}"})
    write_acquisition(acq.replace(metadata=md), path, overwrite=True)


def _output_text(out) -> str:
    """Every file the study wrote, as text: the Parquet table through pandas, any other file's raw bytes (TIFF tags,
    PNG chunks, JSON, CSV, HTML)."""
    parts = []
    for p in sorted(out.rglob("*")):
        if p.is_file():
            parts.append(pd.read_parquet(p).to_csv() if p.suffix == ".parquet" else p.read_bytes().decode("latin-1"))
    return "\n".join(parts)


def test_layout_and_tidy_measurements(study):
    root, _, result = study
    out = root / "out"
    assert [o.status for o in result.outcomes] == ["done"] * 4 and result.executed == 6  # 4 acquisitions + 2 pairs
    visit = out / "acquisitions" / "S001" / "forehead" / "V1"
    for rel in ("reconstruction/report.json", "reconstruction/red/height.tif", "correction/height_corrected.tif",
                "measurement/corrected.csv", "measurement/corrected.json", "done.json"):
        assert (visit / rel).is_file(), rel
    assert (out / "pairs" / "S001" / "forehead" / "V1" / "difference.tif").is_file()
    for name in ("measurements.csv", "measurements.parquet", "changes.csv", "statistics.csv", "failures.csv",
                 "report.html", "study.json"):
        assert (out / name).is_file(), name
    meas = pd.read_parquet(out / "measurements.parquet")
    assert len(meas) == len(pd.read_csv(out / "measurements.csv"))
    assert {"subject_id", "group", "zone", "visit", "baseline", "age", "channel", "roi", "parameter", "value",
            "unit"} <= set(meas.columns)
    sa = meas[(meas.parameter == "Sa") & (meas.channel == "corrected")]
    assert len(sa) == 4 and set(sa.unit) == {"µm"} and sorted(sa.age.astype(int)) == [30, 31, 32, 33]
    assert sa.value.between(1, 200).all()  # skin microrelief: tens of µm
    record = json.loads((out / "study.json").read_text())
    assert {"napari-skinps", "numpy", "scipy", "scikit-image", "dask", "python"} <= set(record["software"])
    assert record["settings"]["measurement"]["cutoff_mm"] == 2.0 and record["counts"]["done"] == 4
    text = _output_text(out)
    # no absolute path, no free-text note, no name planted in a source's metadata, in any output (io.privacy)
    assert str(root) not in text and str(root).encode("utf-8").decode("latin-1") not in text
    assert PLANTED not in text and "itching" not in text and "synthetic study visit" not in text


def test_reported_sa_change_is_the_rendered_one(study):
    """Treated follow-ups are 20 % shallower: the study reports −20 ± 3 % in Sa; placebo 0 ± 3 %."""
    root, _, _ = study
    changes = pd.read_csv(root / "out" / "changes.csv")
    sa = changes[(changes.parameter == "Sa") & (changes.channel == "corrected")].set_index("subject_id")
    assert sa.loc["S001", "group"] == "treated" and sa.loc["S002", "group"] == "placebo"
    assert abs(sa.loc["S001", "change_percent"] + 20) <= 3, sa.change_percent
    assert abs(sa.loc["S002", "change_percent"]) <= 3, sa.change_percent
    # the same units as measurements.csv (µm, not the library's mm): the baseline measured on the overlap (≥ 90 %
    # of the field) is within 15 % of the baseline acquisition's own Sa; statistics.csv says µm too
    meas = pd.read_csv(root / "out" / "measurements.csv")
    own = meas[(meas.parameter == "Sa") & (meas.channel == "corrected") & (meas.visit == "V0")].set_index("subject_id")
    assert set(sa.unit) == {"µm"} == set(own.unit)
    for s in ("S001", "S002"):
        assert abs(sa.loc[s, "baseline"] / own.loc[s, "value"] - 1) < 0.15, (sa.loc[s, "baseline"], own.loc[s, "value"])
    stats = pd.read_csv(root / "out" / "statistics.csv")
    assert set(stats[stats.parameter == "Sa"].unit) == {"µm"}


def test_an_existing_study_is_refused_without_resume(study):
    root, manifest, _ = study
    with pytest.raises(OutputExistsError, match="--resume"):
        _run(manifest, root / "out")


def test_resume_without_changes_does_no_work(study):
    root, manifest, first = study
    again = _run(manifest, root / "out", resume=True)
    assert again.executed == 0 and [o.status for o in again.outcomes] == ["skipped"] * 4
    assert len(again.pairs) == 2  # read back, not compared again
    assert len(pd.read_csv(root / "out" / "measurements.csv")) > 0
    # the difference map read back is the one compared, in µm (difference.tif says "um"; not 1000× off)
    for (_, compared), (keys, read) in zip(first.pairs, again.pairs):
        np.testing.assert_allclose(read.difference_um, compared.difference_um, rtol=1e-6, equal_nan=True)
        if keys["group"] == "treated":  # follow-up − baseline = −0.2 × the baseline's relief (µm, from its file)
            from napari_skinps.io.native import read_height_tiff

            base = read_height_tiff(root / "out" / "acquisitions" / keys["subject_id"] / "forehead" / "V0" /
                                    "correction" / "height_corrected.tif")[0].astype(np.float64) * 1000.0
            d = read.difference_um
            ok = np.isfinite(d)
            rows, cols = np.nonzero(ok)
            a = np.column_stack([np.ones(rows.size), rows, cols])
            relief = base[ok] - a @ np.linalg.lstsq(a, base[ok], rcond=None)[0]
            diff = d[ok] - a @ np.linalg.lstsq(a, d[ok].astype(np.float64), rcond=None)[0]
            assert abs(float(relief @ diff / (relief @ relief)) + 0.2) < 0.05


def test_the_small_studys_treated_pair_registers_to_the_rendered_placement(small_study):
    """S001 (treated) V1 vs V0 at 64 px: a rotation of 0.5° and a shift of 0.24 mm (ground_truth.json). Skin texture
    resembles itself at a half turn; the bounded search (±10°) must not settle on that twin (it did: 179.6°).
    The registration maps baseline points into the follow-up frame: rotation −θ, the field centre c to c − R(−θ)·s.
    At 64 px the change in wrinkle volume is −24 % (reconstruction at that size; tests/test_study_compare.py asserts
    it at 128 px), so only Sa's −20 ± 3 % is asserted here."""
    manifest, out = small_study
    truth = json.loads((manifest.parent / "ground_truth.json").read_text())["acquisitions"]
    g = truth["captures/S001/forehead/V1.skinps.tif"]
    assert g["relief_scale"] == 0.8
    reg = json.loads((out / "pairs" / "S001" / "forehead" / "V1" / "registration.json").read_text())["registration"]
    assert abs(reg["rotation_deg"] + g["rotation_deg"]) < 0.2, (reg["rotation_deg"], g["rotation_deg"])
    ps, c = 0.1, np.array([31.5 * 0.1, -31.5 * 0.1])
    t = np.deg2rad(-g["rotation_deg"])
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    m = np.asarray(reg["matrix"])
    assert np.linalg.norm(m[:2, :2] @ c + m[:2, 3] - (c - rot @ np.asarray(g["shift_mm"]))) < 0.05
    assert ps * 2 < np.linalg.norm(g["shift_mm"])  # a real shift was recovered, not none
    changes = pd.read_csv(out / "changes.csv")
    sa = changes[(changes.subject_id == "S001") & (changes.parameter == "Sa") & (changes.roi == "map")]
    assert len(sa) == 1 and abs(sa.change_percent.iloc[0] + 20) <= 3, sa.change_percent


def test_a_fit_at_the_rotation_bound_is_refused_naming_both_acquisitions(small_study):
    """S001 V1 is turned by 0.5°: searched within ±0.3° only, its fit reaches the bound and is refused."""
    from napari_skinps.study.compare import compare_pair
    from napari_skinps.study.errors import StudyError
    from napari_skinps.study.settings import ComparisonSettings, StudySettings

    _, out = small_study
    z = out / "acquisitions" / "S001" / "forehead"
    measurement = settings_from_dict(SETTINGS).measurement
    with pytest.raises(StudyError, match=r"S001/forehead/V1: registration onto the baseline S001/forehead/V0 "
                                         r"refused: .*max_rotation_deg 0.3"):
        compare_pair(z / "V0", z / "V1", measurement=measurement,
                     comparison=ComparisonSettings(max_rotation_deg=0.3))
    assert StudySettings().comparison.max_rotation_deg == 10.0
    with pytest.raises(StudyError, match="max_rotation_deg"):
        settings_from_dict({"comparison": {"max_rotation_deg": -1}})


def test_study_modules_import_no_private_name_from_each_other():
    """What one study module needs from another is public (documented): e.g. run.acquisition_jobs for the dock's
    re-run (browse.py), not run._jobs."""
    import ast
    from pathlib import Path

    import napari_skinps.study as study

    offenders = []
    for path in Path(study.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 1:  # from .module import ...
                offenders += [f"{path.name}: from .{node.module} import {a.name}" for a in node.names
                              if a.name.startswith("_")]
    assert not offenders, offenders
    from napari_skinps.study import run

    assert "acquisition_jobs" in run.__all__ and run.acquisition_jobs.__doc__


def test_a_changed_acquisition_is_redone_alone_and_a_corrupt_one_fails_alone(study, tmp_path):
    root, _, _ = study
    shutil.copytree(root / "data", tmp_path / "data")
    shutil.copytree(root / "out", tmp_path / "out")
    manifest = tmp_path / "data" / "manifest.csv"
    rows = list(csv.DictReader(manifest.open()))
    changed = tmp_path / "data" / rows[1]["acquisition"]   # S001 V1: same pixels, one more metadata byte
    corrupt = tmp_path / "data" / rows[2]["acquisition"]   # S002 V0: pixels overwritten mid-file
    from napari_skinps.io.native import read_acquisition, write_acquisition
    import dataclasses

    acq = read_acquisition(changed)
    write_acquisition(acq.replace(metadata=dataclasses.replace(acq.metadata, notes=acq.metadata.notes + ".")),
                      changed, overwrite=True)
    data = bytearray(corrupt.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    corrupt.write_bytes(bytes(data))

    result = _run(manifest, tmp_path / "out", resume=True)
    status = {o.row.folder.as_posix(): o.status for o in result.outcomes}
    assert status == {"S001/forehead/V0": "skipped", "S001/forehead/V1": "done", "S002/forehead/V0": "failed",
                      "S002/forehead/V1": "skipped"}
    assert result.executed == 3  # the changed and the corrupt acquisition, the changed one's pair
    failures = pd.read_csv(tmp_path / "out" / "failures.csv")
    acq_fail = failures[failures.kind == "acquisition"]
    assert list(acq_fail.subject_id) == ["S002"] and list(acq_fail.visit) == ["V0"]
    assert acq_fail.reason.iloc[0] and "\n" not in acq_fail.reason.iloc[0] and str(tmp_path) not in acq_fail.reason.iloc[0]
    assert list(failures[failures.kind == "pair"].subject_id) == ["S002"]  # its pair could not be compared
    meas = pd.read_csv(tmp_path / "out" / "measurements.csv")
    assert set(zip(meas.subject_id, meas.visit)) == {("S001", "V0"), ("S001", "V1"), ("S002", "V1")}


def test_cli_resume_and_compare(study, tmp_path, capsys):
    """`skinps study run --resume` on a finished study: a local cluster of worker processes, no task, exit 0;
    `skinps study compare` on one pair writes the pair folder."""
    from napari_skinps.cli.app import main

    root, manifest, _ = study
    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps(SETTINGS))
    assert main(["study", "run", str(manifest), "-o", str(root / "out"), "--settings", str(settings), "--resume",
                 "--workers", "1", "-q"]) == 0
    assert "0 done, 4 skipped, 0 failed" in capsys.readouterr().out
    acq = root / "out" / "acquisitions" / "S001" / "forehead"
    assert main(["study", "compare", str(acq / "V0"), str(acq / "V1"), "-o", str(tmp_path / "pair"), "--settings",
                 str(settings), "-q"]) == 0
    out = capsys.readouterr().out
    assert "Sa:" in out and (tmp_path / "pair" / "changes.csv").is_file()
    sa = float(out.split("Sa:")[1].split("%")[0])
    assert abs(sa + 20) <= 3


def test_an_interrupted_run_keeps_what_finished(study, tmp_path):
    """Ctrl-C after the first acquisition: every acquisition folder in place is complete (done.json), nothing
    half-written remains, and --resume does only what is missing."""
    _, manifest, _ = study
    out = tmp_path / "out"

    def interrupt(message, fraction):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(manifest, out, progress=interrupt)
    folders = list((out / "acquisitions").glob("*/*/*"))
    assert folders and all((f / "done.json").is_file() for f in folders)
    finished = len(folders)
    again = _run(manifest, out, resume=True)
    assert [o.ok for o in again.outcomes] == [True] * 4
    assert again.count("skipped") >= finished and again.executed == again.count("done") + 2
    assert not list(out.rglob("*.part"))


def test_a_failed_acquisition_leaves_no_half_written_folder(small_study, tmp_path):
    """S003 V0 (overwritten mid-file) failed at its start: no folder. A failure late in the chain (a height the
    settings ask for that the acquisition lacks: after the reconstruction and correction are written) leaves
    neither the target folder nor a temporary one; the reason names the height."""
    from napari_skinps.study.manifest import read_manifest
    from napari_skinps.study.run import acquisition_jobs, process_acquisition

    manifest, out = small_study
    assert not (out / "acquisitions" / "S003" / "forehead" / "V0").exists()
    folders = [p for p in (out / "acquisitions").glob("*/*/*")]
    assert folders and all((p / "done.json").is_file() for p in folders)  # no .part left, each one complete
    m = read_manifest(manifest)
    settings = settings_from_dict({**SETTINGS, "heights": ["corrected", "nir"]})
    jobs, _ = acquisition_jobs(m, tmp_path / "study", settings, resume=False, overwrite=False)
    result = process_acquisition(jobs[0])
    assert result["status"] == "failed" and "nir" in result["reason"], result
    assert not jobs[0].target.exists() and not [p for p in (tmp_path / "study").rglob("*") if not p.is_dir()]
    assert not list((tmp_path / "study").rglob("*.part"))


def test_compare_refuses_raw_acquisitions_saying_what_to_give(small_study, capsys):
    """`skinps study compare` on two raw .skinps.tif files: the error names the file and what to pass instead (it
    said "give it: --height-unit", an option the command does not have)."""
    from napari_skinps.cli.app import main

    manifest, _ = small_study
    raw = manifest.parent / "captures" / "S001" / "forehead"
    assert main(["study", "compare", str(raw / "V0.skinps.tif"), str(raw / "V1.skinps.tif"), "-o",
                 str(manifest.parent / "pair"), "-q"]) == 1
    err = capsys.readouterr().err
    assert "V0.skinps.tif: a raw acquisition" in err and "study folder" in err and "skinps reconstruct" in err
    assert "--height-unit" not in err and not (manifest.parent / "pair").exists()


def test_thread_workers_are_not_paused_by_the_host_process_memory():
    """Thread workers share the test process: a per-worker memory limit measured on the whole process paused them
    (every study task then waited for ever once the process had grown past 80 % of the limit, as in a full CI run)."""
    from napari_skinps.study.run import dask_client

    with dask_client(workers=1, processes=False, memory_limit="1MiB") as client:  # far below this process's size
        limits = client.run(lambda dask_worker: dask_worker.memory_manager.memory_limit)
        assert list(limits.values()) == [None]  # no limit: the memory monitor can never pause them
        assert client.submit(sum, [1, 2, 3]).result(timeout=120) == 6


def test_pigmentation_joins_the_tables_only_with_statistics_that_compare_across_visits(small_study, tmp_path):
    """The synthetic study's acquisitions carry no ColorChecker calibration: the pigmentation maps are relative to
    each image (the default layered method pins the image median at the reference skin), so a whole-map mean would
    read "no change" whatever the truth. Only the spreads (sd, area above the mean + k·SD threshold) reach the
    study's measurements; the maps themselves are written, and done.json says what they are referred to."""
    from napari_skinps.study.manifest import read_manifest
    from napari_skinps.study.run import acquisition_jobs, process_acquisition

    manifest, _ = small_study
    m = read_manifest(manifest)
    settings = settings_from_dict({**SETTINGS, "pigmentation": True})
    jobs, _ = acquisition_jobs(m, tmp_path / "study", settings, resume=False, overwrite=False)
    job = next(j for j in jobs if j.row.keys()["subject_id"] != "S003")  # S003 V0 is the corrupt one
    result = process_acquisition(job)
    assert result["status"] == "done", result
    done = json.loads((job.target / "done.json").read_text())
    assert done["pigmentation"] is True and done["pigmentation_reference"] == "image median"
    assert (job.target / "pigmentation" / "melanin.tif").is_file()
    rows = list(csv.DictReader((job.target / "measurement" / "pigmentation.csv").open()))
    params = {r["parameter"] for r in rows}
    assert {"melanin_sd", "haemoglobin_sd"} <= params, params
    assert not {p for p in params if p.endswith(("_mean", "_relative_variation"))}, params
    assert all(np.isfinite(float(r["value"])) for r in rows)
