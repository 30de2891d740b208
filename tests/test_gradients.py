"""Normals ↔ gradients (``napari_skinps.reconstruction.gradients``): frame convention, slope clipping, no floating-point warnings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from analytic import sphere

from napari_skinps.reconstruction import photometric_stereo as ps
from napari_skinps.reconstruction.gradients import GradientError, gradients_to_normals, normals_to_gradients
from napari_skinps.reconstruction.photometric_stereo import NormalMap


def test_gradients_of_a_sphere_and_back():
    n_gt, _, mask = sphere((64, 80))  # centre (row 31.5, col 39.5), radius 28.8 px
    p, q = normals_to_gradients(n_gt, mask=mask)
    assert p.dtype == np.float32 and p.shape == mask.shape
    np.testing.assert_allclose(p[mask], (-n_gt[..., 0] / n_gt[..., 2])[mask], rtol=1e-5)
    np.testing.assert_allclose(q[mask], (-n_gt[..., 1] / n_gt[..., 2])[mask], rtol=1e-5)
    assert np.all(p[~mask] == 0) and np.all(q[~mask] == 0)
    # y up: on the upper half (small row index) the sphere falls away upward, so q = dz/dy < 0;
    # on the right half it falls away to the right, so p = dz/dx < 0
    assert q[10, 40] < 0 < q[53, 40] and p[32, 60] < 0 < p[32, 20]
    np.testing.assert_allclose(gradients_to_normals(p, q)[mask], n_gt[mask], atol=1e-6)
    nm = NormalMap(n_gt, np.ones(mask.shape), mask, np.full(mask.shape, 4), "grey")
    for a, b in zip(nm.gradients(), (p, q)):
        np.testing.assert_array_equal(a, b)


def test_gradients_are_clipped_where_nz_is_tiny():
    n = np.array([[[1.0, 0.0, 0.0], [0.0, -0.6, -0.8], [0.6, 0.0, 0.8], [0.0, 0.0, 0.0]]])
    p, q = normals_to_gradients(n, max_slope=5.0)
    np.testing.assert_allclose(p[0], [-5.0, 0.0, -0.75, 0.0], atol=1e-6)
    np.testing.assert_allclose(q[0], [0.0, 5.0, 0.0, 0.0], atol=1e-6)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(q))


def test_steep_zero_and_non_finite_normals_emit_no_warning():
    tiny, huge = 1e-30, 1e30
    n = np.array([[
        [0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [-0.6, 0.8, 0.0],  # zero / grazing / nz = 0
        [tiny, 0.0, 0.0], [0.0, -tiny, -tiny], [tiny, tiny, tiny],             # tiny (non-unit) vectors
        [huge, huge, 1.0], [huge, 0.0, huge],                                   # huge (non-unit) vectors
        [np.nan, 0.0, 1.0], [0.0, 0.0, np.nan], [np.inf, 0.0, 1.0], [0.0, 0.0, np.inf],
    ]], dtype=np.float32)
    with warnings.catch_warnings(), np.errstate(all="warn"):
        warnings.simplefilter("error")
        p, q = normals_to_gradients(n, max_slope=10.0)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(q))
    np.testing.assert_allclose(p[0], [0, 0, -10, 6, -10, 0, -1, -10 / np.sqrt(2), -1, 0, 0, 0, 0], atol=1e-5)
    np.testing.assert_allclose(q[0], [0, 0, 0, -8, 0, 10, -1, -10 / np.sqrt(2), 0, 0, 0, 0, 0], atol=1e-5)
    # every entry has |(p, q)| <= max_slope, and the input is not modified
    assert np.all(np.hypot(p, q) <= 10.0 + 1e-5) and n[0, 4, 0] == np.float32(tiny)
    one = np.array([[[0.5, 0.0, 0.0]]], np.float32)  # a single pixel: its channels are contiguous views
    normals_to_gradients(one)
    np.testing.assert_array_equal(one, [[[0.5, 0.0, 0.0]]])


def test_photometric_stereo_still_exports_the_conversions():
    assert ps.normals_to_gradients is normals_to_gradients and ps.gradients_to_normals is gradients_to_normals
    assert {"normals_to_gradients", "gradients_to_normals"} <= set(ps.__all__)


def test_gradient_errors():
    with pytest.raises(GradientError, match=r"normals must be \(H, W, 3\), got shape \(4, 3\)"):
        normals_to_gradients(np.zeros((4, 3)))
    with pytest.raises(GradientError, match=r"mask must be \(2, 2\).*\(3, 3\)"):
        normals_to_gradients(np.zeros((2, 2, 3)), mask=np.ones((3, 3), bool))
    with pytest.raises(GradientError, match=r"max_slope must be > 0, got 0"):
        normals_to_gradients(np.zeros((2, 2, 3)), max_slope=0)
    with pytest.raises(GradientError, match=r"same shape, got \(2, 2\) and \(2, 3\)"):
        gradients_to_normals(np.zeros((2, 2)), np.zeros((2, 3)))
    assert issubclass(GradientError, ValueError)
