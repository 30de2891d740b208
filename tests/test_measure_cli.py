"""``skinps measure``: height TIFF, X3P and reconstruction-folder inputs, outputs, and one-line errors."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from analytic import sphere_acquisition
from napari_skinps import cli
from napari_skinps.io.x3p import read_x3p, write_x3p
from napari_skinps.io.native import write_height_tiff
from napari_skinps.roughness.measurement import FORM_CHOICES, MEMBERSHIP_RULES, MeasurementSettings, measure
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.io.results import read_reconstruction
from napari_skinps.wrinkles.segmentation import SEGMENTATION_METHODS

DX = 0.01
A = 0.01


def _values(csv_path, roi):
    return {r["parameter"]: float(r["value"]) for r in csv.DictReader(open(csv_path)) if r["roi"] == roi and r["value"]}


@pytest.fixture()
def sine_tif(tmp_path):
    _, x = np.indices((160, 200)) * DX
    z = (A * np.sin(2 * np.pi * x / 0.25)).astype(np.float32)
    return write_height_tiff(tmp_path / "h.tif", z, pixel_size_mm=DX)


def test_height_tiff_with_mm_roi_gives_the_analytic_values(sine_tif, tmp_path, capsys):
    out = tmp_path / "rep.csv"
    rc = cli.main(["measure", "--cutoff", "0", str(sine_tif), "--roi", "rect:0.1,0.1,1.39,1.59", "--form", "none",
                   "--segment", "none", "-o", str(out)])
    assert rc == 0
    v = _values(out, "0.1,0.1,1.39,1.59")
    # the CSV in the units a researcher reads: heights in µm
    assert v["Sa"] == pytest.approx(1e3 * 2 * A / np.pi, rel=3e-3) and v["Sq"] == pytest.approx(1e3 * A / np.sqrt(2),
                                                                                               rel=3e-3)
    units = {r["parameter"]: r["unit"] for r in csv.DictReader(open(out))}
    assert units["Sa"] == units["Sk"] == "µm" and units["Vvv"] == "µm³/mm²" and units["area"] == "mm²"
    assert units["Sal"] == "mm"  # a lateral length stays in mm
    assert v["Sku"] == pytest.approx(1.5, rel=3e-3) and v["n_valid"] == 130 * 150
    doc = json.loads((tmp_path / "rep.json").read_text())
    assert doc["source"] == "h.tif" and doc["rois"][0]["vertices_mm"][2] == pytest.approx([1.39, 1.59])
    assert not (tmp_path / "rep_wrinkles.csv").exists()  # --segment none
    assert "Sa 6.3" in capsys.readouterr().out  # 2A/π = 6.37 µm


def test_x3p_input_and_x3p_mesh_outputs(sine_tif, tmp_path):
    from napari_skinps.io.native import read_height_tiff

    h, _, _ = read_height_tiff(sine_tif)
    x3p_in = write_x3p(tmp_path / "in.x3p", h, pixel_size_mm=DX, metadata={"subject_id": "S9", "body_site": "cheek"})
    out, x3p_out, ply, stl = (tmp_path / n for n in ("r.csv", "out.x3p", "m.ply", "m.stl"))
    assert cli.main(["measure", str(x3p_in), "--segment", "none", "--cutoff", "1.0", "-o", str(out),
                     "--x3p", str(x3p_out), "--mesh", str(ply)]) == 0
    v = _values(out, "map")
    assert v["Sq"] == pytest.approx(1e3 * A / np.sqrt(2), rel=0.02)
    md = json.loads((tmp_path / "r.json").read_text())["metadata"]
    assert md["subject_id"] == "S9" and md["body_site"] == "cheek"
    back, px, back_md = read_x3p(x3p_out)
    assert back_md["subject_id"] == "S9"
    assert px == pytest.approx(DX) and np.allclose(back, h, rtol=1e-6, atol=0)
    assert ply.read_bytes().startswith(b"ply\n") and b"element face 63282" in ply.read_bytes()[:400]
    assert cli.main(["measure", "--cutoff", "0", str(x3p_in), "--segment", "none", "-o", str(tmp_path / "s.csv"),
                     "--mesh", str(stl), "--mesh-step", "2"]) == 0
    n_tri = int.from_bytes(stl.read_bytes()[80:84], "little")
    assert n_tri == 2 * (80 - 1) * (100 - 1)  # every 2nd pixel of 160 x 200


def test_reconstruction_folder_uses_channel_mask_and_metadata(tmp_path):
    acq = sphere_acquisition(shape=(64, 80), pixel_size_mm=0.1)
    out_dir = write_reconstruction(reconstruct(acq, channels=["red", "green"]), tmp_path / "rec")
    out = tmp_path / "m.csv"
    assert cli.main(["measure", "--cutoff", "0", str(out_dir), "--channel", "green", "--form", "none", "--segment", "none",
                     "-o", str(out)]) == 0
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["metadata"] == {"subject_id": "TEST-01", "body_site": "sphere"} and "[green]" in doc["source"]
    # the reconstructed sphere's Sq matches the ground-truth height's inside the folder's mask
    gt, saved = acq.ground_truth, read_reconstruction(out_dir)
    ref = measure(gt.height_mm, pixel_size_mm=0.1, mask=saved.masks["green"],
                  settings=MeasurementSettings(cutoff_mm=None, form="none", segmentation="none", fractal_methods=())).rois[0]
    v = _values(out, "map")
    assert v["n_valid"] == saved.masks["green"].sum() > 0.95 * gt.mask.sum()
    # without --channel: the least biased channel of the folder (green of red, green), as the dock defaults to
    assert cli.main(["measure", "--cutoff", "0", str(out_dir), "--segment", "none", "-o", str(tmp_path / "d.csv")]) == 0
    assert "[green]" in json.loads((tmp_path / "d.json").read_text())["source"]
    assert v["Sq"] == pytest.approx(1e3 * ref["Sq"], rel=0.05) and v["Sz"] == pytest.approx(1e3 * ref["Sz"], rel=0.05)


def test_errors_are_one_line_and_nothing_is_written(sine_tif, tmp_path, capsys):
    def err(*argv):
        assert cli.main(["measure", "--cutoff", "0", *map(str, argv)]) == 1
        msg = capsys.readouterr().err.strip()
        assert msg.startswith("skinps: error:") and "\n" not in msg
        return msg

    nopx = write_height_tiff(tmp_path / "nopx.tif", np.zeros((32, 32), np.float32), pixel_size_mm=None)
    assert "no pixel size; pass --pixel-size-mm" in err(nopx, "-o", tmp_path / "a.csv")
    assert "larger than ROI 'map'" in err(sine_tif, "--cutoff", "5", "--segment", "none", "-o", tmp_path / "a.csv")
    assert "expected 'rect:r0,c0,r1,c1'" in err(sine_tif, "--roi", "rect:1,2", "-o", tmp_path / "a.csv")
    assert "entirely outside" in err(sine_tif, "--roi", "rect:10,10,20,20", "-o", tmp_path / "a.csv")
    assert "must end in .csv" in err(sine_tif, "-o", tmp_path / "a.txt")
    assert "--channel applies to reconstruction folders" in err(sine_tif, "--channel", "red", "-o",
                                                                tmp_path / "a.csv")
    assert "no such file" in err(tmp_path / "missing.tif", "-o", tmp_path / "a.csv")
    assert "must end in .ply or .stl" in err(sine_tif, "--mesh", tmp_path / "m.obj", "-o", tmp_path / "a.csv")
    assert not list(tmp_path.glob("a*"))
    (tmp_path / "b.json").write_text("{}")
    assert "exist(s); pass --overwrite" in err(sine_tif, "--segment", "none", "-o", tmp_path / "b.csv")
    assert not (tmp_path / "b.csv").exists()  # the existing JSON blocks the whole report
    assert cli.main(["measure", "--cutoff", "0", str(sine_tif), "--segment", "none", "--overwrite", "-o", str(tmp_path / "b.csv")]) == 0


def test_a_failing_output_leaves_no_partial_output(sine_tif, tmp_path, monkeypatch, capsys):
    from napari_skinps.io import meshes as export

    def files():
        return sorted(p.name for p in tmp_path.rglob("*"))  # hidden staging folders included

    before = files()
    outs = ["-o", tmp_path / "r.csv", "--x3p", tmp_path / "r.x3p"]
    run = lambda *argv: cli.main(["measure", "--cutoff", "0", str(sine_tif), "--segment", "none", *map(str, argv)])  # noqa: E731
    assert run(*outs, "--mesh", tmp_path / "m.ply", "--mesh-step", "0") == 1
    assert "--mesh-step 0: must be a positive integer" in capsys.readouterr().err
    assert run(*outs, "--mesh", tmp_path / "no" / "m.ply") == 1
    assert f"output folder(s) {tmp_path / 'no'} do not exist" in capsys.readouterr().err
    assert files() == before

    # the mesh writer fails half-way (disk full) after the report and the X3P were written: nothing is left
    def broken_ply(path, vertices, faces, **kwargs):
        Path(path).write_bytes(b"ply\nformat binary_little_endian 1.0\n")
        raise OSError(f"{path}: No space left on device")

    monkeypatch.setattr(export, "write_ply", broken_ply)
    assert run(*outs, "--mesh", tmp_path / "m.ply") == 1
    assert "No space left on device" in capsys.readouterr().err
    assert files() == before
    # ... and with --overwrite the previous outputs stay as they were
    (tmp_path / "r.csv").write_text("old report")
    assert run(*outs, "--mesh", tmp_path / "m.ply", "--overwrite") == 1
    assert (tmp_path / "r.csv").read_text() == "old report" and files() == sorted([*before, "r.csv"])
    monkeypatch.undo()
    assert run(*outs, "--mesh", tmp_path / "m.ply", "--overwrite") == 0
    assert files() == sorted([*before, "r.csv", "r.json", "r.x3p", "m.ply"])
    assert (tmp_path / "m.ply").read_bytes().startswith(b"ply\n") and _values(tmp_path / "r.csv", "map")["Sq"] > 0
    # an output that is the input is refused before anything is computed
    assert cli.main(["measure", "--cutoff", "0", str(tmp_path / "r.x3p"), "--segment", "none", "-o", str(tmp_path / "s.csv"),
                     "--x3p", str(tmp_path / "r.x3p"), "--overwrite"]) == 1
    assert "an output would replace the input" in capsys.readouterr().err


def _option_choices(command: str) -> dict:
    """``{dest: choices}`` of a command's options, as argparse holds them."""
    from napari_skinps.cli.app import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command").choices[command]
    return {a.dest: a.choices for a in sub._actions if a.choices}


