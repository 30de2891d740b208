"""``skinps polarisation``: outputs, ROIs, shape from specular, errors."""

import csv
import json

import numpy as np
import pytest
import tifffile

from napari_skinps import cli
from napari_skinps.io.native import read_acquisition, read_height_tiff, write_acquisition
from napari_skinps.synthetic.rendering import light_ring, render_height_field
from napari_skinps.synthetic.rendering_polarised import render_polarised


@pytest.fixture(scope="module")
def acq_path(tmp_path_factory):
    n, ps = 64, 0.05
    y, x = np.mgrid[0:n, 0:n] * ps
    h = (0.06 * np.sin(2 * np.pi * x / 1.6) * np.sin(2 * np.pi * y / 1.3)).astype(np.float32)
    r = render_polarised(h, pixel_size_mm=ps, light_dirs=light_ring(4, 40, 45), bit_depth=16, exposure=1.5,
                         seed=1)
    path = tmp_path_factory.mktemp("acq") / "pol.skinps.tif"
    write_acquisition(r.acquisition, path)
    return path, r


def test_outputs(acq_path, tmp_path):
    path, r = acq_path
    out = tmp_path / "out"
    code = cli.main(["polarisation", str(path), "-o", str(out), "--roi", "left=rect:0,0,3.15,1.55",
                     "--roi", "right=rect:0,1.6,3.2,3.2", "--shape-from-specular", "--fit-specular", "-q"])
    assert code == 0
    spec = read_acquisition(out / "specular.skinps.tif")
    assert spec.n_lights == 4 and spec.images.dtype == np.float32
    scale = 65535 * 1.5
    assert abs(spec.images.mean() / (scale * r.specular.mean()) - 1) < 0.1
    rows = list(csv.DictReader((out / "umov_table.csv").open()))
    assert len(rows) == 4 * 2 * 3 and {r_["region"] for r_ in rows} == {"left", "right"}
    report = json.loads((out / "report.json").read_text())
    fits = report["umov_fit"]
    assert fits["blue"]["mean_dop"] > fits["green"]["mean_dop"] > fits["red"]["mean_dop"]
    h, ps, unit = read_height_tiff(out / "height_red.tif")
    assert ps == 0.05 and unit == "mm" and h.shape == (64, 64)
    gt = r.acquisition.ground_truth.height_mm
    corr = np.corrcoef(h[4:-4, 4:-4].ravel(), gt[4:-4, 4:-4].ravel())[0, 1]
    assert corr > 0.95
    # the lobe is fitted with the diffuse PS normals (this relief has 16° slopes): measured m 0.30, true 0.35
    fit = report["shape_from_specular"]["channels"]["red"]["fit"]
    assert fit["m"] == pytest.approx(0.35, rel=0.2) and fit["success"] is True
    # a second run into the same folder needs --overwrite
    assert cli.main(["polarisation", str(path), "-o", str(out), "-q"]) == 1
    assert cli.main(["polarisation", str(path), "-o", str(out), "-q", "--overwrite", "--channel", "red",
                     "--channel", "blue"]) == 0
    # (two channels: io.write_acquisition cannot write a single-channel stack yet, reported to the lead)
    assert json.loads((out / "report.json").read_text())["channels"] == ["red", "blue"]


def test_an_old_file_with_a_name_as_subject_id_is_separated(acq_path, tmp_path):
    # a file written before the subject-ID rule is read as stored; its separated images keep that ID
    # instead of failing the check again (regression of the rule's enforcement)
    from napari_skinps.acquisition import AcquisitionMetadata, AcquisitionWarning

    _, r = acq_path
    old = tmp_path / "old.skinps.tif"
    with pytest.warns(AcquisitionWarning, match="Jane Doe"):
        stale = AcquisitionMetadata.from_dict({"subject_id": "Jane Doe"}, stored_in="old file")
    write_acquisition(r.acquisition.replace(metadata=stale), old)
    with pytest.warns(AcquisitionWarning, match="old.skinps.tif: subject_id 'Jane Doe'"):
        assert cli.main(["polarisation", str(old), "-o", str(tmp_path / "out"), "--channel", "red",
                         "--channel", "green", "-q"]) == 0
    with pytest.warns(AcquisitionWarning, match="Jane Doe"):
        spec = read_acquisition(tmp_path / "out" / "specular.skinps.tif")
    assert spec.metadata.subject_id == "Jane Doe" and spec.metadata.extra["polarisation_component"] == "specular"
    scale = 65535 * 1.5  # the separation itself is that of a new file: specular within 10 % of the truth
    assert abs(spec.images.mean() / (scale * r.specular[..., :2].mean()) - 1) < 0.1


