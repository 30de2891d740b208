"""Validation measures against values known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.validation.metrics import (
    HEIGHT_REMOVALS,
    AngularErrorSummary,
    ValidationError,
    angular_error_deg,
    height_error,
    height_rms,
    summarise_angular_error,
)


def tilted(angle_deg, shape=(5, 6), axis="x"):
    """Normals all tilted from +z by ``angle_deg`` about the given axis."""
    a = np.radians(angle_deg)
    n = np.zeros(shape + (3,))
    n[..., 2] = np.cos(a)
    n[..., 1 if axis == "x" else 0] = np.sin(a)
    return n


@pytest.mark.parametrize("angle", [0.0, 0.01, 1.0, 10.0, 90.0, 135.0, 180.0])
def test_angular_error_of_a_known_rotation(angle):
    e = angular_error_deg(tilted(angle), tilted(0.0))
    assert e.dtype == np.float32 and e.shape == (5, 6)
    np.testing.assert_allclose(e, angle, atol=1e-4)


def test_angular_error_is_accurate_at_small_angles_and_ignores_length():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(4, 4, 3))
    scaled = n * rng.uniform(0.1, 10, size=(4, 4, 1))  # same directions, other lengths
    np.testing.assert_allclose(angular_error_deg(n, scaled), 0.0, atol=1e-5)
    np.testing.assert_allclose(angular_error_deg(tilted(1e-3, axis="y"), tilted(0.0)), 1e-3, rtol=1e-3)


def test_angular_error_mask_and_undefined_pixels_are_nan():
    a, b = tilted(5.0), tilted(0.0)
    a[0, 0] = 0.0  # zero normal: undefined
    b[1, 1] = np.nan
    mask = np.ones((5, 6), bool)
    mask[4] = False
    e = angular_error_deg(a, b, mask)
    assert np.isnan(e[0, 0]) and np.isnan(e[1, 1]) and np.all(np.isnan(e[4]))
    assert np.isfinite(e).sum() == 30 - 6 - 2
    np.testing.assert_allclose(e[np.isfinite(e)], 5.0, atol=1e-4)


def test_summary_of_known_values():
    e = np.array([[1.0, 2.0, np.nan], [3.0, 4.0, 100.0]])
    mask = np.array([[True, True, True], [True, True, False]])
    s = summarise_angular_error(e, mask)
    assert isinstance(s, AngularErrorSummary)
    assert s.n_pixels == 4
    np.testing.assert_allclose([s.mean_deg, s.median_deg, s.max_deg, s.rms_deg], [2.5, 2.5, 4.0, np.sqrt(7.5)])
    assert s.as_dict()["max_deg"] == 4.0
    assert summarise_angular_error(e).max_deg == 100.0


def test_height_error_piston_and_plane():
    rows, cols = np.indices((20, 30), dtype=np.float64)
    rng = np.random.default_rng(2)
    truth = rng.normal(size=(20, 30))
    plane = 3.0 + 0.2 * cols - 0.1 * rows
    # a pure offset: removed by "piston"
    np.testing.assert_allclose(height_error(truth + 7.5, truth), 0.0, atol=1e-5)
    assert height_rms(truth + 7.5, truth, remove="none") == pytest.approx(7.5)
    # a tilt: "plane" removes it, "piston" leaves the tilt minus its mean
    np.testing.assert_allclose(height_error(truth + plane, truth, remove="plane"), 0.0, atol=1e-5)
    tilt = plane - plane.mean()
    assert height_rms(truth + plane, truth) == pytest.approx(np.sqrt(np.mean(tilt**2)), rel=1e-5)
    # mask and NaN: excluded from the fit and NaN in the map
    h = truth + 1.0
    h[0, 0] = np.nan
    mask = np.ones((20, 30), bool)
    mask[:, :5] = False
    d = height_error(h, truth, mask)
    assert d.dtype == np.float32 and np.isnan(d[0, 0]) and np.all(np.isnan(d[:, :5]))
    np.testing.assert_allclose(d[np.isfinite(d)], 0.0, atol=1e-5)


def test_height_rms_of_known_residual():
    a = np.zeros((2, 2))
    b = np.array([[1.0, -1.0], [1.0, -1.0]])  # zero mean: piston removes nothing
    assert height_rms(a, b) == pytest.approx(1.0)
    assert set(HEIGHT_REMOVALS) == {"none", "piston", "plane"}


@pytest.mark.parametrize("func, args, kwargs, match", [
    (angular_error_deg, (np.zeros((4, 4, 3)), np.zeros((4, 5, 3))), {}, r"normals_gt must be \(4, 4, 3\).*\(4, 5, 3\)"),
    (angular_error_deg, (np.zeros((4, 3)), np.zeros((4, 3))), {}, r"normals must be \(H, W, 3\), got shape \(4, 3\)"),
    (angular_error_deg, (np.zeros((4, 4, 3)), np.zeros((4, 4, 3)), np.ones((3, 3), bool)), {},
     r"mask must be \(4, 4\)"),
    (summarise_angular_error, (np.full((2, 2), np.nan),), {}, r"no finite value"),
    (height_error, (np.zeros((3, 3)), np.zeros((3, 4))), {}, r"height_gt must be \(3, 3\).*\(3, 4\)"),
    (height_error, (np.zeros(3), np.zeros(3)), {}, r"height must be \(H, W\), got shape \(3,\)"),
    (height_error, (np.zeros((3, 3)), np.zeros((3, 3))), {"remove": "tilt"}, r"remove='tilt' is unknown.*'plane'"),
    (height_rms, (np.full((3, 3), np.nan), np.zeros((3, 3))), {}, r"no finite pixel in common"),
], ids=["normals shape mismatch", "normals not 3D", "mask shape", "empty summary", "height shape mismatch",
        "height 1D", "unknown removal", "no common pixel"])
def test_errors(func, args, kwargs, match):
    with pytest.raises(ValidationError, match=match):
        func(*args, **kwargs)
    assert issubclass(ValidationError, ValueError)
