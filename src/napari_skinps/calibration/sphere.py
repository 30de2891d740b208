"""A sphere in the image: its silhouette fitted by a circle, and its surface normals (for the light calibration).

Public objects
--------------
SphereFit         centre and radius (pixels) of a sphere's silhouette, with the fit's residual.
fit_sphere_mask   sub-pixel least-squares circle fit to the boundary of a sphere's mask.
sphere_normals    (H, W, 3) unit normals of a fitted sphere (orthographic camera).
VIEW              the view direction (0, 0, 1) of the orthographic camera.

Frame: x right (column), y up (row decreasing), z toward the camera; the camera is orthographic, so the view
direction is v = (0, 0, 1) everywhere. Image positions are (row, column) in pixels, pixel centres at integer
coordinates.

Method
------
The sphere's silhouette is a circle: its centre (c_row, c_col) and radius R come from a total-least-squares
circle fit [1]_ to the mask's iso-contour at level 0.5 (sub-pixel, marching squares [2]_). At an image point
(row, col) on the sphere the normal is n = (x, y, sqrt(1 - x² - y²)) with x = (col - c_col) / R,
y = -(row - c_row) / R.

References
----------
.. [1] W. Gander, G. H. Golub and R. Strebel, "Least-squares fitting of circles and ellipses", BIT 34(4),
       558-578 (1994). :doi:`10.1007/BF01934268`
.. [2] W. E. Lorensen and H. E. Cline, "Marching cubes: a high resolution 3D surface construction algorithm",
       SIGGRAPH 1987, 163-169. :doi:`10.1145/37402.37422`
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage import measure

from .errors import CalibrationError

__all__ = ["MAX_AREA_MISMATCH", "MAX_CIRCLE_RMS", "VIEW", "SphereFit", "fit_sphere_mask", "sphere_normals"]

#: A mask whose boundary departs from the fitted circle by more than this RMS, relative to R, is not a sphere.
MAX_CIRCLE_RMS = 0.02
#: ... or whose area differs from pi R² by more than this fraction (a ring, a crescent, several blobs).
MAX_AREA_MISMATCH = 0.05
#: View direction of the orthographic camera, camera frame.
VIEW = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SphereFit:
    """Silhouette of a sphere in the image, orthographic camera.

    Parameters
    ----------
    centre_rc : (2,) float ndarray
        Centre (row, column), pixels, sub-pixel.
    radius_px : float
        Radius, pixels.
    rms_px : float
        RMS distance of the boundary points from the fitted circle, pixels.
    n_points : int
        Number of boundary points fitted.
    """

    centre_rc: np.ndarray
    radius_px: float
    rms_px: float
    n_points: int

    def normal_at(self, rc) -> np.ndarray:
        """(..., 3) unit normals at image points ``rc`` (..., 2) = (row, column); error outside the circle."""
        rc = np.asarray(rc, dtype=np.float64)
        x = (rc[..., 1] - self.centre_rc[1]) / self.radius_px
        y = -(rc[..., 0] - self.centre_rc[0]) / self.radius_px
        rho2 = x * x + y * y
        if np.any(rho2 >= 1):
            raise CalibrationError(f"points {rc[rho2 >= 1].tolist()} lie outside the sphere (centre "
                                   f"{self.centre_rc.tolist()}, radius {self.radius_px:.2f} px)")
        return np.stack([x, y, np.sqrt(1 - rho2)], axis=-1)


def fit_sphere_mask(mask, *, level: float = 0.5) -> SphereFit:
    """Centre and radius of a sphere from its silhouette mask, by a least-squares circle fit to its boundary.

    Parameters
    ----------
    mask : (H, W) array_like, bool or float in [0, 1]
        The sphere's silhouette. A fractional (anti-aliased, coverage) mask gives the boundary to a fraction
        of a pixel; a boolean one to about a quarter pixel.
    level : float
        Iso-level of the boundary (:func:`skimage.measure.find_contours`, linear interpolation between pixel
        centres): 0.5 is the edge for a coverage mask and halfway between inside and outside pixels for a
        boolean one.

    Returns
    -------
    SphereFit
        Centre (row, column) and radius in pixels, RMS residual of the boundary.

    Raises
    ------
    CalibrationError
        Empty or full mask, fewer than 10 boundary points, a boundary that is not a circle (RMS residual
        > :data:`MAX_CIRCLE_RMS` × R, or mask area differing from pi R² by more than :data:`MAX_AREA_MISMATCH`).

    Notes
    -----
    The mask is padded by one pixel so that a sphere touching the image border still has a closed contour;
    the border then adds straight segments and the fit is rejected as non-circular. Only the longest
    contour is fitted (a few stray pixels do not move it). The fit is the geometric (total) least squares of
    [1]_ via :class:`skimage.measure.CircleModel`.

    Examples
    --------
    >>> rr, cc = np.mgrid[0:100, 0:120]
    >>> fit = fit_sphere_mask((rr - 40.3) ** 2 + (cc - 60.7) ** 2 < 30.0 ** 2)
    >>> np.round(fit.centre_rc, 1).tolist(), round(fit.radius_px)
    ([40.3, 60.7], 30)
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise CalibrationError(f"mask must be (H, W), got shape {m.shape}")
    m = m.astype(np.float64)
    area = float(m.sum())
    if not area > 0:
        raise CalibrationError("mask is empty: no sphere pixel to fit a circle to")
    if area >= m.size:
        raise CalibrationError(f"mask covers the whole {m.shape} image: the sphere's silhouette has no boundary")
    contours = measure.find_contours(np.pad(m, 1), level)
    pts = max(contours, key=len) - 1.0  # (row, col), undo the padding
    if len(pts) < 10:
        raise CalibrationError(f"mask boundary has only {len(pts)} points; the sphere is too small to fit")
    xy = pts[:, ::-1]
    model = _circle_model(xy)
    cx, cy, r = model
    resid = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r
    rms = float(np.sqrt(np.mean(resid**2)))
    if not np.isfinite(r) or r <= 0 or rms > MAX_CIRCLE_RMS * r:
        raise CalibrationError(f"mask is not circular: boundary RMS residual {rms:.2f} px > {MAX_CIRCLE_RMS} × "
                               f"radius {r:.1f} px; pass the mask of one whole sphere inside the image")
    mismatch = abs(area - np.pi * r * r) / (np.pi * r * r)
    if mismatch > MAX_AREA_MISMATCH:
        raise CalibrationError(f"mask is not circular: its area {area:.0f} px differs by {100 * mismatch:.1f} % "
                               f"(> {100 * MAX_AREA_MISMATCH:.0f} %) from pi R² of the fitted circle (R = {r:.1f} px)")
    return SphereFit(np.array([cy, cx]), float(r), rms, len(pts))


