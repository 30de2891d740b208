"""The ``skinps`` command line: exit codes, the public output layout, and bad input that writes nothing."""

import json
import subprocess
import sys

from pathlib import Path

import numpy as np
import pytest
import tifffile

from napari_skinps.io import native as io
from napari_skinps.cli.app import main

from analytic import sphere_acquisition


@pytest.fixture
def sphere_file(tmp_path):
    return io.write_acquisition(sphere_acquisition(shape=(48, 64), n_lights=4), tmp_path / "sphere")


def test_reconstruct_writes_the_public_layout(sphere_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--integrator", "lsq", "-q"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"]["channels"] == ["red", "green", "blue"]
    assert report["height_unit"] == "mm" and report["input"]["pixel_size_mm"] == 0.1
    assert set(report["timings_s"]["red"]) == {"photometric_stereo", "integration"}
    assert report["software"]["napari-skinps"]
    truth = sphere_acquisition(shape=(48, 64)).ground_truth
    for ch in ("red", "green", "blue"):
        d = out / ch
        normals = np.load(d / "normals.npy")
        assert normals.shape == (48, 64, 3) and normals.dtype == np.float32
        height = tifffile.imread(d / "height.tif")
        assert height.dtype == np.float32 and height.shape == (48, 64)
        assert tifffile.imread(d / "albedo.tif").dtype == np.float32
        assert (d / "mask.png").is_file()
        err = report["errors_vs_ground_truth"][ch]
        assert err["mean_angular_error_deg"] < 0.02  # 16-bit exact Lambertian sphere: measured ≤ 0.0016°
        # height of the sphere cap vs truth, mm, after removing the offset: measured 0.12 % of the span
        assert err["height_rms"] < 0.005 * float(np.ptp(truth.height_mm[truth.mask]))
    assert {"albedo.png", "normals.png", "height.png", "relief.png", "error.png"} <= {p.name for p in out.iterdir()}
    assert "wrote 3 channel(s)" in capsys.readouterr().out


def test_single_channel_and_grey(sphere_file, tmp_path):
    out = tmp_path / "g"
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--channel", "grey", "--channel", "red",
                 "--integrator", "fft", "--robust", "--no-figures", "-q"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["grey", "red", "report.json"]


def test_refuses_to_overwrite_then_overwrites(sphere_file, tmp_path):
    out = tmp_path / "o"
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--no-figures", "-q"]) == 0
    stamp = (out / "report.json").read_text()
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--no-figures", "-q"]) == 1
    assert (out / "report.json").read_text() == stamp
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--no-figures", "-q", "--overwrite"]) == 0


def _bad_inputs(tmp_path):
    """(name, argv) pairs that must fail with exit code 1 and a one-line message."""
    cases = []
    cases.append(("missing file", [str(tmp_path / "nope.skinps.tif")]))
    (tmp_path / "notes.jpg").write_bytes(b"\xff\xd8")
    cases.append(("unsupported file type", [str(tmp_path / "notes.jpg")]))
    (tmp_path / "fake.skinps.tif").write_bytes(b"this is not a tiff")
    cases.append(("corrupt tiff", [str(tmp_path / "fake.skinps.tif")]))
    tifffile.imwrite(tmp_path / "plain.tif", np.zeros((8, 8), np.uint8))
    cases.append(("foreign tiff", [str(tmp_path / "plain.tif")]))
    two = sphere_acquisition(shape=(32, 32), n_lights=4)
    two = two.replace(images=two.images[:2], light_dirs=two.light_dirs[:2])
    cases.append(("two lights", [str(io.write_acquisition(two, tmp_path / "two"))]))
    flat = sphere_acquisition(shape=(32, 32), n_lights=4)
    coplanar = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    cases.append(("coplanar lights", [str(io.write_acquisition(flat.replace(light_dirs=coplanar), tmp_path / "cop"))]))
    empty = tmp_path / "empty_folder"
    empty.mkdir()
    cases.append(("empty folder", [str(empty)]))
    folder = tmp_path / "folder"
    folder.mkdir()
    import cv2

    for k in range(4):
        cv2.imwrite(str(folder / f"{k}.png"), np.full((16, 16), 100, np.uint8))
    (folder / "lights.txt").write_text("0 0 1\n0 1 1\n")
    cases.append(("lights count mismatch", [str(folder)]))
    (folder / "lights.txt").write_text("0 0 1\n0 one 1\n1 0 1\n-1 0 1\n")
    cases.append(("unparsable lights", [str(folder)]))
    uw = tmp_path / "obj.txt"
    uw.write_text("12\nobj/obj.0.png\n")
    cases.append(("uw list too short", [str(uw)]))
    ok = str(io.write_acquisition(sphere_acquisition(shape=(32, 32)), tmp_path / "ok"))
    cases.append(("channel not in acquisition", [ok, "--channel", "white"]))
    cases.append(("negative pixel size", [ok, "--pixel-size-mm", "-1"]))
    cases.append(("lights file for an own-format file", [ok, "--lights", str(folder / "lights.txt")]))
    return cases


