"""The wrinkle-depth measure of the interreflection evidence (validation.wrinkle_depth) on grooves of known depth."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.validation.metrics import ValidationError
from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths, wrinkle_depths

PS = 0.005  # mm: 1.5 mm fields, so the 2 mm form removal is nearly a constant


def _grooves(shape=(300, 300)):
    """Two straight grooves across flat skin: a flat-bottomed one 40 µm deep and a raised-cosine one 80 µm deep
    (``z = −D (1 + cos(π x / h)) / 2`` for ``|x| < h``), each labelled over its full width."""
    z = np.zeros(shape)
    lab = np.zeros(shape, int)
    z[:, 60:72] = -0.04
    lab[:, 60:72] = 1
    c, h = 200, 40
    x = np.arange(shape[1]) - c
    inside = np.abs(x) < h
    z[:, inside] = (-0.08 * (1 + np.cos(np.pi * x[inside] / h)) / 2)[None, :]
    lab[:, inside] = 2
    return z, lab


def test_flat_and_cosine_grooves_give_their_analytic_depths():
    z, lab = _grooves()
    d = wrinkle_depths(z, lab, pixel_size_mm=PS)
    # flat bottom: the depth itself; raised cosine: the 5th percentile inside lies at |x| = 0.05 h (2 px of the
    # 79 px across: 5/79 of the pixels are within), i.e. D (1 + cos(0.05 π)) / 2 = 0.99692 D
    assert d[0] == pytest.approx(0.04, rel=2e-3)
    assert d[1] == pytest.approx(0.08 * (1 + np.cos(0.05 * np.pi)) / 2, rel=3e-3)
    # a piston changes nothing (float32 relief: ~1e-7 mm of rounding)
    np.testing.assert_allclose(wrinkle_depths(z + 0.5, lab, pixel_size_mm=PS), d, rtol=1e-4)


def test_nan_pixels_small_and_missing_wrinkles():
    z, lab = _grooves()
    z[:40] = np.nan                             # invalid rows neither count nor spread
    lab[5:9, 5:9] = 3                           # 16 px: below min_pixels
    d = wrinkle_depths(z, lab, pixel_size_mm=PS, n_wrinkles=4)
    assert d.shape == (4,) and np.isnan(d[2]) and np.isnan(d[3])
    assert d[0] == pytest.approx(0.04, rel=2e-3)


def test_comparison_of_a_too_shallow_result():
    z, lab = _grooves()
    shallow = 0.6 * z                            # 60 % of the depth everywhere
    cmp = compare_wrinkle_depths(shallow, z, lab, pixel_size_mm=PS)
    assert cmp.ratio == pytest.approx(0.6, rel=1e-3)
    true_mean = np.mean([0.04, 0.08 * (1 + np.cos(0.05 * np.pi)) / 2])
    assert cmp.mean_abs_error_mm == pytest.approx(0.4 * true_mean, rel=3e-3)
    np.testing.assert_allclose(cmp.true_depth_mm, wrinkle_depths(z, lab, pixel_size_mm=PS))


def test_refuses_bad_input():
    z, lab = _grooves((50, 50))
    with pytest.raises(ValidationError, match="one shape"):
        wrinkle_depths(z, lab[:10], pixel_size_mm=PS)
    with pytest.raises(ValidationError, match="pixel_size_mm"):
        wrinkle_depths(z, lab, pixel_size_mm=0)
    with pytest.raises(ValidationError, match="inner_px < outer_px"):
        wrinkle_depths(z, lab, pixel_size_mm=PS, inner_px=3, outer_px=3)
