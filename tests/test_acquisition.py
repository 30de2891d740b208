import dataclasses

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition, AcquisitionError, AcquisitionMetadata, AcquisitionWarning

from analytic import ring_lights, sphere_acquisition


def _imgs(k=4, h=8, w=9, c=3, dtype=np.uint8):
    return np.random.default_rng(0).integers(1, 200, size=(k, h, w, c)).astype(dtype)


def test_valid_acquisition_normalises_lights_and_is_read_only():
    lights = ring_lights(4) * 3.0
    acq = Acquisition(_imgs(), ("red", "green", "blue"), lights, pixel_size_mm=0.065)
    np.testing.assert_allclose(np.linalg.norm(acq.light_dirs, axis=1), 1.0, atol=1e-12)
    assert acq.shape == (8, 9) and acq.n_lights == 4
    assert acq.available_channels == ("red", "green", "blue", "grey")
    assert acq.saturation_level == 255.0
    with pytest.raises(ValueError):
        acq.images[0, 0, 0, 0] = 3


def test_normalised_stack_divides_by_intensity_and_exposure():
    imgs = np.full((4, 5, 6, 2), 100, np.uint16)
    inten = np.array([[1, 2], [2, 4], [4, 8], [0.5, 1]])
    acq = Acquisition(imgs, ("red", "green"), ring_lights(4), light_intensities=inten,
                      exposure_times_s={"red": 0.01, "green": 0.02})
    red = acq.normalised_stack("red")
    np.testing.assert_allclose(red[:, 0, 0], 100 / (inten[:, 0] * 0.01), rtol=1e-6)
    green = acq.normalised_stack("green")
    np.testing.assert_allclose(green[:, 2, 3], 100 / (inten[:, 1] * 0.02), rtol=1e-6)
    assert red.dtype == np.float32 and red.shape == (4, 5, 6)


def test_grey_is_bt709_weighted():
    acq = sphere_acquisition()
    grey = acq.normalised_stack("grey")
    expect = (0.2126 * acq.normalised_stack("red") + 0.7152 * acq.normalised_stack("green")
              + 0.0722 * acq.normalised_stack("blue"))
    np.testing.assert_allclose(grey, expect, rtol=1e-6)


def test_saturated_mask():
    imgs = _imgs()
    imgs[1, 2, 3, 0] = 255
    acq = Acquisition(imgs, ("red", "green", "blue"), ring_lights(4))
    sat = acq.saturated("red")
    assert sat[1, 2, 3] and sat.sum() == 1


@pytest.mark.parametrize("kwargs, match", [
    ({"images": np.zeros((4, 8, 9, 3, 1), np.uint8)}, r"\(K lights, H, W, C channels\)"),
    ({"images": np.zeros((4, 8, 9, 3), np.int32)}, "dtype int32 is not supported"),
    ({"images": np.full((4, 8, 9, 3), np.nan, np.float32)}, "NaN or inf"),
    ({"channels": ("red", "green")}, "lists 2 names"),
    ({"channels": ("red", "green", "purple")}, "unknown channel"),
    ({"channels": ("red", "red", "blue")}, "repeated"),
    ({"light_dirs": np.ones((3, 3))}, r"light_dirs must be \(4, 3\)"),
    ({"light_dirs": np.zeros((4, 3))}, "zero vectors"),
    ({"light_intensities": np.ones(5)}, "light_intensities must be"),
    ({"light_intensities": -np.ones(4)}, "> 0"),
    ({"exposure_times_s": {"red": 0.0}}, "must be finite and > 0"),
    ({"exposure_times_s": {"white": 0.1}}, "not in"),
    ({"pixel_size_mm": -1}, "pixel_size_mm"),
    ({"mask": np.ones((3, 3), bool)}, "mask must be"),
    ({"mask": np.zeros((8, 9), bool)}, "selects no pixel"),
    ({"polariser": ("parallel",) * 3}, "one state per light"),
    ({"polariser": "sideways"}, "unknown polariser"),
])
def test_invalid_acquisitions_raise_clear_errors(kwargs, match):
    base = {"images": _imgs(), "channels": ("red", "green", "blue"), "light_dirs": ring_lights(4)}
    base.update(kwargs)
    with pytest.raises(AcquisitionError, match=match):
        Acquisition(**base)


