"""Light directions from a chrome (mirror) sphere: the specular highlight in each image, reflected about the normal.

Public objects
--------------
Highlight                  one specular highlight: sub-pixel position, blob size, peak value.
find_highlight             the highlight in one image of a chrome sphere.
LightCalibration           light directions from a chrome sphere, with the sphere and the highlights.
lights_from_chrome_sphere  :class:`LightCalibration` from K images of a chrome sphere and its mask.

The sphere's silhouette and normals are :mod:`~napari_skinps.calibration.sphere`'s (its frame: x right, y up, z
toward the orthographic camera); relative intensities from a matte sphere are in
:mod:`~napari_skinps.calibration.intensities`. Light vectors point from the surface toward the light.

Method
------
A mirror reflects the light into the camera where the normal bisects light and view, so the light is the view
v = (0, 0, 1) reflected about the sphere's normal n at the highlight, l = 2 (n · v) n - v [1]_.

References
----------
.. [1] R. J. Woodham, "Photometric method for determining surface orientation from multiple images",
       Optical Engineering 19(1), 139-144 (1980). :doi:`10.1117/12.7972479` (calibration by a specular sphere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .errors import CalibrationError
from .sphere import VIEW, SphereFit, fit_sphere_mask

__all__ = ["Highlight", "LightCalibration", "find_highlight", "lights_from_chrome_sphere"]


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
        The sphere's silhouette (see :func:`~.sphere.fit_sphere_mask`); pixels with mask > 0.5 are searched for the
        highlight.
    sphere : SphereFit, optional
        A known silhouette (e.g. from a circle fit done elsewhere); default: :func:`~.sphere.fit_sphere_mask` of ``mask``.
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
    lights = 2 * (n @ VIEW)[:, None] * n - VIEW
    lights /= np.linalg.norm(lights, axis=1, keepdims=True)
    return LightCalibration(lights, sphere, pos, np.array([h.area_px for h in found]),
                            np.array([h.peak for h in found]), np.array([h.n_plateau_px for h in found]))