def test_pixel_size_option_and_segment_choices_follow_the_registry(tmp_path):
    choices = _option_choices("measure")
    assert set(choices["segment"]) == {"none", *SEGMENTATION_METHODS}
    assert set(choices["membership"]) == set(MEMBERSHIP_RULES) and set(choices["form"]) == set(FORM_CHOICES)
    nopx = write_height_tiff(tmp_path / "nopx.tif", np.zeros((32, 32), np.float32) + np.arange(32) * 1e-3,
                             pixel_size_mm=None)
    assert cli.main(["measure", "--cutoff", "0", str(nopx), "--pixel-size-mm", "0.05", "--segment", "none", "--form", "none",
                     "-o", str(tmp_path / "p.csv")]) == 0
    v = _values(tmp_path / "p.csv", "map")
    assert v["area"] == pytest.approx(32 * 32 * 0.05 ** 2)
    # a TIFF without pixel size holds heights in px: --pixel-size-mm scales them to mm too
    assert v["Sq"] == pytest.approx(1e3 * np.std(np.arange(32) * 1e-3) * 0.05, rel=1e-5)  # µm


def test_a_constant_map_exits_1_with_the_reason_and_writes_nothing(tmp_path, capsys):
    # issue 14: a constant map used to exit 0 with Sa 3e-15 µm, Str 0.71, Std 90°; the plane fit leaves ~1e-17 mm
    flat = write_height_tiff(tmp_path / "flat.tif", np.full((96, 96), 1.25, np.float32), pixel_size_mm=0.065)
    out = tmp_path / "flat.csv"
    assert cli.main(["measure", str(flat), "--cutoff", "2", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "flat.tif" in err and "ROI 'map': height_mm has no relief" in err and "constant" in err
    assert not out.exists() and not out.with_suffix(".json").exists()