def _circle_model(xy: np.ndarray) -> tuple[float, float, float]:
    """(x_c, y_c, r) of the total-least-squares circle through points ``xy`` (N, 2)."""
    if hasattr(measure.CircleModel, "from_estimate"):  # scikit-image >= 0.26
        model = measure.CircleModel.from_estimate(xy)
        if not model:
            raise CalibrationError(f"circle fit to the mask boundary failed: {model}")
        return float(model.center[0]), float(model.center[1]), float(model.radius)
    model = measure.CircleModel()  # pragma: no cover (scikit-image < 0.26)
    if not model.estimate(xy):  # pragma: no cover
        raise CalibrationError("circle fit to the mask boundary failed")
    return tuple(float(v) for v in model.params)  # pragma: no cover


def sphere_normals(sphere: SphereFit, shape, *, max_radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals of a fitted sphere on an image grid.

    Parameters
    ----------
    sphere : SphereFit
    shape : (H, W)
    max_radius : float
        Pixels whose distance from the centre is below ``max_radius`` × R are inside (e.g. 0.95 keeps away from
        the anti-aliased rim).

    Returns
    -------
    normals : (H, W, 3) float64 ndarray
        Frame x right, y up, z toward the camera; (0, 0, 1) outside.
    inside : (H, W) bool ndarray
    """
    rr, cc = np.indices(tuple(shape), dtype=np.float64)
    x = (cc - sphere.centre_rc[1]) / sphere.radius_px
    y = -(rr - sphere.centre_rc[0]) / sphere.radius_px
    rho2 = x * x + y * y
    inside = rho2 < min(max_radius, 1.0) ** 2
    n = np.stack([x, y, np.sqrt(np.clip(1 - rho2, 0, None))], axis=-1)
    n[~inside] = VIEW
    return n, inside

