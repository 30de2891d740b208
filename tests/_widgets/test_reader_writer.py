"""Reader, writers and sample data through napari's own entry points (real viewer, npe2 plugin)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import tifffile

from napari_skinps._napari.reader import display_name, get_reader, is_diligent_folder
from napari_skinps._napari.writer import write_height
from napari_skinps.io.native import detect_format, read_acquisition, read_height_tiff
from napari_skinps._napari.layers import ACQUISITION_KEY


def test_viewer_open_reads_layers_with_mm_scale(make_napari_viewer, sphere_file, sphere_acq):
    viewer = make_napari_viewer()
    viewer.open(sphere_file, plugin="napari-skinps")
    names = [ly.name for ly in viewer.layers]
    assert names == ["TEST-01 red", "TEST-01 green", "TEST-01 blue", "TEST-01 mask", "TEST-01 true height",
                     "TEST-01 true normals"]
    red = viewer.layers["TEST-01 red"]
    assert red.data.shape == (4, 64, 80) and tuple(red.scale) == pytest.approx((1, 0.1, 0.1))
    assert red.colormap.name == "red"
    np.testing.assert_array_equal(red.data, sphere_acq.images[..., 0])
    assert viewer.layers["TEST-01 green"].metadata[ACQUISITION_KEY].n_lights == 4
    mask = viewer.layers["TEST-01 mask"]
    assert type(mask).__name__ == "Labels" and tuple(mask.scale) == pytest.approx((0.1, 0.1))
    np.testing.assert_array_equal(mask.data > 0, sphere_acq.mask)
    # physical units on every axis (issue 16 item 8), so the viewer's world is in mm
    for layer in viewer.layers:
        assert {str(u) for u in layer.units} == {"millimeter"}, layer.name
    assert {str(u) for u in viewer.layers.extent.units} == {"millimeter"}


def test_reader_declines_what_it_cannot_read(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello\n3\n")
    plain = tmp_path / "plain"
    plain.mkdir()
    listfile = tmp_path / "obj.txt"
    listfile.write_text("12\nobj.0.png\n")
    diligent = tmp_path / "ballPNG"
    diligent.mkdir()
    (diligent / "filenames.txt").write_text("001.png\n")
    (diligent / "light_directions.txt").write_text("0 0 1\n")
    image = tmp_path / "photo.png"
    image.write_bytes(b"\x89PNG")
    assert get_reader(str(notes)) is None
    assert get_reader(str(plain)) is None  # detect_format: "folder"; loadable, but not claimed by the reader
    assert get_reader(str(image)) is None  # detect_format raises: unsupported file type
    assert get_reader(str(tmp_path / "missing")) is None  # detect_format raises FileNotFoundError
    assert get_reader(str(tmp_path / "missing.skinps.tif")) is None
    assert get_reader([str(listfile), str(notes)]) is None
    assert callable(get_reader(str(listfile)))
    assert callable(get_reader(str(diligent)))
    assert is_diligent_folder(diligent) and detect_format(diligent) == "diligent"
    assert not is_diligent_folder(plain) and not is_diligent_folder(tmp_path / "missing")


def test_layer_names_come_from_the_subject_id_else_the_path(sphere_acq):
    anonymous = sphere_acq.replace(metadata=dataclasses.replace(sphere_acq.metadata, subject_id=""))
    assert display_name(sphere_acq, "/data/x.skinps.tif") == "TEST-01"
    assert display_name(anonymous, "/data/scan3.skinps.tif") == "scan3"
    assert display_name(anonymous, "/data/scan3.SKINPS.TIFF") == "scan3"
    assert display_name(anonymous, "/data/ballPNG") == "ballPNG"
    assert display_name(anonymous, "/data/psm/gray.txt") == "gray"


def test_acquisition_writer_round_trips_with_painted_mask(make_napari_viewer, sphere_file, sphere_acq,
                                                          tmp_path):
    viewer = make_napari_viewer()
    viewer.open(sphere_file, plugin="napari-skinps")
    mask = viewer.layers["TEST-01 mask"]
    mask.data[:, :10] = 0  # "paint" part of the mask away
    out = tmp_path / "saved.skinps.tif"
    layers = [viewer.layers[n] for n in ("TEST-01 red", "TEST-01 green", "TEST-01 blue", "TEST-01 mask")]
    written = _save(viewer, out, layers)
    assert written == [str(out)]
    back = read_acquisition(out)
    np.testing.assert_array_equal(back.images, sphere_acq.images)
    np.testing.assert_allclose(back.light_dirs, sphere_acq.light_dirs)
    assert back.pixel_size_mm == 0.1 and back.channels == ("red", "green", "blue")
    expected = sphere_acq.mask.copy()
    expected[:, :10] = False
    np.testing.assert_array_equal(back.mask, expected)
    with pytest.raises(FileExistsError):  # raw acquisitions are never overwritten
        _save(viewer, out, layers)


def _save(viewer, path, layers):
    from napari.plugins.io import save_layers

    return save_layers(str(path), layers, plugin="napari-skinps")


def test_height_writer_writes_float32_with_pixel_size(make_napari_viewer, tmp_path):
    viewer = make_napari_viewer()
    height = np.linspace(-0.1, 0.1, 30 * 40, dtype=np.float32).reshape(30, 40)
    height[0, 0] = np.nan
    layer = viewer.add_image(height, name="height red", scale=(0.05, 0.05),
                             metadata={"skinps_kind": "height", "skinps_channel": "red", "unit": "mm",
                                       "pixel_size_mm": 0.05})
    out = tmp_path / "height_red.tif"
    assert _save(viewer, out, [layer]) == [str(out)]
    back, px, unit = read_height_tiff(out)
    assert back.dtype == np.float32 and px == 0.05 and unit == "mm"
    np.testing.assert_array_equal(back, height)  # NaN included
    with tifffile.TiffFile(out) as tf:
        assert tf.shaped_metadata[0]["channel"] == "red"
        xres = tf.pages[0].tags["XResolution"].value
        yres = tf.pages[0].tags["YResolution"].value
        assert tf.pages[0].tags["ResolutionUnit"].value == 3  # centimetre
    assert xres[0] / xres[1] == pytest.approx(200.0) and yres[0] / yres[1] == pytest.approx(200.0)  # 0.05 mm

    # napari asked "replace?" before calling the writer, so a second save replaces the file
    layer.data = -height
    assert _save(viewer, out, [layer]) == [str(out)]
    np.testing.assert_array_equal(read_height_tiff(out)[0], -height)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["height_red.tif"]  # no temporary file left


def test_height_writer_is_atomic(tmp_path, monkeypatch):
    import napari_skinps.io.native as io

    out = tmp_path / "height.tif"
    height = np.arange(12, dtype=np.float32).reshape(3, 4)
    meta = {"metadata": {"skinps_kind": "height", "unit": "px"}}
    assert write_height(str(out), height, meta) == [str(out)]
    before = out.read_bytes()

    def broken_imwrite(path, *args, **kwargs):
        with open(path, "wb") as f:
            f.write(b"II*\0 truncated")
        raise OSError("disk full")

    monkeypatch.setattr(io.tifffile, "imwrite", broken_imwrite)
    with pytest.raises(OSError, match="disk full"):
        write_height(str(out), height + 1, meta)
    assert out.read_bytes() == before  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["height.tif"]
    monkeypatch.undo()
    back, px, unit = read_height_tiff(out)
    np.testing.assert_array_equal(back, height)
    assert px is None and unit == "px"


@pytest.mark.filterwarnings("ignore:Plugin 'napari-skinps' tried to save layers")
def test_writer_refuses_layers_without_acquisition(make_napari_viewer, tmp_path):
    viewer = make_napari_viewer()
    layer = viewer.add_image(np.zeros((3, 8, 8), np.uint8))
    with pytest.warns(UserWarning, match="holds a napari-skinps acquisition"):
        assert _save(viewer, tmp_path / "x.skinps.tif", [layer]) == []
    assert not (tmp_path / "x.skinps.tif").exists()


def test_sample_data_command_opens_layers(make_napari_viewer, monkeypatch, sphere_acq):
    import napari_skinps.synthetic.sample as sample

    # the bundled 1000 × 1000 sample is exercised by the screenshot test; here only the wiring
    monkeypatch.setattr(sample, "load_sample", lambda: sphere_acq)
    viewer = make_napari_viewer()
    viewer.open_sample("napari-skinps", "skin_forehead")
    assert "TEST-01 red" in viewer.layers
    assert viewer.layers["TEST-01 red"].metadata[ACQUISITION_KEY] is sphere_acq


def test_reader_claims_the_shared_datasets_and_opens_uw(make_napari_viewer, shared_data):
    uw = shared_data / "uw_psmimages"
    assert callable(get_reader(str(shared_data / "diligent_ball")))  # has filenames.txt + light_directions.txt
    assert get_reader(str(shared_data / "diligent_ball" / "filenames.txt")) is None
    assert callable(get_reader(str(uw / "gray.txt")))
    assert get_reader(str(uw / "lights.txt")) is None  # count line, then x y z: the lights, not a list
    assert get_reader(str(uw)) is None
    viewer = make_napari_viewer()
    viewer.open(uw / "gray.txt", plugin="napari-skinps")
    assert [ly.name for ly in viewer.layers] == ["gray red", "gray green", "gray blue", "gray mask"]
    assert viewer.layers["gray red"].data.shape == (12, 340, 512)
    assert tuple(viewer.layers["gray red"].scale) == (1, 1, 1)  # no pixel size in the UW set
