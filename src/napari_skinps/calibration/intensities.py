"""Relative light intensities from a matte (Lambertian) sphere under lights of known direction.

Public objects
--------------
LightIntensities                      relative light intensities (mean 1) with their per-light spread.
light_intensities_from_matte_sphere   relative intensities from K images of a Lambertian sphere, known lights.

The sphere's normals come from its silhouette (:mod:`~napari_skinps.calibration.sphere`); the directions from a
chrome sphere (:mod:`~napari_skinps.calibration.lights`) or the rig's nominal ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError
from .sphere import SphereFit, fit_sphere_mask, sphere_normals

__all__ = ["LightIntensities", "light_intensities_from_matte_sphere"]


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
        Default: :func:`~.sphere.fit_sphere_mask` of ``mask``.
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
