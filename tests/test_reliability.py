"""Reliability defects of issue 15, each reproduced first: paths, own inputs, privacy, memory, headers, signals.

The truths are independent of the code under test: pixel values written by hand, byte sizes computed from the
declared shapes, a subprocess's exit status and the files it leaves.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from napari_skinps.acquisition import AcquisitionError, AcquisitionMetadata
from napari_skinps.io import imagefile
from napari_skinps.io.native import read_acquisition, write_acquisition

BAD = os.fsdecode(b"\xff")  # a byte that is not UTF-8: "\udcff" with surrogateescape


def _run(*argv, cwd=None, env=None):
    """``skinps ARGV`` in a subprocess (a segfault shows as a negative return code, not a dead test run)."""
    return subprocess.run([sys.executable, "-m", "napari_skinps.cli.app", *map(os.fsencode, argv)],
                          capture_output=True, cwd=cwd, env=env, timeout=300)


def _lambert_folder(folder: Path, name=lambda i: f"img{i}.png", size=24) -> None:
    """Four 16-bit PNGs of a Lambertian sinusoidal surface (period 12 px, slope ≤ 0.5) and their lights.txt."""
    folder.mkdir(parents=True)
    lights = np.array([[0.5, 0, 1], [-0.5, 0, 1], [0, 0.5, 1], [0, -0.5, 1]], float)
    lights /= np.linalg.norm(lights, axis=1, keepdims=True)
    x = np.arange(size)
    p = np.broadcast_to(0.5 * np.cos(2 * np.pi * x / 12), (size, size))  # dz/dx of 0.955 px × sin(2πx/12)
    n = np.stack([-p, np.zeros_like(p), np.ones_like(p)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    for i, light in enumerate(lights):
        imagefile.write_image(folder / name(i), np.clip(40000 * n @ light, 0, None).astype(np.uint16))
    (folder / "lights.txt").write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in lights))


# ---------------------------------------------------------------------------------------------- item 1: paths
def test_images_are_read_and_written_by_bytes_under_non_utf8_names(tmp_path):
    img = (np.arange(30 * 20 * 3, dtype=np.uint16).reshape(30, 20, 3) * 7) % 65535
    path = tmp_path / f"{BAD}.png"
    imagefile.write_image(path, img)
    assert os.fsencode(path.name) == b"\xff.png"
    back = imagefile.read_image(path)
    assert back.dtype == np.uint16 and np.array_equal(back, img)  # RGB order kept, 16 bits kept
    assert imagefile.image_header(path) == ((30, 20, 3), np.dtype(np.uint16))
    (tmp_path / "x.png").write_bytes(b"not an image")
    with pytest.raises(AcquisitionError, match="x.png: cannot decode"):
        imagefile.read_image(tmp_path / "x.png")


def test_reconstruct_a_folder_of_non_utf8_names_into_a_non_utf8_output(tmp_path):
    src = tmp_path / f"in{BAD}"
    _lambert_folder(src, name=lambda i: f"{BAD}{i}.png")
    out = tmp_path / f"out{BAD}"
    res = _run("reconstruct", src, "-o", out, "--no-figures", "-q")
    assert res.returncode == 0, res.stderr  # was -11 (SIGSEGV inside cv2.imread)
    assert (out / "white" / "mask.png").is_file() and (out / "report.json").is_file()
    assert not list(tmp_path.glob(".*part"))


# ---------------------------------------------------------------------------------------------- item 5: own inputs
@pytest.fixture(scope="module")
def recon(tmp_path_factory):
    """A reconstruction folder of the tilted Lambertian plane (written by ``skinps reconstruct``)."""
    from napari_skinps.cli.app import main

    base = tmp_path_factory.mktemp("recon")
    _lambert_folder(base / "imgs", size=48)
    assert main(["reconstruct", str(base / "imgs"), "-o", str(base / "R"), "--no-figures", "-q",
                 "--pixel-size-mm", "0.05"]) == 0
    return base


def test_measure_into_its_own_reconstruction_folder_is_refused_even_with_overwrite(recon, capsys):
    from napari_skinps.cli.app import main

    r = recon / "R"
    before = {p.name: p.read_bytes() for p in r.iterdir() if p.is_file()}
    for extra in ([], ["--overwrite"]):
        assert main(["measure", str(r), "-o", str(r / "report.csv"), "--segment", "none", "--cutoff", "0.5",
                     *extra]) == 1
        assert "inside the input folder" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in r.iterdir() if p.is_file()} == before  # report.json untouched
    # beside the folder is fine
    assert main(["measure", str(r), "-o", str(recon / "m.csv"), "--segment", "none", "--cutoff", "0.5"]) == 0


def test_no_command_writes_over_or_into_its_input(recon, tmp_path, capsys):
    from napari_skinps.cli.app import main

    imgs = recon / "imgs"
    assert main(["convert", str(imgs), "-o", str(tmp_path / "a")]) == 0
    a = tmp_path / "a.skinps.tif"
    before = a.read_bytes()
    assert main(["convert", str(a), "-o", str(a), "--overwrite", "--subject-id", "S001"]) == 1
    assert "an output would replace the input" in capsys.readouterr().err and a.read_bytes() == before
    assert main(["reconstruct", str(imgs), "-o", str(imgs / "out"), "-q"]) == 1
    assert "inside the input folder" in capsys.readouterr().err and not (imgs / "out").exists()
    assert main(["reconstruct", str(a), "-o", str(tmp_path), "-q", "--overwrite"]) == 1  # the folder holding it
    assert a.read_bytes() == before


# ---------------------------------------------------------------------------------------------- item 6: privacy
def _identifying_acquisition(recon, tmp_path) -> Path:
    from napari_skinps.io.native import load_image_folder

    acq = load_image_folder(recon / "imgs", pixel_size_mm=0.05)
    meta = AcquisitionMetadata(subject_id="S017", body_site="forehead", date="2026-01-02", device="rig-1",
                               notes="Jane Doe, born 1970-01-01, scar on the left", source="capture",
                               calibration="/home/jane.doe/rig/cal.json",
                               extra={"capture": {"operator": "Jane Doe", "complete": True},
                                      "calibration_applied": {"reference": "/home/jane.doe/rig/cal.json",
                                                              "id": "abc123"}})
    return write_acquisition(acq.replace(metadata=meta), tmp_path / "s017")


def test_derived_files_carry_ids_only_unless_provenance_is_asked_for(recon, tmp_path):
    from napari_skinps.cli.app import main
    from napari_skinps.io.x3p import read_x3p

    src = _identifying_acquisition(recon, tmp_path)
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "R"), "--no-figures", "-q"]) == 0
    report = (tmp_path / "R" / "report.json").read_text()
    assert "Jane" not in report and "jane" not in report and "/home" not in report and str(tmp_path) not in report
    doc = json.loads(report)
    assert doc["input"]["metadata"] == {"subject_id": "S017", "body_site": "forehead", "date": "2026-01-02",
                                        "device": "rig-1", "calibration": "cal.json"}
    assert doc["calibration"] == {"reference": "cal.json", "id": "abc123"}
    assert main(["measure", str(tmp_path / "R"), "-o", str(tmp_path / "m.csv"), "--segment", "none",
                 "--cutoff", "0.5", "--x3p", str(tmp_path / "m.x3p")]) == 0
    measured = (tmp_path / "m.json").read_text()
    assert "jane" not in measured.lower() and "/home" not in measured and "S017" in measured
    _h, _px, md = read_x3p(tmp_path / "m.x3p")
    assert "jane" not in json.dumps(md).lower() and md.get("subject_id") == "S017"
    # opted in: the full record, as stored
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "P"), "--no-figures", "-q",
                 "--include-provenance"]) == 0
    full = json.loads((tmp_path / "P" / "report.json").read_text())["input"]["metadata"]
    assert full["notes"].startswith("Jane Doe") and full["extra"]["capture"]["operator"] == "Jane Doe"
    assert main(["measure", str(tmp_path / "P"), "-o", str(tmp_path / "p.csv"), "--segment", "none",
                 "--cutoff", "0.5", "--include-provenance"]) == 0  # the same flag, the same meaning
    assert json.loads((tmp_path / "p.json").read_text())["metadata"]["notes"].startswith("Jane Doe")


def test_convert_refuses_a_name_as_subject_id_like_capture(recon, tmp_path, capsys):
    from napari_skinps.cli.app import main

    assert main(["convert", str(recon / "imgs"), "-o", str(tmp_path / "c"),
                 "--subject-id", "Jane Doe, born 1970-01-01"]) == 1
    err = capsys.readouterr().err
    assert "--subject-id" in err and "never a name" in err and not list(tmp_path.iterdir())
    with pytest.raises(AcquisitionError, match="never a name"):  # the rule capture applies, in the library
        AcquisitionMetadata(subject_id="Jane Doe, born 1970-01-01")


# ---------------------------------------------------------------------------------------------- item 4: memory
def _sparse_acquisition(path: Path, shape, dtype="uint16") -> Path:
    """A valid header over a sparse, uncompressed image series of ``shape`` (no pixel data on disk)."""
    import tifffile

    header = {"format": "napari-skinps acquisition", "format_version": 1, "channels": ["red", "green", "blue"],
              "light_dirs": [[0, 0, 1]] * shape[0], "metadata": {}, "series": ["images"]}
    tifffile.imwrite(path, shape=shape, dtype=dtype, photometric="minisblack", planarconfig="contig",
                     bigtiff=True, metadata={"skinps": json.dumps(header)})
    assert path.stat().st_blocks * 512 < 1e6  # sparse: the pixels are not on disk
    return path


def _png_header(path: Path, w: int, h: int, depth=16, colour=2) -> None:
    """The 8-byte signature and the IHDR chunk of a PNG declaring w × h (no image data)."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
                     + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)))