def test_bad_inputs_fail_cleanly_and_write_nothing(tmp_path, capsys):
    for name, argv in _bad_inputs(tmp_path):
        out = tmp_path / f"out_{name.replace(' ', '_')}"
        code = main(["reconstruct", *argv, "-o", str(out), "-q"])
        err = capsys.readouterr().err.strip()
        assert code == 1, f"{name}: exit {code}"
        assert err.startswith("skinps: error:") and "\n" not in err, f"{name}: {err!r}"
        assert Path(argv[0]).name in err, f"{name}: message does not name the input: {err!r}"
        assert not out.exists(), f"{name}: output folder written"
        assert not any(p.name.endswith(".part") for p in tmp_path.iterdir()), f"{name}: temp left behind"


def test_usage_error_exit_code_2():
    with pytest.raises(SystemExit) as exc:
        main(["reconstruct", "x", "-o", "y", "--integrator", "magic"])
    assert exc.value.code == 2


def test_info_and_convert(sphere_file, tmp_path, capsys):
    assert main(["info", str(sphere_file)]) == 0
    assert "4 lights × channels red, green, blue" in capsys.readouterr().out
    out = tmp_path / "conv.skinps.tif"
    assert main(["convert", str(sphere_file), "-o", str(out), "--subject-id", "S007", "--pixel-size-mm", "0.05"]) == 0
    acq = io.read_acquisition(out)
    assert acq.metadata.subject_id == "S007" and acq.pixel_size_mm == 0.05
    assert main(["convert", str(sphere_file), "-o", str(out)]) == 1  # exists


def test_convert_refuses_names_and_replaces_an_old_files_name(sphere_file, tmp_path, capsys):
    import warnings

    from napari_skinps.acquisition import AcquisitionWarning

    for name in ("Jane Doe", "Doe, J.", "O'Brien"):
        out = tmp_path / "named.skinps.tif"
        assert main(["convert", str(sphere_file), "-o", str(out), "--subject-id", name, "-q"]) == 1
        err = capsys.readouterr().err  # the option is wrong, not the input file: the message names the option
        assert err.startswith("skinps: error: --subject-id: subject_id") and "pseudonymous code" in err
        assert str(sphere_file) not in err and not out.exists()
    # a file written before the rule holds a name: it is read with a warning, convert refuses to copy the name
    # and replaces it when --subject-id is given
    old = tmp_path / "old.skinps.tif"
    acq = io.read_acquisition(sphere_file)
    meta = acq.metadata.to_dict()
    with pytest.warns(AcquisitionWarning, match="Jane Doe"):
        stale = type(acq.metadata).from_dict({**meta, "subject_id": "Jane Doe"}, stored_in="old file")  # as read
        io.write_acquisition(acq.replace(metadata=stale), old)
        assert io.read_acquisition(old).metadata.subject_id == "Jane Doe"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AcquisitionWarning)
        assert main(["convert", str(old), "-o", str(tmp_path / "copy.skinps.tif")]) == 1
        err = capsys.readouterr().err
        assert f"{old}: subject_id 'Jane Doe'" in err and "pass --subject-id CODE to replace it" in err
        assert main(["convert", str(old), "-o", str(tmp_path / "fixed.skinps.tif"), "--subject-id", "S042"]) == 0
    assert io.read_acquisition(tmp_path / "fixed.skinps.tif").metadata.subject_id == "S042"
    assert not (tmp_path / "copy.skinps.tif").exists()