def test_rois_in_mm_of_a_file_without_pixel_size_need_pixel_size_mm(acq_path, tmp_path, capsys):
    _, r = acq_path
    bare = tmp_path / "bare.skinps.tif"
    write_acquisition(r.acquisition.replace(pixel_size_mm=None, ground_truth=None), bare)
    args = ["polarisation", str(bare), "--roi", "a=rect:0,0,1,1", "--channel", "red", "--channel", "green", "-q"]
    assert cli.main([*args, "-o", str(tmp_path / "x")]) == 1
    assert "no pixel size; pass --pixel-size-mm" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert cli.main([*args, "-o", str(tmp_path / "y"), "--pixel-size-mm", "0.05"]) == 0  # the option it names
    rows = list(csv.DictReader((tmp_path / "y" / "umov_table.csv").open()))
    assert {row["region"] for row in rows} == {"a"}
    assert read_acquisition(tmp_path / "y" / "specular.skinps.tif").pixel_size_mm == 0.05


def test_ward_model_and_errors(acq_path, tmp_path, capsys):
    path, _ = acq_path
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "w"), "--shape-from-specular", "--model",
                     "ward", "--channel", "green", "--channel", "red", "-q"]) == 0
    assert (tmp_path / "w" / "normals_green.npy").exists()
    plain = render_height_field(np.zeros((16, 16), np.float32), pixel_size_mm=0.05, light_dirs=light_ring(4))
    p2 = tmp_path / "plain.skinps.tif"
    write_acquisition(plain, p2)
    assert cli.main(["polarisation", str(p2), "-o", str(tmp_path / "x")]) == 1
    assert "no polariser states" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # ROIs as every command takes them (roi.parse_roi_spec): the old x-first form is refused, a box off the map too
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "y"), "--roi", "a=0,0,9,9"]) == 1
    assert "neither 'rect:r0,c0,r1,c1'" in capsys.readouterr().err
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "y"), "--roi", "a=rect:5,5,9,9"]) == 1
    assert "'a' lies entirely outside" in capsys.readouterr().err and not (tmp_path / "y").exists()
    with pytest.raises(SystemExit):
        cli.main(["polarisation", str(path), "-o", str(tmp_path / "z"), "--model", "cook"])