def test_info_reads_no_pixels_of_a_huge_declared_acquisition(tmp_path, capsys):
    import tracemalloc

    from napari_skinps.cli.app import main

    path = _sparse_acquisition(tmp_path / "big.skinps.tif", (4, 8000, 8000, 3))
    tracemalloc.start()
    try:
        assert main(["info", str(path)]) == 0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    out = capsys.readouterr().out
    assert "4 lights" in out and "8000×8000 px" in out and "1536 MB" in out  # 4·8000²·3·2 bytes, declared
    assert peak < 20e6  # was 1.6 GB: the whole stack read to print its shape


def test_readers_refuse_before_allocating_with_estimate_and_available(tmp_path, monkeypatch, capsys):
    import tracemalloc

    from napari_skinps.cli.app import main
    from napari_skinps.io.importers import load_image_folder

    monkeypatch.setattr(imagefile, "available_memory", lambda: int(1e9))
    path = _sparse_acquisition(tmp_path / "big.skinps.tif", (4, 8000, 8000, 3))
    tracemalloc.start()
    try:
        with pytest.raises(imagefile.InsufficientMemoryError, match=r"needs about 1\.54 GB, but only 1 GB"):
            read_acquisition(path)
        assert main(["reconstruct", str(path), "-o", str(tmp_path / "out"), "-q"]) == 1
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # 1.536 GB of images + 2 float32 stacks of one channel (2.048 GB) + 12 float32 maps per channel (9.216 GB)
    assert "needs about 12.8 GB, but only 1 GB of memory is available" in capsys.readouterr().err
    assert peak < 20e6 and not (tmp_path / "out").exists()
    folder = tmp_path / "pngs"
    folder.mkdir()
    for i in range(12):
        _png_header(folder / f"im{i:02d}.png", 20000, 20000)
    (folder / "lights.txt").write_text("0 0 1\n" * 12)
    with pytest.raises(imagefile.InsufficientMemoryError, match=r"reading 12 images .* needs about 28\.8 GB"):
        load_image_folder(folder)  # 12 · 20000² · 3 · 2 bytes, from the headers: refused at once, not after 75 s


