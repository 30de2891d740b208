"""X3P (ISO 25178-72) and PLY/STL export."""

from __future__ import annotations

import hashlib
import struct
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from napari_skinps.io.meshes import height_to_mesh, write_ply, write_stl
from napari_skinps.io.x3p import X3P_NAMESPACE, ExportError, read_x3p, write_x3p

NS = {"p": X3P_NAMESPACE}


@pytest.fixture
def height():
    rng = np.random.default_rng(3)
    h = rng.normal(scale=0.05, size=(17, 23))  # mm, float64
    h[2, 5] = np.nan
    h[10, 0:3] = np.nan
    return h


def _main(path):
    with zipfile.ZipFile(path) as zf:
        return zf.read("main.xml"), zf.read("bindata/data.bin"), zf.read("md5checksum.hex"), zf.namelist()


def _rewrite_member(src, dst, name, data):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            zout.writestr(item, data if item == name else zin.read(item))


# ---------------------------------------------------------------------------------------------- X3P
def test_x3p_round_trip_float64_with_nan(tmp_path, height):
    path = write_x3p(tmp_path / "h.x3p", height, pixel_size_mm=0.0125,
                     metadata={"subject_id": "S01", "site": "forehead", "creator": "tester"})
    h2, px, meta = read_x3p(path)
    assert h2.dtype == np.float64 and h2.shape == height.shape
    np.testing.assert_array_equal(np.isnan(h2), np.isnan(height))
    ok = np.isfinite(height)
    # mm -> m -> mm: identical to within 1 ulp (the stored metres are exactly height / 1000, see next test)
    np.testing.assert_allclose(h2[ok], height[ok], rtol=2.3e-16, atol=0)
    assert px == pytest.approx(0.0125, rel=1e-15)
    assert meta["subject_id"] == "S01" and meta["site"] == "forehead" and meta["creator"] == "tester"
    assert meta["probing_type"] == "NonContacting"


def test_x3p_main_xml_structure_metres_and_checksums(tmp_path, height):
    path = write_x3p(tmp_path / "h.x3p", height, pixel_size_mm=0.02)
    xml, data, md5file, names = _main(path)
    assert set(names) == {"main.xml", "bindata/data.bin", "md5checksum.hex"}
    root = ET.fromstring(xml)
    assert root.tag == f"{{{X3P_NAMESPACE}}}ISO5436_2"
    r1 = root.find("Record1")
    assert r1.findtext("FeatureType") == "SUR"
    for ax in ("CX", "CY"):
        assert r1.findtext(f"Axes/{ax}/AxisType") == "I"
        assert float(r1.findtext(f"Axes/{ax}/Increment")) == pytest.approx(2e-5, rel=1e-15)  # metres
    assert r1.findtext("Axes/CZ/AxisType") == "A"
    assert r1.findtext("Axes/CZ/DataType") == "D"
    assert float(r1.findtext("Axes/CZ/Increment")) == 1.0
    r2 = root.find("Record2")
    for tag in ("Date", "Creator", "Instrument/Manufacturer", "Instrument/Model", "Instrument/Serial",
                "Instrument/Version", "CalibrationDate", "ProbingSystem/Type", "ProbingSystem/Identification"):
        assert r2.findtext(tag), tag
    r3 = root.find("Record3")
    assert int(r3.findtext("MatrixDimension/SizeX")) == 23
    assert int(r3.findtext("MatrixDimension/SizeY")) == 17
    assert int(r3.findtext("MatrixDimension/SizeZ")) == 1
    assert r3.findtext("DataLink/PointDataLink") == "bindata/data.bin"
    assert r3.findtext("DataLink/MD5ChecksumPointData") == hashlib.md5(data).hexdigest()
    assert root.findtext("Record4/ChecksumFile") == "md5checksum.hex"
    assert md5file.decode().split()[0] == hashlib.md5(xml).hexdigest()
    assert md5file.decode().split()[1] == "*main.xml"
    # data: little-endian float64 metres, x fastest (C order of the (H, W) array), NaN = invalid
    z = np.frombuffer(data, "<f8").reshape(17, 23)
    np.testing.assert_array_equal(z, height / 1e3)  # bit-exact including NaN positions


def test_x3p_mask_and_float32(tmp_path, height):
    mask = np.ones(height.shape, bool)
    mask[0, :] = False
    path = write_x3p(tmp_path / "h.x3p", height, pixel_size_mm=0.01, mask=mask, data_type="F")
    xml, data, _, _ = _main(path)
    assert ET.fromstring(xml).findtext("Record1/Axes/CZ/DataType") == "F"
    assert len(data) == height.size * 4
    h2, _, _ = read_x3p(path)
    assert np.isnan(h2[0]).all()
    expect = np.where(mask, height, np.nan)
    np.testing.assert_array_equal(np.isnan(h2), np.isnan(expect))
    ok = np.isfinite(expect)
    np.testing.assert_allclose(h2[ok], expect[ok], rtol=1e-6)


