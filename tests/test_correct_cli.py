"""`skinps correct`: reads a reconstruction folder, writes the corrected height atomically, never overwrites."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from napari_skinps import cli
from napari_skinps.io.native import read_height_tiff
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

PS = 0.065


@pytest.fixture(scope="module")
def recon(tmp_path_factory):
    s = SkinSampleSettings(shape=(160, 160), pixel_size_mm=PS, seed=4, channels=("red", "green", "blue", "white"))
    rec = reconstruct(render_skin_sample(s), channels=("red", "green", "blue", "white"), integrator="dct")
    out = write_reconstruction(rec, tmp_path_factory.mktemp("rec") / "recon")
    return out, rec, skin_surface_for(s)


def _rms(a, b):
    return float(np.sqrt(np.nanmean(((a - np.nanmean(a)) - (b - np.nanmean(b))) ** 2)))


def test_gradient_spread_end_to_end(recon, tmp_path):
    src, rec, surf = recon
    out = tmp_path / "corr"
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--param", "path=quadratic",
                     "-o", str(out)]) == 0
    h, ps, unit = read_height_tiff(out / "height_corrected.tif")
    d, _, _ = read_height_tiff(out / "difference.tif")
    assert ps == pytest.approx(PS) and unit == "mm" and h.shape == (160, 160)
    # corrected − red (red integrated by dct), up to the constant that makes the unchanged pixels 0
    off = d - (h - rec["red"].height)
    assert np.nanstd(off) < 2e-6
    m = cv2.imread(str(out / "wrinkle_mask.png"), cv2.IMREAD_GRAYSCALE) == 0
    assert abs(float(np.nanmedian(d[m]))) < 1e-7
    # better than red against the renderer's truth, not than green (measured 0.75 × red, 1.17 × green at this
    # size and seed with the subsurface default derived from Jensen et al. 2001; 0.39 × red, 0.67 × green with the
    # per-channel fractions used until 2026-12-20): it moves red toward green, the least biased is blue
    assert _rms(h, surf.height_mm) < 0.8 * _rms(rec["red"].height, surf.height_mm)
    record = json.loads((out / "correction.json").read_text())
    assert record["method"] == "gradient_spread" and record["gradient_spread"]["path"] == "quadratic"
    assert record["integrator"] == "dct" and (out / "t.tif").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["correction.json", "difference.tif", "height_corrected.tif",
                                                       "t.tif", "wrinkle_mask.png"]


def test_default_method_is_auto_and_writes_the_corrected_height(recon, tmp_path):
    src, rec, surf = recon
    out = tmp_path / "auto"
    assert cli.main(["correct", str(src), "-o", str(out)]) == 0
    h, ps, unit = read_height_tiff(out / "height_corrected.tif")
    assert ps == pytest.approx(PS) and unit == "mm" and h.shape == (160, 160)
    record = json.loads((out / "correction.json").read_text())
    assert record["method"] == "auto" and record["auto"]["reason"]
    # never predicted worse than the least biased channel: our renderer's channels spread 22 %, more than
    # interreflection or a white specular term give on the bench and less than its subsurface blur, so no model
    # is trusted and auto keeps blue, here the best channel
    assert record["auto"]["chosen"] == "blue" and "no model is trusted" in record["auto"]["reason"]
    assert _rms(h, surf.height_mm) <= 1.001 * _rms(rec["blue"].height, surf.height_mm)


def test_segmentation_with_user_labels(recon, tmp_path):
    src, rec, surf = recon
    labels = tmp_path / "labels.png"
    cv2.imwrite(str(labels), surf.wrinkle_mask.astype(np.uint8) * 255)
    out = tmp_path / "seg"
    assert cli.main(["correct", str(src), "--method", "segmentation", "--labels", str(labels), "-o", str(out)]) == 0
    m = cv2.imread(str(out / "wrinkle_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    # default mask_growth γ = 1: every wrinkle grown by its half-width (about twice the drawn area)
    assert np.all(m[surf.wrinkle_mask]) and 1.5 < m.sum() / surf.wrinkle_mask.sum() < 3.0
    exact = tmp_path / "seg_exact"
    assert cli.main(["correct", str(src), "--method", "segmentation", "--labels", str(labels),
                     "--param", "mask_growth=0", "-o", str(exact)]) == 0
    assert np.array_equal(cv2.imread(str(exact / "wrinkle_mask.png"), cv2.IMREAD_GRAYSCALE) > 0, surf.wrinkle_mask)
    d, _, _ = read_height_tiff(out / "difference.tif")
    assert np.nanmax(np.abs(d[~m] - np.nanmedian(d[~m]))) < 1e-6    # red kept outside the wrinkles
    assert np.nanmin(d[m] - np.nanmedian(d[~m])) < -0.003            # the wrinkle got deeper (> 3 µm)


def test_refuses_to_overwrite_and_leaves_nothing_on_failure(recon, tmp_path, capsys):
    src, _, _ = recon
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "-o", str(out)]) == 1
    assert "not empty" in capsys.readouterr().err and (out / "keep.txt").read_text() == "x"
    bad = tmp_path / "bad"
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--param", "closeness=-1",
                     "-o", str(bad)]) == 1
    assert "closeness must be > 0" in capsys.readouterr().err
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--param", "bogus=1", "-o", str(bad)]) == 1
    assert "unknown parameter(s) bogus; valid: " in capsys.readouterr().err
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--param", "t_bounds=5", "-o", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "params for 'gradient_spread'" in err and "unknown" not in err
    assert not bad.exists() and not list(tmp_path.glob(".bad.*"))
    # --overwrite replaces only a previous `skinps correct` output, never another folder or an input
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--overwrite", "-o", str(out)]) == 1
    assert "not a 'skinps correct' output folder" in capsys.readouterr().err and (out / "keep.txt").exists()
    first = tmp_path / "first"
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "-o", str(first)]) == 0
    assert cli.main(["correct", str(src), "--method", "segmentation", "-o", str(first)]) == 1
    assert cli.main(["correct", str(src), "--method", "segmentation", "--overwrite", "-o", str(first)]) == 0
    assert json.loads((first / "correction.json").read_text())["method"] == "segmentation"
    assert not (first / "t.tif").exists() and not list(tmp_path.glob(".first*"))   # the old folder is gone
    assert cli.main(["correct", str(src), "--method", "segmentation", "--overwrite", "-o", str(src)]) == 1
    assert "would contain or replace the input" in capsys.readouterr().err


def test_missing_channels_and_bad_labels(tmp_path, capsys):
    s = SkinSampleSettings(shape=(48, 48), pixel_size_mm=PS, seed=1, channels=("red", "white"))
    src = write_reconstruction(reconstruct(render_skin_sample(s), channels=("red", "white")), tmp_path / "rw")
    assert cli.main(["correct", str(src), "--method", "segmentation", "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "need red, green and blue" in err and "missing green, blue" in err
    assert not (tmp_path / "o").exists()


def test_bad_labels_shape(recon, tmp_path, capsys):
    src, _, _ = recon
    labels = tmp_path / "small.png"
    cv2.imwrite(str(labels), np.zeros((10, 10), np.uint8))
    assert cli.main(["correct", str(src), "--method", "segmentation", "--labels", str(labels),
                     "-o", str(tmp_path / "o")]) == 1
    assert "expected a single-channel 160×160 image" in capsys.readouterr().err


def test_choices_from_the_registries_and_quiet(recon, tmp_path, capsys):
    from napari_skinps.interreflection.correction import CORRECTION_METHODS
    from napari_skinps.reconstruction.integration import INTEGRATORS

    src, _, _ = recon
    with pytest.raises(SystemExit):
        cli.main(["correct", str(src), "--method", "gradient_spread", "--integrator", "poisson", "-o",
                  str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert "invalid choice: 'poisson'" in err and all(name in err for name in ("auto", *INTEGRATORS))
    with pytest.raises(SystemExit):
        cli.main(["correct", str(src), "--method", "bogus", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert "invalid choice: 'bogus'" in err and all(name in err for name in CORRECTION_METHODS)
    assert cli.main(["correct", str(src), "--method", "gradient_spread", "--integrator", "fft", "-q", "-o",
                     str(tmp_path / "q")]) == 0
    out = capsys.readouterr()
    assert out.out == "" and json.loads((tmp_path / "q" / "correction.json").read_text())["integrator"] == "fft"


def test_help_shows_the_mm_spelling_only(capsys):
    with pytest.raises(SystemExit):
        cli.main(["correct", "--help"])
    text = capsys.readouterr().out
    assert "--reference-pixel-size-mm MM" in text and "--reference-pixel-size " not in text
    assert "-q, --quiet" in text