# ---------------------------------------------------------------------------------------------- issue 14: units
def test_plain_tiff_heights_need_their_unit(tmp_path, capsys):
    import tifffile

    from napari_skinps.cli.app import main
    from napari_skinps.io.native import HeightUnitError, read_height_tiff, write_height_tiff

    x = np.arange(64) * 0.05  # mm; a sinusoid of 20 µm amplitude, 0.8 mm period, stored in µm by "another tool"
    um = np.broadcast_to(20.0 * np.sin(2 * np.pi * x / 0.8), (64, 64)).astype(np.float32)
    tifffile.imwrite(tmp_path / "profilometer.tif", um)
    with pytest.raises(HeightUnitError, match=r"profilometer.tif: .*--height-unit mm\|um\|m\|px"):
        read_height_tiff(tmp_path / "profilometer.tif")
    h, px, unit = read_height_tiff(tmp_path / "profilometer.tif", height_unit="um")
    assert unit == "mm" and px is None and np.allclose(h, um / 1000, rtol=1e-6)
    tifffile.imwrite(tmp_path / "fiji.tif", um, imagej=True, metadata={"vunit": "micron"})  # the file says it
    assert np.allclose(read_height_tiff(tmp_path / "fiji.tif")[0], um / 1000, rtol=1e-6)
    write_height_tiff(tmp_path / "ours.tif", um / 1000, pixel_size_mm=0.05)  # ours always says mm
    assert read_height_tiff(tmp_path / "ours.tif")[2] == "mm"
    # skinps measure refuses the unit-less file, then measures it in µm: Sa = mean |z| of the samples (12.57 µm;
    # 2A/π = 12.73 µm for the continuous sine); taken as mm it would be 1000× off
    args = ["measure", str(tmp_path / "profilometer.tif"), "-o", str(tmp_path / "m.csv"), "--pixel-size-mm",
            "0.05", "--segment", "none", "--form", "none", "--cutoff", "0"]
    assert main(args) == 1 and "--height-unit" in capsys.readouterr().err
    assert main([*args, "--height-unit", "um"]) == 0
    sa = json.loads((tmp_path / "m.json").read_text())["rois"][0]["parameters"]["Sa"]
    assert sa["value"] * (1000 if sa["unit"] == "mm" else 1) == pytest.approx(np.abs(um - um.mean()).mean(), rel=0.005)


