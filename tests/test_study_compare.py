"""Before/after comparison on a rendered study with known truth (issue 17's correctness target), the pair's files,
and the HTML report.

The study is rendered by the project's renderer (synthetic/study.py): per subject a different skin patch, the
follow-up re-imaged with a random shift (≤ 4 px) and rotation (≤ 2°) and, for the treated group, a relief exactly
20 % shallower. Each acquisition is reconstructed with the library's ``reconstruct`` (one subject also corrected
with ``run_correction``), then compared with ``compare_pair``. The truths are the construction's: the scale of the
relief and the placement recorded in ground_truth.json, not numbers of the comparison code.
"""

from __future__ import annotations

import csv
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from napari_skinps.errors import OutputExistsError
from napari_skinps.study.errors import StudyError

SUBJECTS = ("S001", "S002", "S003")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The synthetic study, reconstructed into the study layout, and every pair compared."""
    from napari_skinps.interreflection.workflow import run_correction, write_correction
    from napari_skinps.io.native import read_acquisition
    from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
    from napari_skinps.study.compare import compare_pair
    from napari_skinps.synthetic.study import make_synthetic_study

    root = tmp_path_factory.mktemp("study")
    manifest = make_synthetic_study(root / "input", n_subjects=3, change=-0.2, max_shift_px=4, max_rotation_deg=2,
                                    size=128, seed=0)
    truth = json.loads((manifest.parent / "ground_truth.json").read_text())["acquisitions"]
    rows = list(csv.DictReader(manifest.open()))
    out = root / "STUDY"
    for r in rows:
        acq = read_acquisition(manifest.parent / r["acquisition"])
        folder = out / "acquisitions" / r["subject_id"] / r["zone"] / r["visit"]
        rec = reconstruct(acq)
        write_reconstruction(rec, folder / "reconstruction")
        if r["subject_id"] == "S003":  # one subject through the correction: its height is preferred
            write_correction(run_correction(rec), folder / "correction")
    pairs = {}
    for s in SUBJECTS:
        z = out / "acquisitions" / s / "forehead"
        pairs[s] = compare_pair(z / "V0", z / "V1")
    groups = {r["subject_id"]: r["group"] for r in rows}
    return {"root": root, "out": out, "truth": truth, "pairs": pairs, "groups": groups}


def _change(pair, parameter):
    (row,) = [r for r in pair.rows if r["parameter"] == parameter and r["roi"] == "map"]
    return row["change_percent"]


def test_change_in_sa_and_wrinkle_volume_is_the_rendered_one_for_every_subject(study):
    """Treated: the relief is exactly 0.8×: Sa and wrinkle volume −20 ± 3 %; placebo unchanged: 0 ± 3 %."""
    assert study["groups"] == {"S001": "treated", "S002": "placebo", "S003": "treated"}
    for s, pair in study["pairs"].items():
        expected = -20.0 if study["groups"][s] == "treated" else 0.0
        for p in ("Sa", "Sq", "wrinkle_total_volume", "wrinkle_volume_in_roi"):
            assert abs(_change(pair, p) - expected) <= 3.0, (s, p, _change(pair, p))
        assert _change(pair, "wrinkle_count") == 0.0  # the same wrinkles measured on both sides
    assert study["pairs"]["S003"].channel == "corrected"  # the correction's height when there is one
    assert study["pairs"]["S001"].channel == "blue"      # else the recommended channel


def test_registration_recovers_the_rendered_placement(study):
    """The follow-up field was rotated by θ and shifted by s (ground truth); the registration maps baseline points
    into the follow-up frame, so it rotates by −θ and sends the baseline's field centre c to c − R(−θ)·s."""
    ps = 0.1
    c = np.array([63.5 * ps, -63.5 * ps])
    for s, pair in study["pairs"].items():
        g = study["truth"][f"captures/{s}/forehead/V1.skinps.tif"]
        reg = pair.registration
        assert reg["converged"] and reg["overlap_fraction"] > 0.9
        assert abs(reg["rotation_deg"] + g["rotation_deg"]) < 0.2, (s, reg["rotation_deg"], g["rotation_deg"])
        t = np.deg2rad(-g["rotation_deg"])
        rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        expected = c - rot @ np.asarray(g["shift_mm"])
        m = np.asarray(reg["matrix"])
        got = m[:2, :2] @ c + m[:2, 3]
        assert np.linalg.norm(got - expected) < 0.5 * ps, (s, got, expected)
        assert reg["tilt_deg"] < 0.5


