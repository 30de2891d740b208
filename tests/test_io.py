
import cv2
import numpy as np
import pytest

from napari_skinps.io import native as io
from napari_skinps.acquisition import AcquisitionError, AcquisitionMetadata

from analytic import sphere_acquisition


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_own_format_round_trip_is_lossless(tmp_path, dtype):
    acq = sphere_acquisition(dtype=dtype)
    acq = acq.replace(light_intensities=np.linspace(0.5, 2, 12).reshape(4, 3),
                      exposure_times_s={"red": 0.01, "green": 0.02, "blue": 0.04},
                      polariser=("parallel", "crossed", "none", "none"),
                      metadata=AcquisitionMetadata(subject_id="S042", body_site="forehead", date="2026-12-14",
                                                   device="rig-1", notes="after treatment", extra={"skin_type": "III"}))
    path = io.write_acquisition(acq, tmp_path / "s042")
    assert path.name == "s042.skinps.tif"
    back = io.read_acquisition(path)
    assert back.images.dtype == acq.images.dtype
    np.testing.assert_array_equal(back.images, acq.images)
    np.testing.assert_array_equal(back.mask, acq.mask)
    np.testing.assert_allclose(back.light_dirs, acq.light_dirs, rtol=0, atol=0)
    np.testing.assert_allclose(back.light_intensities, acq.light_intensities)
    assert back.exposure_times_s == acq.exposure_times_s
    assert back.polariser == acq.polariser
    assert back.metadata == acq.metadata
    assert back.pixel_size_mm == acq.pixel_size_mm and back.channels == acq.channels
    np.testing.assert_array_equal(back.ground_truth.normals, acq.ground_truth.normals)
    np.testing.assert_array_equal(back.ground_truth.height_mm, acq.ground_truth.height_mm)


def test_a_raw_capture_is_never_overwritten(tmp_path):
    acq = sphere_acquisition()
    raw = acq.replace(metadata=AcquisitionMetadata(subject_id="S1", extra={"capture": {"complete": True}}))
    path = io.write_acquisition(raw, tmp_path / "raw")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="raw capture; it is never overwritten"):
        io.write_acquisition(acq, path, overwrite=True)
    assert path.read_bytes() == before
    copy = raw.replace(metadata=AcquisitionMetadata(
        subject_id="S1", extra={"capture": {"complete": True}, "attached_calibration": {"id": "x"}}))
    attached = io.write_acquisition(copy, tmp_path / "attached")
    io.write_acquisition(copy, attached, overwrite=True)  # a derived copy of a capture may be replaced
    derived = io.write_acquisition(acq, tmp_path / "derived")
    io.write_acquisition(acq.replace(metadata=AcquisitionMetadata(subject_id="S2")), derived, overwrite=True)
    assert io.read_acquisition(derived).metadata.subject_id == "S2"  # a derived file may be replaced


def test_single_channel_round_trip(tmp_path):
    acq = sphere_acquisition()
    red = acq.replace(images=acq.images[..., :1], channels=("red",), light_intensities=None)
    back = io.read_acquisition(io.write_acquisition(red, tmp_path / "red"))
    assert back.channels == ("red",) and back.images.shape == red.images.shape
    np.testing.assert_array_equal(back.images, red.images)


def test_write_never_overwrites_and_leaves_no_temp_files(tmp_path):
    acq = sphere_acquisition()
    path = io.write_acquisition(acq, tmp_path / "a.skinps.tif")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        io.write_acquisition(acq.replace(pixel_size_mm=0.2), path)
    assert path.read_bytes() == before
    io.write_acquisition(acq.replace(pixel_size_mm=0.2), path, overwrite=True)
    assert io.read_acquisition(path).pixel_size_mm == 0.2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.skinps.tif"]


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    acq = sphere_acquisition()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(io.tifffile.TiffWriter, "write", boom)
    with pytest.raises(OSError, match="disk full"):
        io.write_acquisition(acq, tmp_path / "b")
    assert list(tmp_path.iterdir()) == []