# ---------------------------------------------------------------------------------------------- item 7: header
def _tiny_file(path: Path, **changes) -> Path:
    """A 2-light 4×4 RGB ``.skinps.tif`` whose header fields are replaced (``None`` value: the key removed)."""
    import tifffile

    header = {"format": "napari-skinps acquisition", "format_version": 1, "channels": ["red", "green", "blue"],
              "light_dirs": [[0, 0, 1], [0.5, 0, 1]], "metadata": {"subject_id": "S001"}, "series": ["images"]}
    for k, v in changes.items():
        header.pop(k) if v is None else header.__setitem__(k, v)
    images = np.arange(2 * 4 * 4 * 3, dtype=np.uint8).reshape(2, 4, 4, 3)
    tifffile.imwrite(path, images, photometric="minisblack", planarconfig="contig",
                     metadata={"skinps": json.dumps(header)})
    return path


@pytest.mark.parametrize("changes, field", [
    ({"format_version": "1"}, "format_version"), ({"format_version": 2}, "format_version"),
    ({"format_version": True}, "format_version"), ({"channels": None}, "channels"),
    ({"channels": "red"}, "channels"), ({"series": []}, "series"), ({"series": ["mask"]}, "series"),
    ({"metadata": ["S001"]}, "metadata"), ({"format": "other format"}, "format"), ({"format": None}, "format"),
    ({"light_dirs": [[0, 0, 1], [1, 0]]}, "light_dirs"), ({"pixel_size_mm": "0.05"}, "pixel_size_mm"),
    ({"exposure_times_s": {"red": "fast"}}, "exposure_times_s"), ({"light_intensities": [[1, 1], [1]]},
                                                                   "light_intensities"),
])
def test_header_fields_are_checked_and_named(tmp_path, changes, field):
    path = _tiny_file(tmp_path / "x.skinps.tif", **changes)
    with pytest.raises(AcquisitionError) as err:
        read_acquisition(path)
    assert f"header field '{field}'" in str(err.value) and "x.skinps.tif" in str(err.value)