def test_difference_map_is_the_relief_change(study):
    """difference = follow-up − baseline in the baseline frame: −0.2 × the baseline's relief for the treated
    (least-squares slope of the difference on the plane-removed baseline height as reconstructed, read from its
    file), 0 for the placebo."""
    from napari_skinps.io.native import read_height_tiff

    for s, pair in study["pairs"].items():
        d = pair.difference_um
        assert d.dtype == np.float32 and d.shape == (128, 128)
        ok = np.isfinite(d)
        assert 0.9 < ok.mean() < 1.0  # NaN outside the overlap (the rotated, shifted field's corners)
        folder = study["out"] / "acquisitions" / s / "forehead" / "V0"
        file = folder / ("correction/height_corrected.tif" if pair.channel == "corrected"
                         else "reconstruction/blue/height.tif")
        base = read_height_tiff(file)[0].astype(np.float64) * 1000.0
        rows, cols = np.nonzero(ok)
        a = np.column_stack([np.ones(rows.size), rows, cols])
        relief = base[ok] - a @ np.linalg.lstsq(a, base[ok], rcond=None)[0]
        diff = d[ok] - a @ np.linalg.lstsq(a, d[ok].astype(np.float64), rcond=None)[0]
        slope = float(relief @ diff / (relief @ relief))
        expected = -0.2 if study["groups"][s] == "treated" else 0.0
        assert abs(slope - expected) < 0.03, (s, slope)