def test_read_rejects_foreign_and_truncated_files(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "plain.tif", np.zeros((4, 4), np.uint8))
    with pytest.raises(AcquisitionError, match="not a napari-skinps acquisition"):
        io.read_acquisition(tmp_path / "plain.tif")
    good = io.write_acquisition(sphere_acquisition(), tmp_path / "c")
    data = good.read_bytes()
    (tmp_path / "trunc.skinps.tif").write_bytes(data[: len(data) // 3])
    with pytest.raises(AcquisitionError, match="trunc.skinps.tif"):
        io.read_acquisition(tmp_path / "trunc.skinps.tif")
    with pytest.raises(FileNotFoundError):
        io.read_acquisition(tmp_path / "missing.skinps.tif")


def test_diligent_importer_keeps_16_bits(shared_data):
    acq = io.load_diligent(shared_data / "diligent_ball")
    assert acq.images.shape == (96, 512, 612, 3) and acq.images.dtype == np.uint16
    assert acq.images.max() > 255  # 16 bits kept
    assert acq.light_intensities.shape == (96, 3)
    assert acq.ground_truth.normals.shape == (512, 612, 3)
    assert acq.mask.sum() > 10000
    # cv2 reads BGR: the importer must give RGB. Image 001 as read by cv2, reversed, equals our red..blue.
    raw = cv2.imread(str(shared_data / "diligent_ball" / "001.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(acq.images[0], raw[..., ::-1])
    # true normals at the mask centre point toward the camera
    ys, xs = np.nonzero(acq.mask)
    n = acq.ground_truth.normals[int(ys.mean()), int(xs.mean())]
    assert n[2] > 0.95


def test_uw_importer(shared_data):
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "gray.txt")
    assert acq.n_lights == 12 and acq.images.dtype == np.uint8 and acq.channels == ("red", "green", "blue")
    assert acq.mask.shape == (340, 512) and acq.mask.sum() > 20000
    assert np.allclose(np.linalg.norm(acq.light_dirs, axis=1), 1)


def test_image_folder_importer_and_dispatch(tmp_path):
    acq = sphere_acquisition(dtype=np.uint16)
    for k in range(acq.n_lights):
        cv2.imwrite(str(tmp_path / f"img_{k:02d}.png"), acq.images[k][..., ::-1])
    cv2.imwrite(str(tmp_path / "mask.png"), acq.mask.astype(np.uint8) * 255)
    np.savetxt(tmp_path / "lights.txt", acq.light_dirs)
    assert io.detect_format(tmp_path) == "folder"
    back = io.load_acquisition(tmp_path, pixel_size_mm=0.1)
    np.testing.assert_array_equal(back.images, acq.images)
    np.testing.assert_array_equal(back.mask, acq.mask)
    assert back.pixel_size_mm == 0.1
    (tmp_path / "lights.txt").write_text("0 0 1\n")
    with pytest.raises(AcquisitionError, match="1 light directions for 4 images"):
        io.load_image_folder(tmp_path)


def test_detect_format_errors(tmp_path):
    (tmp_path / "x.jpg").write_bytes(b"")
    with pytest.raises(AcquisitionError, match="unsupported file type"):
        io.detect_format(tmp_path / "x.jpg")
    with pytest.raises(FileNotFoundError):
        io.detect_format(tmp_path / "nothing")


def test_image_folder_sorts_numbers_numerically(tmp_path):
    acq = sphere_acquisition(n_lights=12, dtype=np.uint16)
    for k in range(12):  # names 0 … 11 without zero padding: text order would put 10, 11 after 1
        cv2.imwrite(str(tmp_path / f"obj.{k}.png"), acq.images[k][..., ::-1])
    np.savetxt(tmp_path / "lights.txt", acq.light_dirs)
    back = io.load_image_folder(tmp_path)
    np.testing.assert_array_equal(back.images, acq.images)
    assert back.metadata.extra["files"][:3] == ["obj.0.png", "obj.1.png", "obj.2.png"]


def test_importers_do_not_take_subject_ids_from_folder_names(tmp_path, shared_data):
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "gray.txt")
    assert acq.metadata.subject_id == ""  # folder names may hold a person's name
    assert "/" not in acq.metadata.source  # no absolute paths in files we write


@pytest.mark.parametrize("compress", [False, True])
def test_height_tiff_round_trip_uncompressed_and_zlib(tmp_path, compress):
    """Uncompressed (the default) and zlib files (written by earlier versions) read back bit for bit, NaN kept,
    with the pixel size in the resolution tags that other readers use (10 / 0.05 mm = 200 px per cm)."""
    import tifffile

    z = np.linspace(-0.1, 0.1, 24 * 32, dtype=np.float32).reshape(24, 32)
    z[0, :3] = np.nan
    path = io.write_height_tiff(tmp_path / "h.tif", z, pixel_size_mm=0.05, compress=compress)
    back, px, unit = io.read_height_tiff(path)
    assert np.array_equal(back, z, equal_nan=True) and px == 0.05 and unit == "mm"
    with tifffile.TiffFile(path) as tf:
        page = tf.pages[0]
        assert (page.compression == tifffile.COMPRESSION.ADOBE_DEFLATE) == compress
        assert page.tags["XResolution"].value == (200, 1) and page.tags["ResolutionUnit"].value == 3
