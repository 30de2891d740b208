"""``skinps validate``: one subject and study mode, end to end on a rendered, reconstructed skin patch."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from napari_skinps import cli
from napari_skinps.io.native import read_height_tiff, write_height_tiff
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.validation.reference import simulate_reference
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample

PS, RPS = 0.05, 0.035


def reference_of(gt, rotation_deg, centre=(4.8, -4.8), shape=(120, 120)):
    t = np.radians(rotation_deg)
    L = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    c = np.array([(shape[1] - 1) * RPS / 2, -(shape[0] - 1) * RPS / 2])
    ref, _ = simulate_reference(gt, pixel_size_mm=PS, reference_pixel_size_mm=RPS, shape=shape,
                                rotation_deg=rotation_deg, origin_mm=np.array(centre) - L @ c, tilt=(0.01, 0.0),
                                noise_mm=0.002, seed=3)
    return ref


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A rendered 192 × 192 px skin patch (all effects on) reconstructed in 4 channels + PRIMOS-like references."""
    root = tmp_path_factory.mktemp("validate")
    acq = render_skin_sample(SkinSampleSettings(shape=(192, 192), pixel_size_mm=PS, seed=2))
    rec = reconstruct(acq, channels="all")
    write_reconstruction(rec, root / "recon", figures=None)
    gt = acq.ground_truth.height_mm
    for name, rot in (("ref10.tif", 10.0), ("ref_m25.tif", -25.0)):
        write_height_tiff(root / name, reference_of(gt, rot), pixel_size_mm=RPS)
    corrected = 0.5 * (rec["red"].height + rec["green"].height)
    write_height_tiff(root / "corr.tif", corrected, pixel_size_mm=PS)
    return root


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_validate_one_subject(study, capsys):
    out = study / "out1"
    code = cli.main(["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(out),
                     "--corrected", f"mean_rg={study / 'corr.tif'}", "-q"])
    assert code == 0, capsys.readouterr().err
    reg = json.loads((out / "registration.json").read_text())["registration"]
    assert reg["converged"] and abs(reg["rotation_deg"] - 10.0) < 0.2 and abs(reg["scale"] - 1) < 0.01
    rows = read_csv(out / "validation.csv")
    assert [(r["method"], r["channel"]) for r in rows] == [("ps", c) for c in ("red", "green", "blue", "white")] + \
        [("mean_rg", "corrected")]
    for r in rows:  # the CSV value is the RMS of the written error map
        err, px, unit = read_height_tiff(out / "errors" / f"{r['method']}_{r['channel']}_height_error_mm.tif")
        assert px == pytest.approx(RPS) and unit == "mm" and err.shape == (120, 120)
        assert float(r["rms_height_mm"]) == pytest.approx(np.sqrt(np.nanmean(err.astype(np.float64) ** 2)), rel=1e-5)
        assert 0.001 < float(r["rms_height_mm"]) < 0.02  # a few µm: PS of a 9.6 mm patch against the truth
        nerr, _, _ = read_height_tiff(out / "errors" / f"{r['method']}_{r['channel']}_normal_error.tif")
        assert float(r["l2_normal_error"]) == pytest.approx(np.nanmean(nerr), rel=1e-4)
    md = (out / "validation.md").read_text()
    assert "| Group | | red | green | blue | white | mean_rg |" in md
    assert "RMS height error (µm)" in capsys.readouterr().out


def test_validate_study(study, capsys):
    manifest = study / "study.csv"
    manifest.write_text("subject_id,group,recon_dir,reference\nS1,light,recon,ref10.tif\nS2,light,recon,ref_m25.tif\n"
                        "S3,dark,recon,ref10.tif\n")
    out = study / "study_out"
    assert cli.main(["validate", "--study", str(manifest), "-o", str(out), "--channel", "red",
                     "--channel", "blue", "-q"]) == 0, capsys.readouterr().err
    subjects = read_csv(out / "study_subjects.csv")
    assert len(subjects) == 6 and {r["subject_id"] for r in subjects} == {"S1", "S2", "S3"}
    summary = {(r["group"], r["channel"]): r for r in read_csv(out / "study_summary.csv")}
    light_red = [float(r["rms_height_mm"]) for r in subjects if r["group"] == "light" and r["channel"] == "red"]
    assert float(summary[("light", "red")]["rms_height_mm_mean"]) == pytest.approx(np.mean(light_red))
    assert float(summary[("light", "red")]["rms_height_mm_sd"]) == pytest.approx(np.std(light_red, ddof=1))
    assert summary[("dark", "red")]["rms_height_mm_sd"] == "nan"  # one subject: no SD
    regs = json.loads((out / "registrations.json").read_text())
    assert abs(regs["S2"]["rotation_deg"] + 25.0) < 0.35   # measured 0.28° off with the issue-13 subsurface default
    md = (out / "study_tables.md").read_text()
    assert "| light | Mean |" in md and "| dark | Mean |" in md and "l2-norm normal error" in md
    s2_red = next(float(r["rms_height_mm"]) for r in subjects if r["subject_id"] == "S2" and r["channel"] == "red")
    assert f"| S2 | light | {s2_red * 1000:.2f} |" in md  # the per-subject table (thesis Table 4.1)