def test_a_valid_header_reads_and_bad_values_are_acquisition_errors(tmp_path):
    acq = read_acquisition(_tiny_file(tmp_path / "ok.skinps.tif"))
    assert acq.images.shape == (2, 4, 4, 3) and acq.metadata.subject_id == "S001"
    for changes in ({"light_dirs": [[0, 0, 1]]}, {"metadata": {"extra": [1]}}, {"channels": ["red", "green"]}):
        with pytest.raises(AcquisitionError, match="bad.skinps.tif"):
            read_acquisition(_tiny_file(tmp_path / "bad.skinps.tif", **changes))
        (tmp_path / "bad.skinps.tif").unlink()


# ------------------------------------------------------------------------------------ item 8: signals, messages
def test_sigterm_while_writing_leaves_no_part_folder(recon, tmp_path):
    code = textwrap.dedent("""
        import os, signal, sys, time
        from napari_skinps.io import native
        def slow(*args, **kwargs):  # SIGTERM arrives while the output folder is being written
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)
        native.write_height_tiff = slow
        from napari_skinps.cli.app import main
        sys.exit(main(sys.argv[1:]))
    """)
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-c", code, "reconstruct", str(recon / "imgs"), "-o", str(out), "-q"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 143, res.stderr  # was -15: killed with .out.*.part left behind
    assert "terminated (SIGTERM); nothing was written" in res.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_disk_full_and_undecodable_text_name_the_file(recon, tmp_path, monkeypatch):
    import errno

    from napari_skinps.errors import OutputWriteError
    from napari_skinps.io import native
    from napari_skinps.io.output import output_folder

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OutputWriteError, match=r"out: cannot write \(No space left on device\)"):
        with output_folder(tmp_path / "out") as tmp:
            full(tmp)
    assert not list(tmp_path.iterdir())
    acq = native.load_image_folder(recon / "imgs")
    monkeypatch.setattr(native.tifffile, "TiffWriter", full)
    with pytest.raises(OutputWriteError, match=r"a.skinps.tif: cannot write \(No space left"):
        write_acquisition(acq, tmp_path / "a")
    assert not list(tmp_path.iterdir())
    folder = tmp_path / "imgs"
    folder.mkdir()
    for f in (recon / "imgs").iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    (folder / "lights.txt").write_bytes(b"\xff\xfe 0 0 1\n")
    with pytest.raises(AcquisitionError, match=r"lights.txt: light directions is not UTF-8 text \(byte 0"):
        native.load_image_folder(folder)


def test_count_lines_must_match(recon, tmp_path):
    from napari_skinps.io.native import load_uw_psm

    folder = tmp_path / "uw"
    folder.mkdir()
    for f in (recon / "imgs").glob("*.png"):
        (folder / f.name).write_bytes(f.read_bytes())
    names = sorted(p.name for p in folder.glob("*.png"))
    lights = (recon / "imgs" / "lights.txt").read_text()
    (folder / "lights.txt").write_text(f"4\n{lights}\n")
    (folder / "obj.txt").write_text("4\n" + "\n".join(names) + "\n")
    assert load_uw_psm(folder / "obj.txt").n_lights == 4
    for count in (99, 2):  # says 99 (or 2) for the 4 listed: refused, never silently cut or padded
        (folder / "obj.txt").write_text(f"{count}\n" + "\n".join(names) + "\n")
        with pytest.raises(AcquisitionError, match=f"obj.txt: says {count} images but lists 4"):
            load_uw_psm(folder / "obj.txt")
    (folder / "obj.txt").write_text("4\n" + "\n".join(names) + "\n")
    (folder / "lights.txt").write_text(f"99\n{lights}\n")
    with pytest.raises(AcquisitionError, match="lights.txt: says 99 light directions but holds 4"):
        load_uw_psm(folder / "obj.txt")