def test_markers_in_the_followup_folder_are_used(study, tmp_path):
    """A markers.csv (baseline ↔ follow-up napari mm) from the ground-truth placement drives the coarse step."""
    import shutil

    from napari_skinps.roughness.settings import MeasurementSettings
    from napari_skinps.study.compare import compare_pair

    g = study["truth"]["captures/S001/forehead/V1.skinps.tif"]
    ps, centre = 0.1, 63.5
    t = np.deg2rad(g["rotation_deg"])
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    pts = np.array([[20.0, 20.0], [20.0, 100.0], [100.0, 30.0], [90.0, 110.0]])  # (row, col) px of the follow-up
    xy = np.column_stack([pts[:, 1] - centre, -(pts[:, 0] - centre)])        # planar px about the centre
    seen = xy @ rot.T + centre * np.array([1.0, -1.0]) + np.asarray(g["shift_px"]) * np.array([1.0, 1.0])
    base_rc = np.column_stack([-seen[:, 1], seen[:, 0]]) * ps                # baseline napari (row, col) mm
    follow = shutil.copytree(study["out"] / "acquisitions" / "S001" / "forehead" / "V1", tmp_path / "V1")
    with open(follow / "markers.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["ref_row_mm", "ref_col_mm", "our_row_mm", "our_col_mm"])
        w.writerows(np.column_stack([base_rc, pts * ps]).round(4).tolist())
    pair = compare_pair(study["out"] / "acquisitions" / "S001" / "forehead" / "V0", follow,
                        measurement=MeasurementSettings(fractal_methods=(), segmentation="none"))
    assert pair.registration["markers"] and pair.registration["coarse"] == "markers"
    assert abs(pair.registration["rotation_deg"] + g["rotation_deg"]) < 0.2
    assert abs(_change(pair, "Sa") + 20.0) <= 3.0


def test_unrelated_surfaces_and_mixed_heights_are_refused(study):
    from napari_skinps.study.compare import compare_pair

    z = study["out"] / "acquisitions"
    with pytest.raises(StudyError, match="registration onto the baseline S001/forehead/V0 failed"):
        compare_pair(z / "S001" / "forehead" / "V0", z / "S002" / "forehead" / "V1")
    with pytest.raises(StudyError, match="'corrected' height but"):
        compare_pair(z / "S003" / "forehead" / "V0", z / "S001" / "forehead" / "V1")


def test_write_pair_files_and_exclusivity(study, tmp_path):
    from napari_skinps.io.native import read_height_tiff
    from napari_skinps.study.compare import CHANGE_COLUMNS, read_pair_rows, write_pair

    pair = study["pairs"]["S001"]
    out = write_pair(pair, tmp_path / "pair")
    assert sorted(p.name for p in out.iterdir()) == ["changes.csv", "difference.png", "difference.tif",
                                                       "registration.json"]
    h, ps, unit = read_height_tiff(out / "difference.tif")  # µm in the file, read back in mm
    assert unit == "mm" and ps == pytest.approx(0.1)
    np.testing.assert_allclose(h, pair.difference_um / 1000.0, rtol=1e-6, equal_nan=True)
    from napari_skinps.study.compare import read_difference
    from napari_skinps.study.pairs import read_pair

    um, ps = read_difference(out)  # the pair's own reader: back in µm (what --resume and the Study dock use)
    assert ps == pytest.approx(0.1) and um.dtype == np.float32
    np.testing.assert_allclose(um, pair.difference_um, rtol=1e-6, equal_nan=True)
    np.testing.assert_allclose(read_pair(out).difference_um, pair.difference_um, rtol=1e-6, equal_nan=True)
    text = (out / "registration.json").read_text()
    assert "NaN" not in text and str(tmp_path) not in text
    rec = json.loads(text)
    assert rec["baseline"] == "S001/forehead/V0" and rec["registration"]["rotation_deg"] == pytest.approx(
        pair.registration["rotation_deg"])
    rows = read_pair_rows(out)
    assert list(rows[0]) == list(CHANGE_COLUMNS) and len(rows) == len(pair.rows)
    sa = [r for r in rows if r["parameter"] == "Sa"][0]
    assert sa["change"] == pytest.approx(sa["value"] - sa["baseline"])
    assert (out / "difference.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(OutputExistsError):
        write_pair(pair, out)
    write_pair(pair, out, overwrite=True)  # a previous pair folder may be replaced
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    with pytest.raises(OutputExistsError):
        write_pair(pair, foreign, overwrite=True)
    assert (foreign / "notes.txt").read_text() == "keep"


class _Checker(HTMLParser):
    """Well-formedness: every element closed in order (void elements excepted); records tags and attributes."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__()
        self.stack, self.errors, self.tags, self.srcs = [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.srcs += [v for k, v in attrs if k in ("src", "href")]
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack.pop() != tag:
            self.errors.append(tag)


def test_report_is_self_contained_html_with_the_statistics(study):
    import base64

    from napari_skinps.study.report import write_report
    from napari_skinps.study.statistics import changes_table, statistics_table

    keys = [({"subject_id": s, "zone": "forehead", "visit": "V1", "group": study["groups"][s], "age": 30 + i},
             study["pairs"][s]) for i, s in enumerate(SUBJECTS)]
    changes = changes_table(keys)
    assert list(changes.columns[:5]) == ["subject_id", "zone", "visit", "group", "age"]
    stats = statistics_table(changes)
    out = study["out"]
    from napari_skinps.study.compare import difference_png

    images = {f"{s}/forehead/V1": difference_png(study["pairs"][s].difference_um, out / f"{s}.png") for s in SUBJECTS}
    failures = [{"subject_id": "S009", "zone": "forehead", "visit": "V0",
                 "reason": f"{out}/acquisitions/S009: cannot read /home/someone/raw <scan>.tif"}]
    path = write_report(out / "report.html", settings={"roi_template": str(out / "zones.json")},
                        versions={"napari-skinps": "test"}, measurements=None, changes=changes, statistics=stats,
                        failures=failures, pair_images=images, parameters=("Sa", "wrinkle_volume_in_roi"))
    text = path.read_text(encoding="utf-8")
    checker = _Checker()
    checker.feed(text)
    checker.close()
    assert text.startswith("<!DOCTYPE html>") and not checker.errors and not checker.stack
    assert "script" not in checker.tags and "link" not in checker.tags
    assert checker.srcs and all(s.startswith("data:image/png;base64,") for s in checker.srcs)
    assert len(checker.srcs) == len(SUBJECTS)  # the difference maps
    for s in checker.srcs:
        assert base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    # the plots: inline SVG, one per parameter. Sa's draws each subject baseline -> follow-up: read back through
    # the drawn axis (its tick lines and labels), the treated follow-ups are 0.8 × their baseline, the placebo 1 ×
    svgs = re.findall(r"<svg .*?</svg>", text, flags=re.S)
    assert len(svgs) == 4 and checker.tags.count("svg") == 4  # 2 parameters × 2 channels (blue, corrected)
    drawn = {}
    for sa_svg in (v for v in svgs if "<title>Sa</title>" in v):
        ticks = [(float(y), float(t)) for y, t in re.findall(r'<line x1="70" x2="310" y1="([\d.]+)"[^>]*/>'
                                                             r'<text [^>]*>([-\d.e]+)</text>', sa_svg)]
        (y0, t0), (y1, t1) = ticks[0], ticks[-1]
        value = lambda y: t0 + (float(y) - y0) * (t1 - t0) / (y1 - y0)  # noqa: E731
        lines = re.findall(r'<title>(S\d+) \(\w+\)</title><line x1="[\d.]+" y1="([\d.]+)" x2="[\d.]+" '
                           r'y2="([\d.]+)"', sa_svg)
        drawn.update({m[0]: (value(m[1]), value(m[2])) for m in lines})
        assert len(re.findall(r'<circle class="change"', sa_svg)) == len(lines)  # each subject's % change
    assert set(drawn) == set(SUBJECTS)
    for subject, (base, follow) in drawn.items():
        expected = 0.8 if study["groups"][subject] == "treated" else 1.0
        assert abs(follow / base - expected) < 0.04, (subject, base, follow)
    treated_sa = stats[(stats.group == "treated") & (stats.parameter == "Sa")].iloc[0]
    assert f"{treated_sa.change_percent_mean:.4g}" in text and "effect_size_dz" in text
    # no absolute path: inside the study folder relative to it, elsewhere the last part; data escaped
    assert str(study["root"]) not in text and "/home/someone" not in text
    assert not re.search(r"(?<![\w.<])/(tmp|home|root|usr|etc)/", text)
    assert "acquisitions/S009: cannot read raw &lt;scan&gt;.tif" in text


def test_synthetic_manifest_is_a_valid_study_manifest(study):
    """The builder's manifest passes the study's own validation: 3 subjects, V0 the baseline, one pair each."""
    from napari_skinps.study.manifest import read_manifest

    manifest = read_manifest(study["root"] / "input" / "manifest.csv")
    pairs = manifest.pairs()
    assert [(b.subject_id, b.visit, f.visit) for b, f in pairs] == [(s, "V0", "V1") for s in SUBJECTS]
    assert {r.group for r in manifest.rows} == {"treated", "placebo"}


def test_synthetic_study_refuses_bad_options_and_existing_folders(tmp_path):
    from napari_skinps.synthetic.errors import SyntheticError
    from napari_skinps.synthetic.study import make_synthetic_study

    with pytest.raises(SyntheticError, match="n_visits"):
        make_synthetic_study(tmp_path / "a", n_visits=1)
    with pytest.raises(SyntheticError, match="change"):
        make_synthetic_study(tmp_path / "a", change=-1.5)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "notes.txt").write_text("keep")
    with pytest.raises(OutputExistsError):
        make_synthetic_study(tmp_path / "b", overwrite=True)  # not a synthetic study: never replaced
    assert (tmp_path / "b" / "notes.txt").read_text() == "keep"