def test_x3p_tampered_data_and_xml(tmp_path, height):
    path = write_x3p(tmp_path / "h.x3p", height, pixel_size_mm=0.01)
    xml, data, _, _ = _main(path)
    bad = bytearray(data)
    bad[8] ^= 0xFF
    _rewrite_member(path, tmp_path / "bad_data.x3p", "bindata/data.bin", bytes(bad))
    with pytest.raises(ExportError, match=r"MD5 checksum mismatch for bindata/data.bin"):
        read_x3p(tmp_path / "bad_data.x3p")
    _rewrite_member(path, tmp_path / "bad_xml.x3p", "main.xml", xml.replace(b"SUR", b"SUR "))
    with pytest.raises(ExportError, match=r"MD5 checksum mismatch for main.xml"):
        read_x3p(tmp_path / "bad_xml.x3p")
    assert read_x3p(tmp_path / "bad_xml.x3p", verify_checksums=False)[0].shape == height.shape
    (tmp_path / "junk.x3p").write_bytes(b"not a zip")
    with pytest.raises(ExportError, match="not a zip"):
        read_x3p(tmp_path / "junk.x3p")


def test_x3p_overwrite_refused_and_atomic(tmp_path, height):
    path = tmp_path / "h.x3p"
    write_x3p(path, height, pixel_size_mm=0.01)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        write_x3p(path, height * 2, pixel_size_mm=0.01)
    assert path.read_bytes() == before
    write_x3p(path, height * 2, pixel_size_mm=0.01, overwrite=True)
    h2, _, _ = read_x3p(path)
    ok = np.isfinite(height)
    np.testing.assert_allclose(h2[ok], 2 * height[ok], rtol=1e-15)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.x3p"]  # no temp files left


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"height_mm": np.zeros(5)}, r"2-D \(H, W\)"),
        ({"height_mm": np.zeros((0, 3))}, "must not be empty"),
        ({"height_mm": np.full((2, 2), np.inf)}, "inf"),
        ({"pixel_size_mm": 0}, "pixel_size_mm must be a positive"),
        ({"pixel_size_mm": None}, "pixel_size_mm must be a positive"),
        ({"mask": np.ones((3, 3), bool)}, "mask must have the height's shape"),
        ({"data_type": "I"}, "data_type must be 'D'"),
        ({"metadata": {"x": object()}}, "JSON-serialisable"),
        ({"metadata": {"date": "yesterday"}}, "ISO 8601"),
    ],
)
def test_x3p_bad_input(tmp_path, kwargs, match):
    args = {"height_mm": np.zeros((4, 5)), "pixel_size_mm": 0.01, **kwargs}
    with pytest.raises(ExportError, match=match):
        write_x3p(tmp_path / "x.x3p", **args)
    assert not (tmp_path / "x.x3p").exists()


# ---------------------------------------------------------------------------------------------- meshes
def test_mesh_full_grid_counts_and_frame():
    h = np.arange(12, dtype=float).reshape(3, 4)
    v, f = height_to_mesh(h, pixel_size_mm=0.5)
    assert v.shape == (12, 3) and f.shape == (2 * 2 * 3, 3)
    assert np.isfinite(v).all() and f.min() >= 0 and f.max() == 11
    # x = col * px, y = -row * px, z = height
    np.testing.assert_array_equal(v[5], [0.5, -0.5, 5.0])
    np.testing.assert_array_equal(v[11], [1.5, -1.0, 11.0])


def test_mesh_skips_nan_and_masked():
    h = np.zeros((4, 4))
    h[1, 1] = np.nan  # an interior pixel touches 6 triangles
    v, f = height_to_mesh(h, pixel_size_mm=1.0)
    assert len(f) == 18 - 6 and len(v) == 15 and np.isfinite(v).all()
    mask = np.ones((4, 4), bool)
    mask[:, 3] = False
    v, f = height_to_mesh(np.zeros((4, 4)), pixel_size_mm=1.0, mask=mask)
    assert len(v) == 12 and len(f) == 2 * 3 * 2 and v[:, 0].max() == 2.0
    v, f = height_to_mesh(np.full((3, 3), np.nan), pixel_size_mm=1.0)
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_mesh_step_subsamples():
    h = np.zeros((9, 7))
    v, f = height_to_mesh(h, pixel_size_mm=0.1, step=3)
    assert len(v) == 3 * 3 and len(f) == 2 * 2 * 2
    np.testing.assert_allclose(np.unique(v[:, 0]), [0, 0.3, 0.6])
    np.testing.assert_allclose(np.unique(v[:, 1]), [-0.6, -0.3, 0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"step": 0}, "step must be a positive integer"), ({"step": 1.5}, "step must be a positive integer"),
     ({"pixel_size_mm": -1}, "pixel_size_mm"), ({"height_mm": np.zeros((2, 2, 2))}, "2-D"),
     ({"mask": np.ones(4, bool)}, "mask must have")],
)
def test_mesh_bad_input(kwargs, match):
    args = {"height_mm": np.zeros((2, 2)), "pixel_size_mm": 1.0, **kwargs}
    with pytest.raises(ExportError, match=match):
        height_to_mesh(**args)


