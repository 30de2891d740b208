"""The reference-validation stage as ``skinps validate`` and the Validation dock run it (validation.workflow):
the reference scale rule, the registration options, and a run whose registration recovers a known transform."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.io.native import write_height_tiff
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.validation.errors import message_for
from napari_skinps.validation.metrics import ValidationError
from napari_skinps.validation.reference import ERROR_MAP_FLOOR_UM, error_map_limit_um, simulate_reference
from napari_skinps.validation.registration import COARSE_METHODS, ICP_METHODS
from napari_skinps.validation.workflow import (COARSE_CHOICES, ICP_CHOICES, ValidationSettings, reference_scale,
                                               run_validation)

PS, RPS = 0.05, 0.035
RSHAPE = (140, 150)


def test_reference_scale_rule():
    assert reference_scale(0.028, None) == 0.028  # the file's
    assert reference_scale(0.028, 0.035) == 0.035  # the override wins
    assert reference_scale(None, 0.035) == 0.035  # e.g. a .npy
    # the library names the setting; each front end words it (validation.errors.message_for)
    with pytest.raises(ValidationError, match="ref.npy: the reference has no pixel size; set "
                                              "reference_pixel_size_mm$") as info:
        reference_scale(None, None, source="ref.npy")
    assert info.value.setting == "reference_pixel_size_mm"
    assert message_for(info.value, {"reference_pixel_size_mm": "the 'px' box"}).endswith("set the 'px' box")
    assert message_for(info.value, {}) == str(info.value)


def test_error_map_limit_floor_and_cover():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1e-6, (50, 50))  # 0.001 µm: a perfect match
    assert error_map_limit_um(noise) == ERROR_MAP_FLOOR_UM == 2.0
    assert error_map_limit_um(noise, floor_um=0.5) == 0.5
    bump = noise.copy()
    bump[10:30, 10:30] += 0.02  # 20 µm over 16 % of the map: covered
    assert error_map_limit_um(bump) == pytest.approx(20.0)
    for top_um, limit in ((2.3, 3.0), (4.0, 4.0), (5.2, 10.0), (0.0123 * 1000, 20.0), (470.0, 500.0)):
        assert error_map_limit_um(np.full((4, 4), top_um / 1000.0), floor_um=1.0) == pytest.approx(limit)
    assert error_map_limit_um(np.full((4, 4), 0.002), floor_um=2.5) == 2.5  # below the floor: the floor itself
    assert error_map_limit_um(np.full((4, 4), np.nan)) == 2.0
    with pytest.raises(ValidationError, match="floor"):
        error_map_limit_um(noise, floor_um=0.0)


def test_settings_choices_and_register_options():
    assert set(COARSE_CHOICES) == set(COARSE_METHODS) - {"markers"} and ICP_CHOICES == tuple(ICP_METHODS)
    s = ValidationSettings()
    assert s.register_options() == {"icp": "point_to_plane", "with_scale": True, "coarse": "auto"}
    # point-to-point ICP is rigid whatever with_scale says; marker pairs replace the coarse method
    rigid = ValidationSettings(icp="point_to_point", with_scale=True)
    assert rigid.register_options(markers=(np.zeros((3, 2)),) * 2) == {"icp": "point_to_point", "with_scale": False}
    for kw, match in ((dict(coarse="sift"), "coarse must be one of auto, logpolar, sweep"),
                      (dict(icp="nearest"), "icp must be one of point_to_plane, point_to_point"),
                      (dict(reference_pixel_size_mm=-0.1), "reference_pixel_size_mm must be a positive")):
        with pytest.raises(ValidationError, match=match):
            ValidationSettings(**kw)


@pytest.fixture(scope="module")
def subject():
    h = skin_surface_for(SkinSampleSettings(shape=(200, 200), pixel_size_mm=PS, seed=4)).height_mm
    t = np.radians(12.0)
    L = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    c = np.array([(RSHAPE[1] - 1) * RPS / 2, -(RSHAPE[0] - 1) * RPS / 2])
    ref, M = simulate_reference(h, pixel_size_mm=PS, reference_pixel_size_mm=RPS, shape=RSHAPE, rotation_deg=12.0,
                                origin_mm=np.array([5.0, -5.0]) - L @ c, tilt=(0.01, 0.0), noise_mm=0.002, seed=2)
    return h, ref, M


def test_a_loaded_reference_without_pixel_size_takes_the_override(subject, tmp_path):
    h, ref, M = subject
    heights = {"ps": {"red": h}}
    with pytest.raises(ValidationError, match="no pixel size"):
        run_validation(heights, (ref, None), pixel_size_mm=PS)
    res = run_validation(heights, (ref, None), pixel_size_mm=PS, settings=ValidationSettings(
        reference_pixel_size_mm=RPS))
    reg = res.registration
    assert res.reference_pixel_size_mm == RPS and reg.converged, reg.message
    assert reg.rotation_deg == pytest.approx(12.0, abs=0.2) and reg.scale == pytest.approx(1.0, abs=0.002)
    # the truth is the same surface: what is left is the reference's 2 µm noise (resampling adds 0.1 µm without
    # noise, in quadrature: negligible)
    assert res.comparisons["ps", "red"].rms_height_mm == pytest.approx(0.002, rel=0.05)
    # the same reference from a file, its stored pixel size used: the same transform
    path = write_height_tiff(tmp_path / "ref.tif", ref, pixel_size_mm=RPS)
    again = run_validation(heights, path, pixel_size_mm=PS).registration
    np.testing.assert_allclose(again.matrix, reg.matrix, atol=1e-9)