def test_validate_errors_leave_no_output(study, capsys):
    np.save(study / "ref.npy", np.zeros((50, 50)))
    out = study / "bad"
    assert cli.main(["validate", str(study / "recon"), str(study / "ref.npy"), "-o", str(out)]) == 1
    assert "has no pixel size" in capsys.readouterr().err and not out.exists()
    # in study mode the manifest's column is named too, with the subject
    (study / "nopx.csv").write_text("subject_id,group,recon_dir,reference\nS9,a,recon,ref.npy\n")
    assert cli.main(["validate", "--study", str(study / "nopx.csv"), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "subject S9:" in err and "set --reference-pixel-size-mm MM (or a reference_pixel_size_mm column in the " \
        "manifest)" in err and not out.exists()
    # a reference of another surface: the registration does not converge → exit 1, nothing written
    other = render_skin_sample(SkinSampleSettings(shape=(192, 192), pixel_size_mm=PS, seed=9, noise=False))
    write_height_tiff(study / "other.tif", reference_of(other.ground_truth.height_mm, 10.0), pixel_size_mm=RPS)
    assert cli.main(["validate", str(study / "recon"), str(study / "other.tif"), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "did not converge" in err and not out.exists()
    assert not list(study.glob(".bad.*"))  # no temporary folder left behind
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(out), "-q",
                     "--method", "spread"]) == 1
    assert "--method spread: unknown" in capsys.readouterr().err
    (study / "exists").mkdir()
    (study / "exists" / "keep.txt").write_text("x")
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(study / "exists"),
                     "-q"]) == 1
    assert "not empty" in capsys.readouterr().err and (study / "exists" / "keep.txt").read_text() == "x"
    # --overwrite replaces only a previous validate output: never a folder holding inputs or other files
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(study / "exists"),
                     "-q", "--overwrite"]) == 1
    assert "not a 'skinps validate' output" in capsys.readouterr().err
    assert (study / "exists" / "keep.txt").read_text() == "x"
    before = sorted(p.name for p in study.iterdir())
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(study), "-q",
                     "--overwrite"]) == 1
    assert "would contain or replace the input" in capsys.readouterr().err
    assert sorted(p.name for p in study.iterdir()) == before


def test_overwrite_replaces_a_previous_validation(study, capsys):
    out = study / "again"
    args = ["validate", str(study / "recon"), str(study / "ref10.tif"), "-o", str(out), "-q"]
    assert cli.main(args) == 0
    first = (out / "validation.csv").read_text()
    assert cli.main(args) == 1 and "not empty" in capsys.readouterr().err
    assert cli.main([*args, "--overwrite"]) == 0
    assert (out / "validation.csv").read_text() == first  # same inputs, same table


def test_reference_pixel_size_option_supplies_a_npy_scale(study, capsys):
    ref, px = read_height_tiff(study / "ref10.tif")[:2]
    np.save(study / "ref10.npy", ref)  # the same reference without its pixel size
    out = study / "npy"
    # without it: the command's own flag in the message
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.npy"), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "no pixel size; set --reference-pixel-size-mm MM" in err and "dock" not in err and not out.exists()
    assert cli.main(["validate", str(study / "recon"), str(study / "ref10.npy"), "-o", str(out), "-q",
                     "--channel", "red", "--reference-pixel-size-mm", str(RPS)]) == 0, capsys.readouterr().err
    reg = json.loads((out / "registration.json").read_text())["registration"]
    assert reg["rotation_deg"] == pytest.approx(10.0, abs=0.2)  # the reference was simulated rotated by 10°
    _, err_px, _ = read_height_tiff(out / "errors" / "ps_red_height_error_mm.tif")
    assert err_px == pytest.approx(RPS)


def test_plain_reference_tiff_needs_its_height_unit(study, capsys):
    """Issue 14/15: a profilometer export (a plain float TIFF in µm, no unit, no pixel size) is refused until
    --height-unit says its unit, then compared in mm: the registration finds the simulated 10° rotation."""
    import tifffile

    ref = read_height_tiff(study / "ref10.tif")[0]
    tifffile.imwrite(study / "plain_um.tif", (ref * 1000.0).astype(np.float32))  # µm, no metadata
    out = study / "plain"
    args = ["validate", str(study / "recon"), str(study / "plain_um.tif"), "-o", str(out), "-q", "--channel", "red",
            "--reference-pixel-size-mm", str(RPS)]
    assert cli.main(args) == 1
    err = capsys.readouterr().err
    assert "plain_um.tif" in err and "--height-unit" in err and not out.exists()
    assert cli.main(args + ["--height-unit", "um"]) == 0, capsys.readouterr().err
    reg = json.loads((out / "registration.json").read_text())["registration"]
    assert reg["rotation_deg"] == pytest.approx(10.0, abs=0.35) and abs(reg["scale"] - 1) < 0.01
    row = [r for r in read_csv(out / "validation.csv") if r["channel"] == "red"][0]
    with_mm = [r for r in read_csv(study / "out1" / "validation.csv") if r["channel"] == "red"]
    if with_mm:  # the same reference in mm gives the same error (the µm file was converted, not taken as mm)
        key = next(k for k in row if "rms" in k.lower())
        assert float(row[key]) == pytest.approx(float(with_mm[0][key]), rel=0.05)
