"""Writing channel by channel (``skinps reconstruct``): the truth's normals and heights, the same files, atomic."""

import json

import numpy as np
import pytest
import tifffile

from napari_skinps.io.figures import write_figures
from napari_skinps.reconstruction import pipeline, writing
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample
from napari_skinps.validation.metrics import angular_error_deg, height_rms

OFF = dict(shadows=False, interreflection=False, subsurface=False, specular=False, noise=False)


@pytest.fixture(scope="module")
def render():
    return render_skin_sample(SkinSampleSettings(shape=(40, 400), pixel_size_mm=0.065, bit_depth=None,
                                                 channels=("red", "green", "blue"), **OFF))


def _report(folder):
    r = json.loads((folder / "report.json").read_text())
    return {k: v for k, v in r.items() if k not in ("created", "timings_s")}


def test_channel_by_channel_recovers_the_truth_and_writes_the_same_files(render, tmp_path):
    gt = render.ground_truth
    acq = render.replace(ground_truth=None)  # a real acquisition: nothing needs the full maps afterwards
    rec, out = writing.reconstruct_to_folder(acq, None, tmp_path / "a")
    for ch in ("red", "green", "blue"):
        normals = np.load(out / ch / "normals.npy")
        mask = tifffile.imread(out / ch / "n_lights.tif") >= 3
        assert np.nanmean(angular_error_deg(normals, gt.normals, mask)) < 0.5
        assert height_rms(tifffile.imread(out / ch / "height.tif"), gt.height_mm, mask, remove="piston") < 0.005
    assert (out / "height.png").is_file() and _report(out)["figures"]
    # what is kept: full masks (the summary's valid pixels), previews at the figures' 32 × 320 panel size
    assert "valid px 16000" in pipeline.summary_text(rec)
    # the in-memory path writes the same bytes (figures drawn from the same pixels) and the same report
    ref = pipeline.write_reconstruction(pipeline.reconstruct(acq), tmp_path / "b", figures=write_figures)
    names = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    for name in names:
        if name.name != "report.json":
            assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert _report(out) == _report(ref)


def test_failure_while_writing_a_channel_leaves_nothing(render, tmp_path, monkeypatch):
    calls = []

    def fail_on_second(d, res, px):
        calls.append(res.channel)
        if len(calls) == 2:
            raise OSError("disk full")
        return write_channel(d, res, px)

    write_channel = writing._write_channel
    monkeypatch.setattr(writing, "_write_channel", fail_on_second)
    with pytest.raises(OSError, match="disk full"):
        writing.reconstruct_to_folder(render.replace(ground_truth=None), None, tmp_path / "out")
    assert calls == ["red", "green"] and list(tmp_path.iterdir()) == []


def test_with_ground_truth_the_errors_and_error_figure_are_written(render, tmp_path):
    _, out = writing.reconstruct_to_folder(render, None, tmp_path / "gt")
    errors = _report(out)["errors_vs_ground_truth"]
    assert set(errors) == {"red", "green", "blue"}
    assert all(e["mean_angular_error_deg"] < 0.5 for e in errors.values())
    assert (out / "error.png").is_file()
