"""The measurement stage as ``skinps measure`` and the dock run it (roughness.workflow): sources, pixel size,
ROI specs, ROI-restricted detection, outputs all or none; numbers against closed-form truths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grooves import groove
from napari_skinps.errors import UsageError
from napari_skinps.io.x3p import read_x3p
from napari_skinps.roi import rectangle
from napari_skinps.roughness.measurement import (SEGMENTATION_CHOICES, MeasurementError, MeasurementSettings)
from napari_skinps.roughness.workflow import (HeightSource, MeasurementOutputs, detect_wrinkles,
                                              load_height_source, run_measurement)
from napari_skinps.wrinkles.segmentation import SegmentationError

DX, A, LAM = 0.01, 0.01, 0.25  # mm: pixel, sinusoid amplitude and wavelength
PLAIN = MeasurementSettings(cutoff_mm=None, form="none", segmentation="none", fractal_methods=())


def _sine(shape=(160, 200)):
    _, x = np.indices(shape) * DX
    return A * np.sin(2 * np.pi * x / LAM)


def test_pixel_unit_heights_are_scaled_by_the_pixel_size_override():
    # a map integrated without a pixel size holds heights in pixels: the override makes both axes mm
    src = HeightSource(_sine() / DX, None, unit="px", description="px map")
    with pytest.raises(MeasurementError, match="px map: the height map has no pixel size; pass --pixel-size-mm"):
        run_measurement(src, PLAIN)
    r = run_measurement(src, PLAIN, pixel_size_mm=DX, rois=["rect:0,0,1.59,0.99"]).report.rois[0]
    assert r["Sa"] == pytest.approx(2 * A / np.pi, rel=3e-3)  # 4 whole periods in the 1 mm: Sa = 2A/π
    assert r["n_valid"] == 160 * 100  # pixel centres 0..159 × 0..99 inside the rectangle


def test_roi_specs_and_roi_objects_select_the_same_pixels():
    src = HeightSource(_sine(), DX)
    by_spec = run_measurement(src, PLAIN, rois=["left=rect:0,0,1.59,0.99"]).report.roi("left")
    by_roi = run_measurement(src, PLAIN, rois=[rectangle(0, 0, 159, 99, name="left")]).report.roi("left")
    assert by_spec["n_valid"] == by_roi["n_valid"] == 16000 and by_spec["Sq"] == by_roi["Sq"]


def test_detection_is_restricted_to_the_rois():
    # two parallel grooves 3 mm apart; an ROI around the upper one only
    shape, px = (200, 240), 0.05
    z1, core1 = groove(shape, px, angle_deg=0.0, centre_mm=(6.0, -3.0), length_mm=8.0)
    z2, core2 = groove(shape, px, angle_deg=0.0, centre_mm=(6.0, -6.5), length_mm=8.0, tilt=(0.0, 0.0))
    src = HeightSource(z1 + z2, px)
    settings = MeasurementSettings(cutoff_mm=None, segmentation="watershed")
    both = detect_wrinkles(src, settings)
    upper = detect_wrinkles(src, settings, rois=["rect:1,0.5,4.5,11.5"])
    assert both.max() == 2 and upper.max() == 1
    assert not upper[:20].any() and not upper[91:].any()  # nothing outside rows 1..4.5 mm
    assert (upper > 0)[core1].mean() > 0.9 and not (upper > 0)[core2].any()
    with pytest.raises(SegmentationError, match="segmentation is 'none'"):
        detect_wrinkles(src, PLAIN)


def test_outputs_are_checked_first_and_written_all_or_none(tmp_path):
    src_file = tmp_path / "h.x3p"
    from napari_skinps.io.x3p import write_x3p

    write_x3p(src_file, _sine(), pixel_size_mm=DX, metadata={"subject_id": "S3"})
    outs = MeasurementOutputs(report=tmp_path / "r.csv", x3p=tmp_path / "o.x3p", mesh=tmp_path / "m.ply")
    run = run_measurement(src_file, PLAIN, outputs=outs)
    assert set(run.written) == {"csv", "json", "x3p", "mesh"} and all(p.exists() for p in run.written.values())
    back, px, md = read_x3p(tmp_path / "o.x3p")
    assert px == pytest.approx(DX) and md["subject_id"] == "S3"
    np.testing.assert_allclose(back, _sine(), atol=1e-9)
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["source"] == "h.x3p" and doc["metadata"]["subject_id"] == "S3"
    before = {p: p.stat().st_mtime_ns for p in run.written.values()}
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        run_measurement(src_file, PLAIN, outputs=outs)
    assert {p: p.stat().st_mtime_ns for p in run.written.values()} == before
    for bad, match in ((dict(mesh=tmp_path / "m.obj"), "must end in .ply or .stl"),
                       (dict(mesh_step=0), "must be a positive integer"),
                       (dict(x3p=src_file), "an output would replace the input")):
        with pytest.raises(UsageError, match=match):
            run_measurement(src_file, PLAIN, outputs=MeasurementOutputs(report=tmp_path / "s.csv", **bad))
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("method", [m for m in SEGMENTATION_CHOICES if m != "none"])
def test_every_segmentation_choice_finds_an_analytic_groove(method):
    # one Gaussian groove, 0.1 mm deep, FWHM 0.5 mm, 6 mm long at 30°: its FWHM region is the 6 mm segment with
    # round tips of radius 0.25 mm, so its centre line is 6.5 mm long
    shape, px = (160, 200), 0.05
    z, core = groove(shape, px, angle_deg=30.0, length_mm=6.0)
    _, near = groove(shape, px, angle_deg=30.0, length_mm=6.0, fwhm_mm=2.5)  # within 1.25 mm of the segment
    src = HeightSource(z, px)
    labels = detect_wrinkles(src, MeasurementSettings(cutoff_mm=None, segmentation=method))
    assert labels.max() == 1 and (labels > 0)[core].mean() > 0.9 and not (labels > 0)[~near].any()
    w = run_measurement(src, MeasurementSettings(cutoff_mm=None, segmentation=method, fractal_methods=())).report.wrinkles
    assert len(w["label"]) == 1
    assert w["orientation_deg"][0] == pytest.approx(30.0, abs=1.0)
    assert w["length_mm"][0] == pytest.approx(6.5, abs=0.25)
    assert w["max_depth_mm"][0] == pytest.approx(0.1, rel=0.01)  # the default form "plane" removes the tilt


def test_sources_and_choices():
    with pytest.raises(MeasurementError, match="segmentation must be one of watershed, .*none, got 'snake'"):
        MeasurementSettings(cutoff_mm=None, segmentation="snake")
    with pytest.raises(FileNotFoundError, match="no such file or folder"):
        load_height_source("/nonexistent/h.tif")
    with pytest.raises(UsageError, match="channel applies to reconstruction folders"):
        run_measurement(HeightSource(_sine(), DX), PLAIN, channel="red")
