"""The study manifest: every problem listed at once, each with its line and column; baselines and pairs; the
settings file read generically from the stages' dataclasses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.acquisition import AcquisitionMetadata
from napari_skinps.io.native import write_acquisition
from napari_skinps.study.errors import ManifestError, StudyError
from napari_skinps.study.manifest import check_manifest, read_manifest, visit_order
from napari_skinps.synthetic.rendering import light_ring, render_height_field


def _acq(path, pixel_size_mm=0.1, calibration=""):
    """A tiny flat acquisition: only its header matters here."""
    acq = render_height_field(np.zeros((16, 16), np.float32), pixel_size_mm=pixel_size_mm, light_dirs=light_ring(),
                              channels=("red", "green", "blue"), shadows=False, interreflection=False,
                              subsurface=False, specular=False, noise=False,
                              metadata=AcquisitionMetadata(subject_id="S001", calibration=calibration))
    return write_acquisition(acq, path)


def _manifest(tmp_path, text):
    path = tmp_path / "manifest.csv"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("acq")
    (d / "sub").mkdir()
    _acq(d / "a.skinps.tif")
    _acq(d / "sub" / "b.skinps.tif")
    _acq(d / "c.skinps.tif", pixel_size_mm=0.05)                       # another pixel size, no calibration
    _acq(d / "d.skinps.tif", pixel_size_mm=0.07, calibration="rig.json")  # calibrated: its own pixel size is fine
    return d


def test_every_problem_is_listed_at_once_with_line_and_column(files):
    text = ("subject_id,visit,zone,acquisition,group,age\n"
            "S001,V0,forehead,a.skinps.tif,treated,34\n"        # 2 fine
            "S001,V1,forehead,missing.skinps.tif,treated,34\n"  # 3 missing file
            "Jane Doe,V0,forehead,a.skinps.tif,treated,41\n"    # 4 a name
            "S001,V0,forehead,sub/b.skinps.tif,treated,34\n"    # 5 duplicate of line 2
            "S002,V0,forehead,c.skinps.tif,placebo,29\n"        # 6 pixel size 0.05 vs 0.1 without calibration
            "S003,V0,left cheek,a.skinps.tif,placebo,50\n"      # 7 zone cannot name a folder
            "S004,V0,forehead,,placebo,22\n"                    # 8 empty acquisition
            "S005,V0,forehead,d.skinps.tif,placebo,60\n")       # 9 other pixel size but calibrated: fine
    path = _manifest(files, text)
    with pytest.raises(ManifestError) as info:
        read_manifest(path)
    found = {(p.line, p.column) for p in info.value.problems}
    assert found == {(3, "acquisition"), (4, "subject_id"), (5, "visit"), (6, "acquisition"), (7, "zone"),
                     (8, "acquisition")}
    by_line = {p.line: str(p) for p in info.value.problems}
    assert "missing.skinps.tif" in by_line[3] and "no such file" in by_line[3]
    assert "Jane Doe" in by_line[4] and "pseudonymous" in by_line[4]
    assert "line 2" in by_line[5]
    assert "0.05 mm" in by_line[6] and "0.1 mm" in by_line[6] and "calibration" in by_line[6]
    # the message: a one-line head counting them, then one line per problem, each starting with its line
    lines = str(info.value).splitlines()
    assert "6 problems" in lines[0] and len(lines) == 7
    assert lines[1].strip().startswith("line 3, column acquisition")


def test_missing_columns_and_baselines(files):
    text = ("subject_id,visit,acquisition,baseline\n"
            "S001,V0,a.skinps.tif,maybe\n")
    _, problems = check_manifest(_manifest(files, text))
    assert {(p.line, p.column) for p in problems} == {(1, "zone"), (2, "baseline")}
    text = ("subject_id,visit,zone,acquisition,baseline\n"
            "S001,V0,forehead,a.skinps.tif,\n"
            "S001,V1,forehead,sub/b.skinps.tif,\n"           # S001 × forehead: no baseline marked
            "S002,V0,forehead,a.skinps.tif,yes\n"
            "S002,V1,forehead,sub/b.skinps.tif,yes\n")      # two baselines
    _, problems = check_manifest(_manifest(files, text))
    assert {(p.line, p.column) for p in problems} == {(2, "baseline"), (5, "baseline")}
    assert "no baseline" in str(problems[0]) and "2 baselines" in str(problems[1])


def test_baseline_is_the_first_visit_in_natural_order_unless_marked(files):
    text = ("subject_id,visit,zone,acquisition,group,skin_type\n"
            "S001,V10,forehead,a.skinps.tif,treated,II\n"
            "S001,V2,forehead,sub/b.skinps.tif,treated,II\n"
            "S001,V1,forehead,a.skinps.tif,treated,II\n")
    m = read_manifest(_manifest(files, text))
    assert [r.visit for r in m.rows if r.baseline] == ["V1"]
    assert [(b.visit, f.visit) for b, f in m.pairs()] == [("V1", "V2"), ("V1", "V10")]
    assert m.covariates == ("skin_type",) and m.rows[0].covariates == {"skin_type": "II"}
    assert m.rows[0].acquisition == (files / "a.skinps.tif").resolve()  # relative to the manifest's folder
    assert visit_order("week4") < visit_order("week12")
    marked = text.replace("group,skin_type", "group,skin_type,baseline").replace(",II\n", ",II,\n")
    marked = marked.replace("S001,V2,forehead,sub/b.skinps.tif,treated,II,", "S001,V2,forehead,sub/b.skinps.tif,"
                                                                           "treated,II,yes")
    m = read_manifest(_manifest(files, marked))
    assert [r.visit for r in m.rows if r.baseline] == ["V2"]
    assert [f.visit for _, f in m.pairs()] == ["V1", "V10"]


def test_an_unreadable_header_is_not_a_manifest_problem(files, tmp_path):
    bad = tmp_path / "bad.skinps.tif"
    bad.write_bytes(b"II*\0 this is not a TIFF")
    text = f"subject_id,visit,zone,acquisition\nS001,V0,forehead,{files / 'a.skinps.tif'}\nS001,V1,forehead,{bad}\n"
    m = read_manifest(_manifest(tmp_path, text))  # absolute paths are fine too
    assert m.rows[1].header_problem and m.rows[0].header_problem is None


def test_cli_check_lists_every_problem(files, capsys):
    from napari_skinps.cli.app import main

    text = "subject_id,visit,zone,acquisition\nS001,V0,forehead,nope.tif\nO'Brien,V0,forehead,a.skinps.tif\n"
    path = _manifest(files, text)
    assert main(["study", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "line 2, column acquisition" in out and "line 3, column subject_id" in out
    ok = _manifest(files, "subject_id,visit,zone,acquisition\nS001,V0,forehead,a.skinps.tif\n"
                          "S001,V1,forehead,sub/b.skinps.tif\n")
    assert main(["study", "check", str(ok)]) == 0
    assert "2 acquisitions, 1 subjects, 1 follow-up pairs" in capsys.readouterr().out


def test_settings_file_round_trip_and_unknown_keys(tmp_path):
    from napari_skinps.study.settings import StudySettings, read_settings, settings_to_dict, write_settings

    s = read_settings(_manifest(tmp_path, json.dumps({"reconstruction": {"ps_method": "robust"},
                                                      "measurement": {"cutoff_mm": 2.5, "families": ["height"]},
                                                      "heights": ["corrected", "blue"]})))
    assert s.reconstruction.ps_method == "robust" and s.measurement.cutoff_mm == 2.5
    assert s.measurement.families == ("height",) and s.heights == ("corrected", "blue")
    assert s.correction.method == "auto" == StudySettings().correction.method  # the recommended default
    write_settings(s, tmp_path / "again.json")
    assert settings_to_dict(read_settings(tmp_path / "again.json")) == settings_to_dict(s)
    for bad, words in (({"measurement": {"cutof_mm": 1}}, ("measurement", "cutof_mm", "cutoff_mm")),
                       ({"colour": 1}, ("colour", "reconstruction")),
                       ({"correction": {"method": "nope"}}, ("correction", "nope"))):
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(StudyError) as info:
            read_settings(path)
        assert all(w in str(info.value) for w in words), str(info.value)


def test_roi_template_per_zone(tmp_path):
    from napari_skinps.study.settings import read_roi_template, rois_for_zone

    path = tmp_path / "zones.json"
    path.write_text(json.dumps({"forehead": ["glabella=rect:0,0,2,2", "temple=rect:2,2,4,4"], "*": ["all=rect:0,0,5,5"]}))
    t = read_roi_template(path)
    assert rois_for_zone(t, "forehead") == ("glabella=rect:0,0,2,2", "temple=rect:2,2,4,4")
    assert rois_for_zone(t, "cheek") == ("all=rect:0,0,5,5",)
    assert rois_for_zone(None, "cheek") is None
    path.write_text(json.dumps({"forehead": ["glabella=rect:0,0,2"]}))
    with pytest.raises(StudyError, match="forehead"):
        read_roi_template(path)


def test_personal_or_free_text_covariate_columns_are_refused(files):
    """Covariates go into every table and the report: a column of names or free-text notes is a manifest problem
    (on the header, naming the column), every other problem still listed; coded covariates pass."""
    text = ("subject_id,visit,zone,acquisition,age,First Name,visit_notes,site_name\n"
            "S001,V0,forehead,a.skinps.tif,34,Jane,itches,lab2\n"
            "Jane Doe,V1,forehead,sub/b.skinps.tif,34,Jane,,lab2\n")
    _, problems = check_manifest(_manifest(files, text))
    assert {(p.line, p.column) for p in problems} == {(1, "First Name"), (1, "visit_notes"), (3, "subject_id")}
    assert all("personal data or free text" in str(p) for p in problems if p.line == 1)
    name = next(str(p) for p in problems if p.column == "subject_id")
    assert name.count("never a name") == 1, name  # said once, not twice
    coded = text.replace(",First Name,visit_notes", ",sex,skin_type").replace("Jane Doe", "S002")
    m = read_manifest(_manifest(files, coded))
    assert m.covariates == ("age", "sex", "skin_type", "site_name")