def test_metadata_round_trip_keeps_unknown_keys_in_extra():
    meta = AcquisitionMetadata.from_dict({"subject_id": "S01", "body_site": "forehead", "skin_type": "II"})
    assert meta.subject_id == "S01" and meta.extra == {"skin_type": "II"}
    assert AcquisitionMetadata.from_dict(meta.to_dict()) == meta


@pytest.mark.parametrize("name", ["Jane Doe", "Doe, J.", "O'Brien", "Müller", "-S1", ".hidden", "S" * 33,
                                  "S01\n", "S01/2"])
def test_subject_ids_that_could_be_names_are_refused(name):
    with pytest.raises(AcquisitionError, match=r"subject_id .* pseudonymous code .*never a name"):
        AcquisitionMetadata(subject_id=name)
    with pytest.raises(AcquisitionError, match="subject_id"):
        AcquisitionMetadata.from_dict({"subject_id": name})
    ok = AcquisitionMetadata(subject_id="S017")
    with pytest.raises(AcquisitionError, match="subject_id"):
        dataclasses.replace(ok, subject_id=name)
    with pytest.raises(AcquisitionError, match="subject_id"):  # the importers' path: a dict as metadata
        Acquisition(images=_imgs(), channels=("red", "green", "blue"), light_dirs=ring_lights(4),
                    metadata={"subject_id": name})


@pytest.mark.parametrize("code", ["", "S017", "TEST-01", "SYNTH-0001", "s1.left_2", "P" * 32, "0042"])
def test_pseudonymous_subject_ids_are_accepted(code):
    assert AcquisitionMetadata(subject_id=code).subject_id == code
    assert AcquisitionMetadata.from_dict({"subject_id": code}).subject_id == code


def test_a_stored_name_is_read_with_a_warning_naming_the_file():
    with pytest.warns(AcquisitionWarning, match=r"old\.skinps\.tif: subject_id 'Jane Doe'.*--subject-id CODE"):
        meta = AcquisitionMetadata.from_dict({"subject_id": "Jane Doe", "body_site": "cheek"},
                                             stored_in="old.skinps.tif")
    assert meta.subject_id == "Jane Doe" and meta.body_site == "cheek"  # read as stored
    assert meta.subject_id_problem() and "_stored_subject_id" not in meta.to_dict()  # the file format stays
    fixed = dataclasses.replace(meta, subject_id="S9")  # how convert replaces it
    assert fixed.subject_id == "S9" and fixed.subject_id_problem() is None
    # derived copies of the old file (calibrated, separated) keep its ID; any other new ID is still checked
    copy = dataclasses.replace(meta, body_site="forehead")
    assert copy.subject_id == "Jane Doe" and copy.body_site == "forehead"
    with pytest.raises(AcquisitionError, match="subject_id 'John Smith'"):
        dataclasses.replace(meta, subject_id="John Smith")
    with pytest.raises(AcquisitionError, match="subject_id 'Jane Doe'"):
        dataclasses.replace(fixed, subject_id="Jane Doe")  # once replaced, the old ID is a new name
    with pytest.raises(AcquisitionError, match="subject_id 'Jane Doe'"):
        AcquisitionMetadata(**meta.to_dict())  # rebuilt from its fields, it is new metadata


def test_resolve_channels():
    acq = sphere_acquisition()
    assert acq.resolve_channels("all") == ("red", "green", "blue")
    assert acq.resolve_channels(["grey", "red"]) == ("grey", "red")
    with pytest.raises(AcquisitionError, match="available"):
        acq.resolve_channels("white")