def test_specular_table_from_fitted_outputs_then_used_by_skin_type(acq_path, tmp_path, capsys):
    path, _ = acq_path
    for sid in ("S01", "S02"):
        assert cli.main(["polarisation", str(path), "-o", str(tmp_path / sid), "--shape-from-specular",
                         "--fit-specular", "--channel", "red", "--channel", "green", "-q"]) == 0
    manifest = tmp_path / "lobes.csv"
    manifest.write_text("subject_id,skin_type,polarisation_dir\nS01,II,S01\nS02,II,S02\nS03,IV,S01\n")
    table = tmp_path / "table.csv"
    assert cli.main(["specular-table", str(manifest), "-o", str(table)]) == 0
    rows = list(csv.DictReader(table.open()))
    assert [r["skin_type"] for r in rows] == ["II", "IV"] and rows[0]["n"] == "2"
    assert "S03" not in rows[0]["source"] and "subjects S03;" in rows[1]["source"]     # each row its own subjects
    assert float(rows[0]["m"]) == pytest.approx(0.35, rel=0.2)     # the rendered lobe (same images twice)
    assert "S01, S02" in rows[0]["source"] and (tmp_path / "table.md").is_file()
    assert cli.main(["specular-table", str(manifest), "-o", str(table)]) == 1       # never overwritten
    capsys.readouterr()
    out = tmp_path / "typed"
    assert cli.main(["polarisation", str(path), "-o", str(out), "--shape-from-specular", "--specular-table",
                     str(table), "--skin-type", "II", "--channel", "red", "--channel", "green", "-q"]) == 0
    info = json.loads((out / "report.json").read_text())["shape_from_specular"]
    assert info["skin_type"] == "II" and info["specular_table"] == str(table)
    # errors come before any work, and nothing is written
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "e1"), "--shape-from-specular",
                     "--skin-type", "asian", "-q"]) == 1
    assert "built-in specular table has no values" in capsys.readouterr().err
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "e2"), "--shape-from-specular",
                     "--specular-table", str(table), "--skin-type", "V", "-q"]) == 1
    assert "no specular parameters for skin type 'V'" in capsys.readouterr().err
    assert cli.main(["polarisation", str(path), "-o", str(tmp_path / "e3"), "--skin-type", "II", "-q"]) == 1
    assert "add it" in capsys.readouterr().err
    assert not any((tmp_path / e).exists() for e in ("e1", "e2", "e3"))
    bad = tmp_path / "bad_manifest.csv"
    for text in ("subject_id,skin_type,polarisation_dir\nS09,II,nowhere\n",
                 "subject_id,skin_type,polarisation_dir\nS09,II\n"):                  # missing folder, short row
        bad.write_text(text)
        assert cli.main(["specular-table", str(bad), "-o", str(tmp_path / "t2.csv")]) == 1
        assert "line 2" in capsys.readouterr().err and not (tmp_path / "t2.csv").exists()
    assert cli.main(["specular-table", str(manifest), "-o", str(manifest.with_suffix(".csv")), "--overwrite"]) == 1
    assert "manifest itself" in capsys.readouterr().err
    # a fit that did not converge is not averaged in
    rep = json.loads((tmp_path / "S02" / "report.json").read_text())
    rep["shape_from_specular"]["channels"]["red"]["fit"]["success"] = False
    (tmp_path / "S02" / "report.json").write_text(json.dumps(rep))
    assert cli.main(["specular-table", str(manifest), "-o", str(tmp_path / "t3.csv")]) == 1
    assert "did not converge" in capsys.readouterr().err and not (tmp_path / "t3.md").exists()


def test_a_failed_lobe_fit_stops_the_run_and_writes_nothing(tmp_path, capsys):
    """Flat skin, one ring of lights: m cannot be determined; the fit is refused, not used."""
    r = render_polarised(np.zeros((48, 48), np.float32), pixel_size_mm=0.05, light_dirs=light_ring(4, 40, 45),
                         bit_depth=16, exposure=1.5, seed=1)
    path = tmp_path / "flat.skinps.tif"
    write_acquisition(r.acquisition, path)
    out = tmp_path / "pol"
    assert cli.main(["polarisation", str(path), "-o", str(out), "--shape-from-specular", "--fit-specular",
                     "-q"]) == 1
    err = capsys.readouterr().err
    assert "channel: the Torrance–Sparrow fit failed" in err and "flat.skinps.tif" in err
    assert not out.exists()


def test_roi_masks_are_those_of_skinps_measure(acq_path, tmp_path, capsys):
    """``NAME=rect:r0,c0,r1,c1`` (mm, row first) rasterised by pixel centre (roi.py), clipped with a warning: the
    table's pixel counts are the centres inside each box, counted by hand."""
    path, _ = acq_path
    out = tmp_path / "rois"
    # 64 × 64 px of 0.05 mm; centres at 0, 0.05, ... mm: rows 0.5..1.0 mm → 11 centres, cols 0..0.45 mm → 10
    assert cli.main(["polarisation", str(path), "-o", str(out), "--roi", "box=rect:0.5,0,1.0,0.45",
                     "--roi", "edge=rect:3.0,3.0,4.0,4.0", "--channel", "red", "--channel", "green", "-q"]) == 0
    assert "'edge' extends beyond" in capsys.readouterr().err
    rows = list(csv.DictReader((out / "umov_table.csv").open()))
    n = {r["region"]: int(r["n_pixels"]) for r in rows if r["light"] == "0" and r["channel"] == "red"}
    valid = np.isfinite(tifffile.imread(out / "dop_red.tif")[0])       # the table counts valid pixels only
    # edge: centres 3.0..3.15 mm → rows/cols 60..63
    assert n == {"box": int(valid[10:21, 0:10].sum()), "edge": int(valid[60:, 60:].sum())}
    assert valid[10:21, 0:10].sum() > 100 and valid[60:, 60:].sum() > 12
    report = json.loads((out / "report.json").read_text())
    assert [r["name"] for r in report["rois"]] == ["box", "edge"]
    assert report["rois"][0]["vertices_mm"][2] == pytest.approx([1.0, 0.45])