def test_sigterm_during_a_capture_keeps_the_frames_as_incomplete(tmp_path):
    code = textwrap.dedent("""
        import os, signal, sys
        from napari_skinps.hardware import sequence
        take = sequence._Sequence.take
        def take_then_term(self, index, *args):  # SIGTERM arrives after the 5th frame
            take(self, index, *args)
            if index == 4:
                os.kill(os.getpid(), signal.SIGTERM)
        sequence._Sequence.take = take_then_term
        from napari_skinps.cli.app import main
        sys.exit(main(sys.argv[1:]))
    """)
    out = tmp_path / "cap"
    res = subprocess.run([sys.executable, "-c", code, "capture", "--simulate", "--subject-id", "S5", "--size", "32",
                          "-q", "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 143, res.stderr  # was -15: killed, the frames lost
    assert "terminated (SIGTERM)" in res.stderr and "5 of 12 frames taken" in res.stderr
    assert not (tmp_path / "cap.skinps.tif").exists() and (tmp_path / "cap.incomplete.skinps.tif").is_file()
    assert read_acquisition(tmp_path / "cap.incomplete.skinps.tif", allow_incomplete=True).n_lights == 4


def test_an_x3p_declaring_a_huge_grid_is_refused_before_reading(tmp_path):
    import re
    import zipfile

    from napari_skinps.io.x3p import read_x3p, write_x3p

    write_x3p(tmp_path / "s.x3p", np.zeros((4, 5)), pixel_size_mm=0.01)
    with zipfile.ZipFile(tmp_path / "s.x3p") as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    xml = members["main.xml"].decode()
    xml = re.sub(r"<SizeX>\d+</SizeX>", "<SizeX>200000</SizeX>", xml)
    members["main.xml"] = re.sub(r"<SizeY>\d+</SizeY>", "<SizeY>100000</SizeY>", xml).encode()
    with zipfile.ZipFile(tmp_path / "big.x3p", "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    # 2e10 float64 points: 8 bytes + 24 bytes of working copies each = 640 GB, refused from the XML alone
    with pytest.raises(imagefile.InsufficientMemoryError, match=r"200000×100000 points needs about 640 GB"):
        read_x3p(tmp_path / "big.x3p", verify_checksums=False)


def test_library_reconstruct_refuses_a_job_that_does_not_fit(monkeypatch):
    """The dock and library callers get the same check as the CLI: an acquisition already in memory whose
    working arrays (2 float32 stacks of one channel + 12 float32 maps per channel) exceed what is available."""
    from napari_skinps.reconstruction.pipeline import reconstruct
    from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample

    acq = render_skin_sample(SkinSampleSettings(shape=(64, 64), pixel_size_mm=0.1, seed=1))
    k, h, w = acq.images.shape[:3]
    need = 2 * k * h * w * 4 + 12 * 3 * h * w * 4  # red, green, blue
    monkeypatch.setattr(imagefile, "_ALWAYS_AVAILABLE", 0)
    monkeypatch.setattr(imagefile, "available_memory", lambda: need - 1)
    with pytest.raises(imagefile.InsufficientMemoryError, match=r"reconstructing .* 64×64 px × 3 channel"):
        reconstruct(acq, channels=("red", "green", "blue"))
    monkeypatch.setattr(imagefile, "available_memory", lambda: need + 1)
    rec = reconstruct(acq, channels=("red", "green", "blue"))
    assert rec.channels == ("red", "green", "blue")
