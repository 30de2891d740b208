"""Fuzz harness (issue 15): mutated inputs either read or fail with a SkinpsError that has a message, never
anything else (no KeyError / TypeError / IndexError / struct.error escaping, no crash, no huge allocation).

Bounded by a fixed number of cases with fixed seeds (not by time), so every run tries the same inputs and a
failure names the case to replay: byte mutation and header-field mutation of ``.skinps.tif`` files, byte and
value mutation of the JSON inputs (ROI files, calibration files, a reconstruction's ``report.json``) and of UW
list and lights files.
"""

from __future__ import annotations

import json
import random
import warnings
from pathlib import Path

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition, AcquisitionMetadata
from napari_skinps.errors import SkinpsError
from napari_skinps.io import imagefile
from napari_skinps.io.native import load_uw_psm, read_acquisition, write_acquisition

SEED = 15
#: Values a mutated JSON field takes: every JSON type, edge numbers, wrong shapes.
VALUES = [None, "", "x", "S001", 0, 1, -1, 2, 1.5, -1e308, 1e308, True, False, [], {}, [1, 2], [[0, 0, 1]],
          [[0, 0, 1], [1, 0]], {"a": 1}, {"red": "fast"}, ["red"], "1", "images", "x" * 300, [None], [[]]]


@pytest.fixture(autouse=True)
def _bounded_memory(monkeypatch):
    """A mutated size field must be refused, not allocated: above 256 MB nothing is available here."""
    monkeypatch.setattr(imagefile, "available_memory", lambda: int(256e6))


