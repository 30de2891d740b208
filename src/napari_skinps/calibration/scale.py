"""Pixel size on the skin, in mm, from a checkerboard or a ruler.

Public objects
--------------
PixelScale                      the pixel size (mm) with its spread and how it was measured.
pixel_size_from_checkerboard    from a checkerboard of known square size (OpenCV ``findChessboardCornersSB``).
pixel_size_from_ruler           from two points a known distance apart (e.g. clicked on a ruler in napari).

The camera looks straight down at the skin (orthographic model, as everywhere in the project), so one pixel
size holds over the field; the checkerboard also reports how much it varies over the board (``spread``) and
between the two axes (``anisotropy``), which reveal a tilted target or lens distortion. The checkerboard
corners are found by the sector-based detector of Duda and Frese [1]_ (OpenCV), to a fraction of a pixel.

References
----------
.. [1] A. Duda and U. Frese, "Accurate detection and localization of checkerboard corners for calibration",
       BMVC 2018.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError

__all__ = ["PixelScale", "pixel_size_from_checkerboard", "pixel_size_from_ruler"]


@dataclass(frozen=True)
class PixelScale:
    """Measured pixel size.

    Parameters
    ----------
    pixel_size_mm : float
        Side of one pixel on the target, mm.
    spread : float
        Relative robust spread of the per-square estimates (1.4826 MAD / median); 0 for a ruler.
    anisotropy : float
        Ratio of the pixel sizes along the board's two axes minus 1 (0 for a ruler).
    method : {"checkerboard", "ruler"}
    source : dict
        What it was measured from (pattern size and square size, or the two points and the distance).
    """

    pixel_size_mm: float
    spread: float
    anisotropy: float
    method: str
    source: dict

    def to_dict(self) -> dict:
        return {"pixel_size_mm": self.pixel_size_mm, "spread": self.spread, "anisotropy": self.anisotropy,
                "method": self.method, "source": dict(self.source)}


def _grey_uint8(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = img[..., :3].mean(axis=2)
    if img.ndim != 2:
        raise CalibrationError(f"image must be (H, W) or (H, W, 3), got shape {np.asarray(image).shape}")
    img = img.astype(np.float64)
    lo, hi = np.percentile(img, [0.5, 99.5])
    if not hi > lo:
        raise CalibrationError("image is uniform: no checkerboard to find")
    return np.clip((img - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)


def pixel_size_from_checkerboard(image, pattern_size, square_size_mm: float) -> PixelScale:
    """Pixel size from an image of a checkerboard.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array_like
        Any dtype; rescaled to 8 bits for the detector.
    pattern_size : (int, int)
        Inner corners (columns, rows) of the board, e.g. (9, 6) for a 10 × 7-square board.
    square_size_mm : float
        Side of one square, mm.

    Returns
    -------
    PixelScale
        ``pixel_size_mm`` = square size / median distance between neighbouring corners (pixels).

    Raises
    ------
    CalibrationError
        Board not found (names the pattern size: check it counts inner corners), bad arguments.
    """
    import cv2

    cols, rows = (int(v) for v in pattern_size)
    if cols < 2 or rows < 2:
        raise CalibrationError(f"pattern_size must be at least (2, 2) inner corners, got {pattern_size}")
    if not (np.isfinite(square_size_mm) and square_size_mm > 0):
        raise CalibrationError(f"square_size_mm must be > 0, got {square_size_mm}")
    grey = _grey_uint8(image)
    ok, corners = cv2.findChessboardCornersSB(grey, (cols, rows), flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        raise CalibrationError(f"no checkerboard with {cols}×{rows} inner corners found in the "
                               f"{grey.shape[1]}×{grey.shape[0]} image; pattern_size counts inner corners "
                               "(squares − 1) per row and column, and the whole board must be visible")
    pts = corners.reshape(rows, cols, 2).astype(np.float64)  # (x, y)
    d_row = np.linalg.norm(np.diff(pts, axis=1), axis=-1).ravel()  # along the board's rows
    d_col = np.linalg.norm(np.diff(pts, axis=0), axis=-1).ravel()
    d = np.concatenate([d_row, d_col])
    med = float(np.median(d))
    spread = float(1.4826 * np.median(np.abs(d - med)) / med)
    return PixelScale(float(square_size_mm) / med, spread, float(np.median(d_row) / np.median(d_col) - 1),
                      "checkerboard", {"pattern_size": [cols, rows], "square_size_mm": float(square_size_mm),
                                       "n_corners": int(rows * cols)})


def pixel_size_from_ruler(p0_rc, p1_rc, distance_mm: float) -> PixelScale:
    """Pixel size from two image points a known distance apart.

    Parameters
    ----------
    p0_rc, p1_rc : (2,) array_like
        The points (row, col), pixels (e.g. two clicks on ruler marks in a napari Points layer).
    distance_mm : float
        Their distance on the target, mm.

    Returns
    -------
    PixelScale
    """
    a, b = np.asarray(p0_rc, dtype=np.float64), np.asarray(p1_rc, dtype=np.float64)
    if a.shape != (2,) or b.shape != (2,) or not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise CalibrationError(f"p0_rc and p1_rc must be (row, col) points, got {a.tolist()} and {b.tolist()}")
    if not (np.isfinite(distance_mm) and distance_mm > 0):
        raise CalibrationError(f"distance_mm must be > 0, got {distance_mm}")
    px = float(np.hypot(*(b - a)))
    if px < 1.0:
        raise CalibrationError(f"the two points are {px:.2f} px apart; pick points farther apart on the ruler")
    return PixelScale(float(distance_mm) / px, 0.0, 0.0, "ruler",
                      {"p0_rc": a.tolist(), "p1_rc": b.tolist(), "distance_mm": float(distance_mm)})
