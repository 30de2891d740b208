"""Light calibration from spheres: directions from a chrome (mirror) sphere, relative intensities from a matte one.

Public objects
--------------
SphereFit                       centre and radius (pixels) of a sphere's silhouette, with the fit's residual.
fit_sphere_mask                 sub-pixel least-squares circle fit to the boundary of a sphere's mask.
sphere_normals                  (H, W, 3) unit normals of a fitted sphere (orthographic camera).
Highlight                       one specular highlight: sub-pixel position, blob size, peak value.
find_highlight                  the highlight in one image of a chrome sphere.
LightCalibration                light directions from a chrome sphere, with the sphere and the highlights.
lights_from_chrome_sphere       :class:`LightCalibration` from K images of a chrome sphere and its mask.
LightIntensities                relative light intensities (mean 1) with their per-light spread.
light_intensities_from_matte_sphere   relative intensities from K images of a Lambertian sphere, known lights.
CalibrationError                raised for invalid input or a failed calibration (a ``ValueError``).

Frame: x right (column), y up (row decreasing), z toward the camera; the camera is orthographic, so the view
direction is v = (0, 0, 1) everywhere. Light vectors point from the surface toward the light. Image positions
are (row, column) in pixels, pixel centres at integer coordinates.

Method
------
The sphere's silhouette is a circle: its centre (c_row, c_col) and radius R come from a total-least-squares
circle fit [2]_ to the mask's iso-contour at level 0.5 (sub-pixel, marching squares [3]_). At an image point
(row, col) on the sphere the normal is n = (x, y, sqrt(1 - x² - y²)) with x = (col - c_col) / R,
y = -(row - c_row) / R. A mirror reflects the light into the camera where the normal bisects light and view,
so the light is the view reflected about the normal at the highlight, l = 2 (n · v) n - v [1]_.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining surface orientation from multiple images",
       Optical Engineering 19(1), 139-144 (1980). :doi:`10.1117/12.7972479` (calibration by a specular sphere).
.. [2] W. Gander, G. H. Golub and R. Strebel, "Least-squares fitting of circles and ellipses", BIT 34(4),
       558-578 (1994). :doi:`10.1007/BF01934268`
.. [3] W. E. Lorensen and H. E. Cline, "Marching cubes: a high resolution 3D surface construction algorithm",
       SIGGRAPH 1987, 163-169. :doi:`10.1145/37402.37422`
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage import measure

from ..errors import SkinpsError

__all__ = [
    "CalibrationError",
    "Highlight",
    "LightCalibration",
    "LightIntensities",
    "SphereFit",
    "find_highlight",
    "fit_sphere_mask",
    "light_intensities_from_matte_sphere",
    "lights_from_chrome_sphere",
    "sphere_normals",
]

#: A mask whose boundary departs from the fitted circle by more than this RMS, relative to R, is not a sphere.
MAX_CIRCLE_RMS = 0.02
#: ... or whose area differs from pi R² by more than this fraction (a ring, a crescent, several blobs).
MAX_AREA_MISMATCH = 0.05
_V = np.array([0.0, 0.0, 1.0])


class CalibrationError(SkinpsError, ValueError):
    """Invalid calibration input or a failed calibration; the message names the argument and the value."""


# ---------------------------------------------------------------------------------------------- sphere fit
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
    [2]_ via :class:`skimage.measure.CircleModel`.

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
    n[~inside] = _V
    return n, inside


# ---------------------------------------------------------------------------------------------- highlights
@dataclass(frozen=True)
class Highlight:
    """A specular highlight in one image.

    Parameters
    ----------
    position_rc : (2,) float ndarray
        Intensity-weighted centroid (row, column) of the highlight blob, pixels, sub-pixel.
    area_px : int
        Pixels in the blob (at or above the threshold).
    peak : float
        Brightest value inside the mask, image units.
    threshold : float
        Value that delimited the blob, image units.
    n_plateau_px : int
        Blob pixels at the peak value (a saturation plateau when > 1).
    """

    position_rc: np.ndarray
    area_px: int
    peak: float
    threshold: float
    n_plateau_px: int


def find_highlight(image, mask, *, rel_threshold: float = 0.5, min_contrast: float = 2.0) -> Highlight:
    """Locate the specular highlight in an image of a chrome sphere.

    Parameters
    ----------
    image : (H, W) array_like, float
        Linear image (one channel or grey).
    mask : (H, W) bool array_like
        Pixels that belong to the sphere.
    rel_threshold : float in (0, 1)
        Blob threshold between the mask's median b and its peak p: ``t = b + rel_threshold (p - b)``.
    min_contrast : float
        A highlight needs ``p > min_contrast × b`` (and ``p > b``); otherwise there is none.

    Returns
    -------
    Highlight

    Raises
    ------
    CalibrationError
        No highlight (a dark or flat image inside the mask), shape mismatch, empty mask.

    Notes
    -----
    Of the connected pixels at or above the threshold (8-connectivity), the blob with the largest excess
    ``sum(I - t)`` is kept, so a stray bright pixel elsewhere on the sphere does not win; its position is the
    centroid weighted by ``I - t``. A saturated highlight is a plateau of equal values: the weights are then
    uniform over it and the centroid is the plateau's centre, while the unsaturated shoulder around it refines
    the position.
    """
    img = np.asarray(image, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    if img.ndim != 2 or m.shape != img.shape:
        raise CalibrationError(f"image must be (H, W) and mask the same shape, got {img.shape} and {m.shape}")
    if not m.any():
        raise CalibrationError("mask is empty: no sphere pixel to search for a highlight")
    if not 0 < rel_threshold < 1:
        raise CalibrationError(f"rel_threshold must be in (0, 1), got {rel_threshold}")
    vals = img[m]
    peak, base = float(vals.max()), float(max(np.median(vals), 0.0))
    if not (peak > base and peak > min_contrast * base):
        raise CalibrationError(f"no highlight: peak {peak:.4g} inside the mask is not above {min_contrast} × the "
                               f"mask's median {base:.4g}")
    t = base + rel_threshold * (peak - base)
    bright = m & (img >= t)
    labels, n = ndimage.label(bright, structure=np.ones((3, 3)))
    excess = np.where(bright, img - t, 0.0)
    score = ndimage.sum_labels(excess, labels, index=np.arange(1, n + 1)) + 1e-12 * ndimage.sum_labels(
        bright, labels, index=np.arange(1, n + 1))  # ties (all at t): the larger blob
    best = int(np.argmax(score)) + 1
    blob = labels == best
    w = excess * blob
    if w.sum() <= 0:  # a blob exactly at the threshold: unweighted centroid
        w = blob.astype(np.float64)
    rr, cc = np.nonzero(blob)
    ww = w[rr, cc]
    pos = np.array([np.sum(ww * rr), np.sum(ww * cc)]) / ww.sum()
    return Highlight(pos, int(blob.sum()), peak, float(t), int(np.sum(img[blob] >= peak)))


# ---------------------------------------------------------------------------------------------- directions
@dataclass(frozen=True)
class LightCalibration:
    """Light directions measured on a chrome sphere.

    Parameters
    ----------
    light_dirs : (K, 3) float64 ndarray
        Unit vectors from the surface toward each light; frame x right, y up, z toward the camera.
    sphere : SphereFit
        The fitted silhouette (centre (row, column) and radius, pixels).
    highlights_rc : (K, 2) float64 ndarray
        Highlight positions (row, column), pixels.
    blob_area_px : (K,) int ndarray
        Pixels in each highlight blob (quality: a very large blob means a broad or ambiguous highlight).
    peak : (K,) float64 ndarray
        Brightest value inside the mask per image, image units.
    n_plateau_px : (K,) int ndarray
        Pixels at the peak value per blob (> 1: saturated plateau).
    """

    light_dirs: np.ndarray
    sphere: SphereFit
    highlights_rc: np.ndarray
    blob_area_px: np.ndarray
    peak: np.ndarray
    n_plateau_px: np.ndarray

    @property
    def centre_rc(self) -> np.ndarray:
        """Sphere centre (row, column), pixels."""
        return self.sphere.centre_rc

    @property
    def radius_px(self) -> float:
        """Sphere radius, pixels."""
        return self.sphere.radius_px


def lights_from_chrome_sphere(images, mask, *, sphere: SphereFit | None = None, rel_threshold: float = 0.5,
                              min_contrast: float = 2.0) -> LightCalibration:
    """Light directions from images of a mirror sphere, one per light.

    Parameters
    ----------
    images : (K, H, W) array_like, float
        Linear images (one channel or grey, e.g. ``Acquisition.normalised_stack("grey")``), one per light.
    mask : (H, W) array_like, bool or float in [0, 1]
        The sphere's silhouette (see :func:`fit_sphere_mask`); pixels with mask > 0.5 are searched for the
        highlight.
    sphere : SphereFit, optional
        A known silhouette (e.g. from a circle fit done elsewhere); default: :func:`fit_sphere_mask` of ``mask``.
    rel_threshold, min_contrast : float
        Highlight detection, see :func:`find_highlight`.

    Returns
    -------
    LightCalibration
        Unit light directions (K, 3), the sphere, highlight positions and per-light quality.

    Raises
    ------
    CalibrationError
        Wrong shapes, empty or non-circular mask, no highlight in image k (the message names k), a highlight
        outside the fitted circle.

    Notes
    -----
    Light k is ``l = 2 (n · v) n - v`` with v = (0, 0, 1) and n the sphere's normal at highlight k (module
    docstring, [1]_). The error in l is twice the error in n: a highlight off by δ pixels near the centre
    tilts l by about 2δ/R radians (0.5° per 0.5 px at R = 115 px), more toward the rim. Lights are assumed
    distant (the sphere small compared with its distance to the lights) and the camera orthographic.

    Measured on the UW psmImages chrome sphere (grey, mask from :func:`~napari_skinps.io.native.load_uw_psm`,
    R = 120.1 px): the directions differ from the set's ``lights.txt`` by 3.04° on average, 8.51° at most
    (lights 0 and 1; ``lights.txt`` puts their highlights 6 and 9 px left of the observed ones). ``lights.txt``
    is itself an estimate: least-squares photometric stereo of the UW gray sphere (``dark_fraction=0.05``,
    within 0.95 R of the centre of the sphere fitted to its mask) errs by 4.54° with these lights and by 4.70°
    with ``lights.txt``. The blob threshold hardly matters there (``rel_threshold`` 0.5-0.95: 3.04-3.05°).

    Examples
    --------
    >>> rr, cc = np.mgrid[0:80, 0:80]
    >>> mask = (rr - 40) ** 2 + (cc - 40) ** 2 < 30 ** 2
    >>> img = np.where((rr - 40) ** 2 + (cc - 40) ** 2 < 2, 1.0, 0.05)[None] * mask
    >>> cal = lights_from_chrome_sphere(img, mask)
    >>> bool(np.allclose(cal.light_dirs, [[0, 0, 1]], atol=1e-3)), round(cal.radius_px)
    (True, 30)
    """
    imgs = np.asarray(images, dtype=np.float64)
    if imgs.ndim != 3:
        raise CalibrationError(f"images must be (K lights, H, W), got shape {imgs.shape}; for colour images "
                               "pass one channel or grey (Acquisition.normalised_stack('grey'))")
    m = np.asarray(mask)
    if m.shape != imgs.shape[1:]:
        raise CalibrationError(f"mask must be {imgs.shape[1:]} like the images, got shape {m.shape}")
    if sphere is None:
        sphere = fit_sphere_mask(m)
    inside = m.astype(np.float64) > 0.5
    found = []
    for k, img in enumerate(imgs):
        try:
            found.append(find_highlight(img, inside, rel_threshold=rel_threshold, min_contrast=min_contrast))
        except CalibrationError as exc:
            raise CalibrationError(f"image {k}: {exc}") from None
    pos = np.array([h.position_rc for h in found])
    try:
        n = sphere.normal_at(pos)
    except CalibrationError as exc:
        raise CalibrationError(f"highlight outside the fitted sphere: {exc}") from None
    lights = 2 * (n @ _V)[:, None] * n - _V
    lights /= np.linalg.norm(lights, axis=1, keepdims=True)
    return LightCalibration(lights, sphere, pos, np.array([h.area_px for h in found]),
                            np.array([h.peak for h in found]), np.array([h.n_plateau_px for h in found]))


# ---------------------------------------------------------------------------------------------- intensities
@dataclass(frozen=True)
class LightIntensities:
    """Relative light intensities measured on a matte sphere.

    Parameters
    ----------
    intensities : (K,) float64 ndarray
        Relative intensity per light, mean 1 (divide image k by it).
    n_pixels : (K,) int ndarray
        Sphere pixels used per light.
    spread : (K,) float64 ndarray
        Robust relative spread (1.4826 × median absolute deviation / median) of the per-pixel estimates of each
        light: the departure of the surface from the model (albedo noise, non-Lambertian reflection, noise).
    """

    intensities: np.ndarray
    n_pixels: np.ndarray
    spread: np.ndarray


def light_intensities_from_matte_sphere(images, light_dirs, mask, *, sphere: SphereFit | None = None,
                                        saturated=None, max_radius: float = 0.95, min_cos: float = 0.2,
                                        iterations: int = 5) -> LightIntensities:
    """Relative light intensities from images of a Lambertian sphere under lights of known direction.

    Parameters
    ----------
    images : (K, H, W) array_like, float
        Linear images, one per light (exposure already divided out).
    light_dirs : (K, 3) array_like
        Directions toward the lights, camera frame (normalised here).
    mask : (H, W) array_like, bool or float in [0, 1]
        The sphere's silhouette.
    sphere : SphereFit, optional
        Default: :func:`fit_sphere_mask` of ``mask``.
    saturated : (K, H, W) bool array_like, optional
        Observations never used.
    max_radius : float
        Use only pixels within ``max_radius`` × R of the centre (the rim is anti-aliased and grazing).
    min_cos : float
        Use only observations with ``n · l_k > min_cos``: attached shadows and the terminator are excluded.
    iterations : int
        Alternations between intensities and per-pixel albedo (1: uniform albedo).

    Returns
    -------
    LightIntensities

    Raises
    ------
    CalibrationError
        Shape mismatch, lights that are not (K, 3) or zero, a light with fewer than 50 usable pixels.

    Notes
    -----
    Model ``I_k(p) = s_k ρ(p) max(0, n(p) · l_k)`` with n from the fitted sphere. Each usable observation gives
    a ratio ``r_kp = I_k(p) / (n · l_k)``; alternately ``s_k = median_p(r_kp / ρ_p)`` and
    ``ρ_p = median_k(r_kp / s_k)`` (medians: robust to specks, highlights and interreflections), then s is
    scaled to mean 1. With uniform albedo the first step alone is exact; the alternation absorbs albedo
    variation over the sphere.
    """
    imgs = np.asarray(images, dtype=np.float64)
    if imgs.ndim != 3:
        raise CalibrationError(f"images must be (K lights, H, W), got shape {imgs.shape}")
    k = imgs.shape[0]
    L = np.asarray(light_dirs, dtype=np.float64)
    if L.shape != (k, 3):
        raise CalibrationError(f"light_dirs must be ({k}, 3) for {k} images, got shape {L.shape}")
    norm = np.linalg.norm(L, axis=1)
    if np.any(norm == 0) or not np.isfinite(norm).all():
        raise CalibrationError(f"light_dirs rows {np.flatnonzero((norm == 0) | ~np.isfinite(norm)).tolist()} are "
                               "zero or not finite")
    L = L / norm[:, None]
    m = np.asarray(mask)
    if m.shape != imgs.shape[1:]:
        raise CalibrationError(f"mask must be {imgs.shape[1:]} like the images, got shape {m.shape}")
    if sphere is None:
        sphere = fit_sphere_mask(m)
    normals, inside = sphere_normals(sphere, m.shape, max_radius=max_radius)
    inside &= m.astype(np.float64) > 0.5
    n = normals[inside]  # (P, 3)
    I = imgs[:, inside]  # (K, P)
    cos = L @ n.T
    usable = (cos > min_cos) & np.isfinite(I) & (I > 0)
    if saturated is not None:
        sat = np.asarray(saturated, dtype=bool)
        if sat.shape != imgs.shape:
            raise CalibrationError(f"saturated must be {imgs.shape} like the images, got shape {sat.shape}")
        usable &= ~sat[:, inside]
    counts = usable.sum(axis=1)
    if np.any(counts < 50):
        bad = np.flatnonzero(counts < 50)
        raise CalibrationError(f"lights {bad.tolist()} light only {counts[bad].tolist()} usable sphere pixels "
                               f"(need 50); check light_dirs and mask, or lower min_cos={min_cos}")
    ratio = np.where(usable, I / np.where(usable, cos, 1.0), np.nan)
    rho = np.ones(ratio.shape[1])
    s = np.ones(k)
    for it in range(max(int(iterations), 1)):
        s = np.nanmedian(ratio / rho, axis=1)
        if it + 1 < iterations:
            seen = usable.any(axis=0)
            rho = np.ones_like(rho)
            rho[seen] = np.nanmedian(ratio[:, seen] / s[:, None], axis=0)
    per_px = ratio / rho / s[:, None]
    spread = 1.4826 * np.nanmedian(np.abs(per_px - 1.0), axis=1)
    return LightIntensities(s / s.mean(), counts, spread)