def _check(read, path: Path, case: str) -> str:
    """Run ``read(path)``; ``"ok"`` or ``"refused"``; anything but a SkinpsError with a message fails."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # tifffile's and the reader's warnings about damaged files
            read(path)
    except SkinpsError as exc:
        assert str(exc).strip(), f"{case}: {type(exc).__name__} without a message"
        return "refused"
    except Exception as exc:  # noqa: BLE001 (what the harness exists to find)
        pytest.fail(f"{case}: {type(exc).__name__} escaped: {exc!r}"[:500])
    return "ok"


def _acquisition() -> Acquisition:
    rng = np.random.default_rng(SEED)
    images = rng.integers(0, 4096, (3, 8, 8, 3), dtype=np.uint16)
    mask = np.ones((8, 8), bool)
    mask[0] = False
    return Acquisition(images=images, channels=("red", "green", "blue"),
                       light_dirs=[[0.5, 0, 1], [0, 0.5, 1], [-0.5, 0, 1]], light_intensities=[1.0, 0.9, 1.1],
                       exposure_times_s={"red": 0.006, "green": 0.008, "blue": 0.01}, pixel_size_mm=0.05,
                       mask=mask, metadata=AcquisitionMetadata(subject_id="S001", notes="n"))


def _mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    how = rng.choice(["flip", "flip", "flip", "truncate", "insert", "zero"])
    if how == "truncate":
        return bytes(b[: rng.randrange(len(b))])
    if how == "insert":
        pos = rng.randrange(len(b))
        return bytes(b[:pos] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 16))) + b[pos:])
    if how == "zero":
        pos = rng.randrange(len(b))
        b[pos:pos + rng.randint(1, 64)] = bytes(min(64, len(b) - pos))
        return bytes(b)
    for _ in range(rng.randint(1, 8)):
        b[rng.randrange(len(b))] = rng.randrange(256)
    return bytes(b)


def test_byte_mutated_acquisitions(tmp_path):
    valid = write_acquisition(_acquisition(), tmp_path / "valid").read_bytes()
    rng, outcomes = random.Random(SEED), []
    for i in range(200):
        path = tmp_path / f"m{i}.skinps.tif"
        path.write_bytes(_mutate_bytes(valid, rng))
        outcomes.append(_check(read_acquisition, path, f"byte mutation #{i} (seed {SEED})"))
        path.unlink()
    assert outcomes.count("refused") > 20  # the mutations do hit what matters


def _header_file(path: Path, header: dict) -> Path:
    import tifffile

    images = np.arange(2 * 4 * 4 * 3, dtype=np.uint8).reshape(2, 4, 4, 3)
    with tifffile.TiffWriter(path) as tw:
        tw.write(images, photometric="minisblack", planarconfig="contig", metadata={"skinps": json.dumps(header)})
        tw.write(np.full((4, 4), 255, np.uint8), photometric="minisblack", metadata={"skinps_series": "mask"})
    return path


def _mutate_value(doc, rng: random.Random):
    """A copy of the JSON document ``doc`` with one field (at any depth) replaced, removed or added."""
    doc = json.loads(json.dumps(doc))
    node = doc
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            break
        key = rng.choice(keys)
        if isinstance(node[key], (dict, list)) and node[key] and rng.random() < 0.4:
            node = node[key]
            continue
        what = rng.random()
        if what < 0.15 and isinstance(node, dict):
            del node[key]
        elif what < 0.2 and isinstance(node, dict):
            node[f"unknown{rng.randrange(9)}"] = rng.choice(VALUES)
        else:
            node[key] = rng.choice(VALUES)
        break
    return doc


def test_header_field_mutated_acquisitions(tmp_path):
    header = {"format": "napari-skinps acquisition", "format_version": 1, "channels": ["red", "green", "blue"],
              "light_dirs": [[0, 0, 1], [0.5, 0, 1]], "light_intensities": [[1, 1, 1], [1, 1, 1]],
              "exposure_times_s": {"red": 0.006, "green": 0.008, "blue": 0.01}, "pixel_size_mm": 0.05,
              "polariser": ["none", "none"], "saturation_level": 255,
              "metadata": {"subject_id": "S001", "notes": "", "extra": {"capture": {"complete": True}}},
              "series": ["images", "mask"]}
    assert _check(read_acquisition, _header_file(tmp_path / "valid.skinps.tif", header), "valid") == "ok"
    rng, outcomes = random.Random(SEED), []
    for i in range(250):
        path = _header_file(tmp_path / f"h{i}.skinps.tif", _mutate_value(header, rng))
        outcomes.append(_check(read_acquisition, path, f"header mutation #{i} (seed {SEED})"))
        path.unlink()
    assert outcomes.count("refused") > 50 and outcomes.count("ok") > 10


def _json_inputs(tmp_path: Path) -> list:
    """(name, valid document, reader) of every JSON file a command reads."""
    from napari_skinps.calibration.file import read_calibration
    from napari_skinps.io.results import read_reconstruction
    from napari_skinps.roi import read_rois_json

    rois = {"rois": [{"name": "a", "kind": "polygon", "vertices_mm": [[0, 0], [0, 1], [1, 1]]},
                     {"name": "b", "kind": "rectangle", "vertices_px": [[0, 0], [0, 4], [4, 4], [4, 0]]}]}
    cal_path = tmp_path / "cal.json"
    from napari_skinps.calibration.file import Calibration, write_calibration
    from napari_skinps.calibration.scale import PixelScale

    scale = PixelScale(pixel_size_mm=0.05, spread=0.0, anisotropy=0.0, method="ruler", source={"mm": 10.0})
    write_calibration(Calibration(device="rig-1", channels=("red", "green", "blue"), pixel_scale=scale,
                                  light_dirs=np.array([[0.5, 0, 1], [0, 0.5, 1], [-0.5, 0, 1]])), cal_path)
    calibration = json.loads(cal_path.read_text())
    recon = tmp_path / "R"
    from napari_skinps.cli.app import main

    write_acquisition(_acquisition(), tmp_path / "acq")
    assert main(["reconstruct", str(tmp_path / "acq.skinps.tif"), "-o", str(recon), "--no-figures", "-q"]) == 0
    report = json.loads((recon / "report.json").read_text())

    def read_report(path):
        (recon / "report.json").write_bytes(path.read_bytes())
        read_reconstruction(recon)

    return [("ROI JSON", rois, lambda p: read_rois_json(p, pixel_size_mm=0.05)),
            ("calibration JSON", calibration, read_calibration), ("report.json", report, read_report)]


def test_mutated_json_inputs(tmp_path):
    for name, doc, read in _json_inputs(tmp_path):
        path = tmp_path / "input.json"
        path.write_text(json.dumps(doc))
        assert _check(read, path, f"valid {name}") == "ok"
        rng = random.Random(SEED)
        for i in range(120):
            text = json.dumps(_mutate_value(doc, rng)).encode()
            path.write_bytes(_mutate_bytes(text, rng) if i % 3 == 0 else text)
            _check(read, path, f"{name} mutation #{i} (seed {SEED})")


def test_mutated_uw_list_and_lights_files(tmp_path):
    for i in range(3):
        imagefile.write_image(tmp_path / f"im{i}.png", np.full((6, 6), 1000 * (i + 1), np.uint16))
    imagefile.write_image(tmp_path / "obj.mask.png", np.full((6, 6), 255, np.uint8))
    listing = "3\nim0.png\nim1.png\nim2.png\nobj.mask.png\n"
    lights = "3\n0.5 0 1\n0 0.5 1\n-0.5 0 1\n"
    (tmp_path / "obj.txt").write_text(listing)
    (tmp_path / "lights.txt").write_text(lights)
    assert _check(load_uw_psm, tmp_path / "obj.txt", "valid UW") == "ok"
    rng, outcomes = random.Random(SEED), []
    for i in range(150):
        target, text = (("obj.txt", listing), ("lights.txt", lights))[i % 2]
        lines = text.splitlines()
        how = rng.random()
        if how < 0.3:
            lines[rng.randrange(len(lines))] = str(rng.choice(VALUES))
        elif how < 0.5:
            del lines[rng.randrange(len(lines))]
        elif how < 0.6:
            lines.insert(rng.randrange(len(lines)), rng.choice(["99", "0", "-3", "im0.png", "a b c", "1 2"]))
        data = "\n".join(lines).encode()
        (tmp_path / target).write_bytes(_mutate_bytes(data, rng) if how >= 0.6 else data)
        outcomes.append(_check(load_uw_psm, tmp_path / "obj.txt", f"UW {target} mutation #{i} (seed {SEED})"))
        (tmp_path / "obj.txt").write_text(listing)
        (tmp_path / "lights.txt").write_text(lights)
    assert outcomes.count("refused") > 30
