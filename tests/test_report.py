"""Report CSV / JSON: schema, units, values equal to the report, privacy, atomic and non-overwriting writes."""

import csv
import json

import numpy as np
import pytest

from napari_skinps import __version__
from napari_skinps.io import report as report_mod
from napari_skinps.roughness.measurement import MeasurementSettings, measure
from napari_skinps.io.report import SCHEMA, output_paths, report_rows, write_report
from napari_skinps.roi import read_rois_json, rectangle

DX = 0.01


@pytest.fixture(scope="module")
def rep():
    _, x = np.indices((120, 200)) * DX
    z = 0.01 * np.sin(2 * np.pi * x / 0.25)
    labels = np.zeros(z.shape, np.int32)
    labels[30:34, 10:90] = 1
    labels[80:84, 120:190] = 2
    z[labels > 0] -= 0.05
    rois = [rectangle(0, 0, 1.19, 0.99, pixel_size_mm=DX, name="left"),
            rectangle(0, 1.0, 1.19, 1.99, pixel_size_mm=DX, name="right")]
    md = {"subject_id": "S017", "body_site": "forehead", "date": "2026-12-01", "notes": "Jane Doe, left side",
          "extra": {"operator": "John Smith"}}
    return measure(z, pixel_size_mm=DX, rois=rois, labels=labels, metadata=md,
                   settings=MeasurementSettings(short_cutoff_mm=0.025, cutoff_mm=0.8, segmentation="none",
                                                wrinkle_reference_cutoff_mm=0.5))


def test_csv_has_one_row_per_roi_per_number_with_units(rep, tmp_path):
    paths = write_report(rep, tmp_path / "s01.csv", source="h.tif")
    assert paths == output_paths(tmp_path / "s01.csv")
    assert paths["json"].name == "s01.json" and paths["wrinkles"].name == "s01_wrinkles.csv"
    rows = list(csv.DictReader(paths["csv"].open()))
    assert list(rows[0]) == ["roi", "group", "parameter", "value", "unit"]
    assert len(rows) == sum(len(r.values) for r in rep.rois)
    by = {(r["roi"], r["parameter"]): r for r in rows}
    # the units a researcher reads: heights µm, volumes µm³/mm² (1 mm³ = 1e9 µm³), mm², 1/cm²; lengths mm
    shown = {"mm": (1.0, "mm"), "1": (1.0, "1"), "%": (1.0, "%"), "deg": (1.0, "deg"), "px": (1.0, "px"),
             "mm2": (1.0, "mm²"), "mm3": (1.0, "mm³"), "1/cm2": (1.0, "1/cm²"), "mm3/mm2": (1e9, "µm³/mm²")}
    heights = {"Sa", "Sq", "Sp", "Sv", "Sz", "Sk", "Spk", "Svk"}
    for r in rep.rois:
        for k, v in r.values.items():
            row = by[(r.name, k)]
            factor, unit = (1e3, "µm") if k in heights else shown[r.units[k]]
            assert row["unit"] == unit and row["group"] == r.groups[k]
            assert (row["value"] == "" and np.isnan(v)) or float(row["value"]) == pytest.approx(v * factor,
                                                                                                rel=1e-15)
    assert by[("left", "Sa")]["unit"] == "µm" and by[("left", "wrinkle_density")]["unit"] == "1/cm²"
    assert by[("left", "Sal")]["unit"] == "mm" and by[("left", "area")]["unit"] == "mm²"
    assert by[("right", "wrinkle_count")]["value"] == "1.0"


def test_wrinkle_csv_lists_each_wrinkle_with_its_roi(rep, tmp_path):
    paths = write_report(rep, tmp_path / "r.csv")
    rows = list(csv.DictReader(paths["wrinkles"].open()))
    assert [(r["roi"], r["label"]) for r in rows] == [("left", "1"), ("right", "2")]
    assert float(rows[0]["length_mm"]) == pytest.approx(rep.wrinkles["length_mm"][0])
    assert "volume_mm3" in rows[0] and "rois" not in rows[0]
    # depths in µm, the column named so; the JSON keeps mm (its keys and units are the stable schema /1)
    assert float(rows[0]["max_depth_um"]) == pytest.approx(1e3 * rep.wrinkles["max_depth_mm"][0])
    assert "max_depth_mm" not in rows[0] and "mean_depth_um" in rows[0]


def test_json_has_settings_geometry_version_and_only_non_identifying_metadata(rep, tmp_path):
    paths = write_report(rep, tmp_path / "r.csv", source="h.tif")
    text = paths["json"].read_text()
    doc = json.loads(text)
    assert doc["schema"] == SCHEMA and doc["software"]["version"] == __version__ and doc["source"] == "h.tif"
    assert doc["settings"]["L_filter_cutoff_mm"] == 0.8 and doc["settings"]["S_filter_short_cutoff_mm"] == 0.025
    assert doc["settings"]["form"] == "plane" and doc["pixel_size_mm"] == DX and doc["shape"] == [120, 200]
    assert doc["metadata"] == {"subject_id": "S017", "body_site": "forehead", "date": "2026-12-01"}
    assert "Jane" not in text and "Smith" not in text
    left = doc["rois"][0]
    np.testing.assert_allclose(left["vertices_mm"], [[0, 0], [0, 0.99], [1.19, 0.99], [1.19, 0]], atol=1e-12)
    assert left["parameters"]["Sq"]["unit"] == "mm"
    assert left["parameters"]["Sq"]["value"] == rep.roi("left")["Sq"]
    assert doc["wrinkles"]["n"] == 2 and doc["wrinkles"]["units"]["length_mm"] == "mm"
    assert doc["wrinkles"]["labels"] == "given"  # the caller's labels, not the (unused) segmentation setting
    # the report's ROIs can be applied to another map
    rois = read_rois_json(paths["json"], pixel_size_mm=DX)
    np.testing.assert_allclose(rois[1].vertices_px, rep.rois[1].roi.vertices_px, atol=1e-9)


def test_nan_becomes_empty_csv_field_and_json_null(tmp_path):
    z = np.random.default_rng(0).standard_normal((40, 40)) * 0.01
    r = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, segmentation="none", form="none"))
    assert np.isnan(r.rois[0]["D_cube_counting"])  # 40 px: too few box sizes
    paths = write_report(r, tmp_path / "n.csv")
    row = [x for x in report_rows(r) if x["parameter"] == "D_cube_counting"][0]
    assert np.isnan(row["value"])
    assert ",fractal,D_cube_counting,,1" in paths["csv"].read_text()
    doc = json.loads(paths["json"].read_text())
    assert doc["rois"][0]["parameters"]["D_cube_counting"]["value"] is None
    assert "wrinkles" not in paths  # no labels -> no wrinkle CSV


def test_refuses_to_overwrite_and_leaves_nothing_half_written(rep, tmp_path, monkeypatch):
    target = tmp_path / "r.csv"
    write_report(rep, target)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        write_report(rep, target)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    write_report(rep, target, overwrite=True)
    # a failure while writing the last file: no target appears and no temporary stays behind
    calls = []

    def failing(tmp, header, rows):
        calls.append(tmp)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(tmp, header, rows)

    real = report_mod._write_csv
    monkeypatch.setattr(report_mod, "_write_csv", failing)
    out = tmp_path / "new"
    out.mkdir()
    with pytest.raises(OSError, match="disk full"):
        write_report(rep, out / "r.csv")
    assert list(out.iterdir()) == []
    with pytest.raises(report_mod.ReportError, match="must end in .csv"):
        write_report(rep, out / "r.txt")
