"""Pixel size from a rendered checkerboard of known square size (rotated, blurred, noisy) and from a ruler."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.scale import pixel_size_from_checkerboard, pixel_size_from_ruler


def checkerboard(squares=(10, 7), square_px=17.3, angle_deg=7.0, shape=(200, 256), *, noise=0.02, seed=0):
    """Anti-aliased image of a board of squares (columns, rows) with square_px-pixel squares, rotated."""
    ss = 4
    cols, rows = squares
    board = ((np.indices((rows, cols)).sum(axis=0) % 2) * 0.8 + 0.1).astype(np.float32)
    tex = cv2.resize(board, None, fx=64, fy=64, interpolation=cv2.INTER_NEAREST)  # 64 texels per square
    h, w = shape
    centre = np.array([w, h]) * ss / 2
    k = square_px * ss / 64
    rot = cv2.getRotationMatrix2D((cols * 32.0, rows * 32.0), angle_deg, k)
    rot[:, 2] += centre - np.array([cols * 32.0, rows * 32.0])
    big = cv2.warpAffine(tex, rot, (w * ss, h * ss), flags=cv2.INTER_LINEAR, borderValue=0.5)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return img + np.random.default_rng(seed).normal(0, noise, img.shape)


@pytest.mark.parametrize("square_px, angle", [(17.3, 7.0), (12.5, -20.0)])
def test_checkerboard_pixel_size(square_px, angle):
    img = checkerboard(square_px=square_px, angle_deg=angle)
    scale = pixel_size_from_checkerboard(img, (9, 6), square_size_mm=2.0)
    # Measured relative error: 0.008 % (17.3 px squares, 7°), 0.12 % (12.5 px, -20°).
    assert scale.pixel_size_mm == pytest.approx(2.0 / square_px, rel=0.002)
    assert scale.spread < 0.01 and abs(scale.anisotropy) < 0.005
    assert scale.method == "checkerboard" and scale.source["pattern_size"] == [9, 6]


def test_checkerboard_in_colour_and_uint8():
    img = checkerboard()
    rgb = np.round(np.clip(np.stack([img, 0.8 * img, 0.6 * img], -1), 0, 1) * 255).astype(np.uint8)
    scale = pixel_size_from_checkerboard(rgb, (9, 6), square_size_mm=1.0)
    assert scale.pixel_size_mm == pytest.approx(1.0 / 17.3, rel=0.003)


def test_checkerboard_not_found_names_the_pattern():
    with pytest.raises(CalibrationError, match=r"no checkerboard with 8×6 inner corners .* counts inner corners"):
        pixel_size_from_checkerboard(checkerboard(), (8, 6), square_size_mm=2.0)  # the board has 9 × 6
    with pytest.raises(CalibrationError, match="image is uniform"):
        pixel_size_from_checkerboard(np.zeros((50, 50)), (9, 6), square_size_mm=2.0)
    with pytest.raises(CalibrationError, match="square_size_mm must be > 0"):
        pixel_size_from_checkerboard(checkerboard(), (9, 6), square_size_mm=0)


def test_ruler():
    scale = pixel_size_from_ruler((10.0, 20.0), (40.0, 60.0), 5.0)  # 50 px apart
    assert scale.pixel_size_mm == pytest.approx(0.1) and scale.method == "ruler"
    with pytest.raises(CalibrationError, match="pick points farther apart"):
        pixel_size_from_ruler((10.0, 20.0), (10.2, 20.0), 5.0)
    with pytest.raises(CalibrationError, match="distance_mm must be > 0"):
        pixel_size_from_ruler((0, 0), (10, 0), -1.0)