@pytest.fixture
def mesh():
    rng = np.random.default_rng(1)
    h = rng.normal(scale=0.03, size=(20, 30))
    h[5:8, 10:12] = np.nan
    return height_to_mesh(h, pixel_size_mm=0.02)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_reads_back_with_pyvista(tmp_path, mesh, binary):
    pv = pytest.importorskip("pyvista")
    v, f = mesh
    colors = np.random.default_rng(0).integers(0, 256, size=(len(v), 3), dtype=np.uint8)
    path = write_ply(tmp_path / "m.ply", v, f, colors=colors, binary=binary)
    poly = pv.read(path)
    assert poly.n_points == len(v) and poly.n_cells == len(f)
    np.testing.assert_allclose(poly.points, v, rtol=1e-6, atol=1e-7)  # float32
    np.testing.assert_array_equal(poly.faces.reshape(-1, 4)[:, 1:], f)
    rgb = next(poly.point_data[k] for k in poly.point_data.keys() if poly.point_data[k].shape[-1] == 3)
    np.testing.assert_array_equal(rgb, colors)


def test_ply_header_and_colour_checks(tmp_path, mesh):
    v, f = mesh
    path = write_ply(tmp_path / "m.ply", v, f, colors=np.full((len(v), 3), 0.5))
    head = path.read_bytes().split(b"end_header\n")[0].decode()
    assert "format binary_little_endian 1.0" in head and f"element vertex {len(v)}" in head
    assert "property uchar red" in head and "property list uchar int vertex_indices" in head
    with pytest.raises(ExportError, match=r"colors must be \(N, 3\)"):
        write_ply(tmp_path / "c.ply", v, f, colors=np.zeros((3, 3)))
    with pytest.raises(ExportError, match=r"float colors must lie in \[0, 1\]"):
        write_ply(tmp_path / "c.ply", v, f, colors=np.full((len(v), 3), 2.0))
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        write_ply(path, v, f)
    write_ply(path, v, f, overwrite=True)


def test_stl_reads_back_with_pyvista(tmp_path, mesh):
    pv = pytest.importorskip("pyvista")
    v, f = mesh
    path = write_stl(tmp_path / "m.stl", v, f)
    raw = path.read_bytes()
    assert len(raw) == 84 + 50 * len(f) and struct.unpack("<I", raw[80:84])[0] == len(f)
    assert not raw.startswith(b"solid")  # would make readers try ASCII STL
    poly = pv.read(path)
    assert poly.n_cells == len(f) and poly.n_points == len(v)  # the STL reader merges shared corners
    tri = poly.points[poly.faces.reshape(-1, 4)[:, 1:]]
    np.testing.assert_allclose(tri, v[f].astype(np.float32), rtol=1e-6, atol=1e-7)


def test_stl_normals_point_up_for_flat_surface(tmp_path):
    v, f = height_to_mesh(np.full((5, 6), 0.25), pixel_size_mm=0.1)
    path = write_stl(tmp_path / "flat.stl", v, f)
    rec = np.frombuffer(path.read_bytes()[84:],
                        dtype=[("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    assert len(rec) == 2 * 4 * 5
    np.testing.assert_allclose(rec["normal"], np.tile([0, 0, 1], (len(rec), 1)), atol=1e-7)
    np.testing.assert_allclose(rec["v"][..., 2], 0.25, rtol=1e-7)
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        write_stl(path, v, f)


@pytest.mark.parametrize(
    ("vertices", "faces", "match"),
    [
        (np.zeros((3, 2)), [[0, 1, 2]], r"vertices must be \(N, 3\)"),
        (np.full((3, 3), np.nan), [[0, 1, 2]], "NaN or inf"),
        (np.zeros((3, 3)), [[0, 1, 3]], "faces index vertices 0..2"),
        (np.zeros((3, 3)), [[0, 1]], r"faces must be \(M, 3\)"),
        (np.zeros((3, 3)), [[0.0, 1.0, 2.0]], "integer indices"),
    ],
)
@pytest.mark.parametrize("writer", [write_ply, write_stl])
def test_mesh_writers_bad_input(tmp_path, writer, vertices, faces, match):
    with pytest.raises(ExportError, match=match):
        writer(tmp_path / "m.out", vertices, faces)
    assert not (tmp_path / "m.out").exists()