def test_quiet_on_every_command_that_prints_progress(sphere_file, tmp_path, capsys):
    assert main(["convert", str(sphere_file), "-o", str(tmp_path / "a.skinps.tif")]) == 0
    assert "[  0%] reading" in capsys.readouterr().err
    assert main(["convert", str(sphere_file), "-o", str(tmp_path / "b.skinps.tif"), "-q"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["render", "-o", str(tmp_path / "r.skinps.tif"), "--size", "16", "--no-noise", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "wrote" in captured.out


def test_console_script_runs():
    res = subprocess.run([sys.executable, "-m", "napari_skinps.cli.app", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and "napari-skinps" in res.stdout


def test_overwrite_never_deletes_inputs_or_foreign_folders(sphere_file, tmp_path, monkeypatch, capsys):
    args = [str(sphere_file), "--no-figures", "-q", "--overwrite"]
    # the output folder would be the input's own folder (contains the raw acquisition)
    assert main(["reconstruct", *args, "-o", str(sphere_file.parent)]) == 1
    assert "would contain or replace the input" in capsys.readouterr().err
    # the working folder
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert main(["reconstruct", *args, "-o", "."]) == 1
    assert "working, home or root" in capsys.readouterr().err
    # a folder with other files in it is not replaced even with --overwrite
    foreign = tmp_path / "study"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    assert main(["reconstruct", *args, "-o", str(foreign)]) == 1
    assert "not a napari-skinps output folder" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert sphere_file.is_file()
    # a previous output is replaced, leaving no temporary folders behind
    out = tmp_path / "prev"
    assert main(["reconstruct", str(sphere_file), "-o", str(out), "--no-figures", "-q"]) == 0
    assert main(["reconstruct", *args, "-o", str(out), "--channel", "red"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["red", "report.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_errors_without_traceback_and_debug_shows_it(tmp_path, capsys):
    dark = sphere_acquisition(shape=(32, 32))
    dark = dark.replace(images=np.zeros_like(dark.images))
    path = io.write_acquisition(dark, tmp_path / "dark")
    assert main(["reconstruct", str(path), "-o", str(tmp_path / "o"), "-q"]) == 1
    err = capsys.readouterr().err
    assert "dark.skinps.tif" in err and "channel red" in err and "usable lights" in err
    with pytest.raises(ValueError):
        main(["--debug", "reconstruct", str(path), "-o", str(tmp_path / "o"), "-q"])


def test_pixel_size_override_keeps_errors_in_one_unit(sphere_file, tmp_path):
    for ps, name in ((0.1, "a"), (0.2, "b")):
        assert main(["reconstruct", str(sphere_file), "-o", str(tmp_path / name), "--pixel-size-mm", str(ps),
                     "--channel", "red", "--no-figures", "-q"]) == 0
    a, b = (json.loads((tmp_path / n / "report.json").read_text())["errors_vs_ground_truth"]["red"] for n in "ab")
    # the same scene at twice the pixel size: heights and their errors double, in mm
    assert b["height_rms"] == pytest.approx(2 * a["height_rms"], rel=0.02)
    assert a["height_rms"] < 0.005


def test_demo_main_job(tmp_path, capsys):
    """`skinps demo`: the bundled sample, every channel, figures; red has the smallest height error of RGB."""
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "-q"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert sorted(report["parameters"]["channels"]) == ["blue", "green", "red", "white"]
    assert report["input"]["pixel_size_mm"] == 0.065 and report["height_unit"] == "mm"
    err = report["errors_vs_ground_truth"]
    for ch in ("red", "green", "blue", "white"):
        assert (out / ch / "height.tif").is_file()
        assert err[ch]["mean_angular_error_deg"] < 5.0
        assert err[ch]["relief_rms"] < err[ch]["relief_rms_truth"]  # better than a flat answer
    # thesis Ch. 4: red light gives the most accurate heights (measured: red 66, green 102, blue 129 µm)
    assert err["red"]["height_rms"] < err["green"]["height_rms"] < err["blue"]["height_rms"]
    assert {"albedo.png", "height.png", "relief.png", "error.png"} <= {p.name for p in out.iterdir()}
    assert "mean angular error" in capsys.readouterr().out


def test_render_writes_a_synthetic_acquisition_with_ground_truth(tmp_path, capsys):
    out = tmp_path / "patch.skinps.tif"
    assert main(["render", "-o", str(out), "--size", "64", "--field-mm", "6.4", "--seed", "3", "--bit-depth", "16",
                 "--no-interreflection", "--no-subsurface"]) == 0
    acq = io.read_acquisition(out)
    assert acq.images.shape == (4, 64, 64, 4) and acq.images.dtype == np.uint16
    assert acq.pixel_size_mm == pytest.approx(0.1)
    assert acq.ground_truth.height_mm.shape == (64, 64)
    assert main(["render", "-o", str(out), "--size", "64"]) == 1  # never overwrites
    assert main(["render", "-o", str(tmp_path / "x"), "--size", "4"]) == 1
    assert "--size 4 is too small" in capsys.readouterr().err


def test_shared_option_helpers_spell_options_alike():
    import argparse

    from napari_skinps.cli.app import add_mm_option, quiet_parent

    p = argparse.ArgumentParser(parents=[quiet_parent()])
    add_mm_option(p, "--reference-pixel-size-mm", old=("--reference-pixel-size",), help="pixel size (mm)")
    assert p.parse_args(["--reference-pixel-size", "0.028"]).reference_pixel_size_mm == 0.028  # the old spelling
    assert p.parse_args(["-q", "--reference-pixel-size-mm", "0.5"]).quiet
    text = p.format_help()
    assert "--reference-pixel-size-mm MM" in text and "--reference-pixel-size " not in text


def test_the_parser_imports_neither_scikit_image_nor_tifffile():
    # ``skinps --help`` builds the whole parser: the choices come from light modules (the work's imports are
    # inside each command's run), so it does not pay for scikit-image and tifffile
    code = ("import sys; from napari_skinps.cli.app import _parser; _parser(); "
            "print(sorted({'skimage', 'tifffile'} & {m.split('.')[0] for m in sys.modules}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]", res.stdout + res.stderr


def test_a_command_builds_only_its_own_parser():
    # ``skinps measure`` must not import the rig's or the polarisation stage's code to parse its options
    code = ("import sys; from napari_skinps.cli.app import _parser; "
            "a = _parser('measure').parse_args(['measure', 'x', '-o', 'r.csv']); print(a.command); "
            "print(sorted(m for m in sys.modules if m.startswith(('napari_skinps.hardware', "
            "'napari_skinps.polarisation', 'napari_skinps.calibration', 'napari_skinps.validation.workflow'))))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ["measure", "[]"], res.stdout + res.stderr


def test_global_options_before_the_command_still_find_it(tmp_path):
    # --debug before the command: the command is still found (its parser alone is built) and runs
    from analytic import sphere_acquisition
    from napari_skinps.io.native import write_acquisition

    path = write_acquisition(sphere_acquisition((32, 40)), tmp_path / "s.skinps.tif")
    assert main(["--debug", "info", str(path)]) == 0
    with pytest.raises(FileNotFoundError):  # --debug: the error itself, not the one-line message
        main(["--debug", "info", str(tmp_path / "missing.skinps.tif")])


def test_light_choice_tuples_are_the_registries_names():
    from napari_skinps.roughness.settings import SEGMENTATION_CHOICES
    from napari_skinps.wrinkles.segmentation import SEGMENTATION_METHODS

    assert SEGMENTATION_CHOICES == (*SEGMENTATION_METHODS, "none")


def test_ps_method_robust_beats_the_least_squares_baseline_on_the_diligent_ball(shared_data, tmp_path, capsys):
    # the published least-squares baseline on DiLiGenT "ball" (grey) is 4.10°; the pipeline's least squares
    # (with shadow and saturation rejection) measures 2.85°, the robust estimator 1.84°
    out = tmp_path / "ball"
    assert main(["reconstruct", str(shared_data / "diligent_ball"), "-o", str(out), "--channel", "grey",
                 "--ps-method", "robust", "--integrator", "dct", "--no-figures", "-q"]) == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"]["ps_method"] == "robust"
    err = report["errors_vs_ground_truth"]["grey"]["mean_angular_error_deg"]
    assert err < 4.10 and err < 2.2, f"robust grey: mean angular error {err:.3f}°"  # below lsq's 2.85° too
