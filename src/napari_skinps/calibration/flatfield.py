"""Flat field: the uneven LED illumination and vignetting over the field, per light and channel.

Public objects
--------------
FlatField              smooth gain maps (K, H, W, C), mean 1 per light and channel over the target.
flat_field             :class:`FlatField` from images of a flat white target under each light.
correct_flat_field     divide images (K, H, W, C) by the gain maps (before photometric stereo).
FLATFIELD_METHODS      registry of smoothers: ``"polynomial"`` (default), ``"gaussian"``.
FlatFieldError         shape mismatches and unusable targets (a :class:`CalibrationError`).

Method
------
A flat Lambertian target lit by light k records ``W_kc(x) = s_kc ρ (n · l_k) g_kc(x)``, where n · l_k is
constant over the flat target and ``g_kc`` collects everything that varies over the field: the LED's beam
pattern and distance fall-off (the LEDs are a few cm from a 65 mm field), lens vignetting, and sensor
non-uniformity. The gain map is ``g_kc`` smoothed (the target's texture and noise are not illumination) and
scaled to mean 1 over the target, so the correction ``I / g`` removes only the spatial variation; the
per-light level (intensity and n · l_k) stays in the images and is calibrated separately
(:mod:`~napari_skinps.calibration.lights`). Smoothers: a least-squares 2-D polynomial of low degree in
normalised coordinates (a beam pattern and cos⁴ vignetting are smooth; no parameter in pixels) or a Gaussian
filter of ``sigma_mm`` normalised by the filtered mask (masked smoothing, [1]_).

References
----------
.. [1] H. Knutsson and C.-F. Westin, "Normalized and differential convolution", CVPR 1993, 515-523.
       :doi:`10.1109/CVPR.1993.341081`
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .errors import CalibrationError

__all__ = ["FLATFIELD_METHODS", "FlatField", "FlatFieldError", "correct_flat_field", "flat_field"]

#: A gain below this fraction of the mean is not corrected (outside the lit field): an error names it.
MIN_GAIN = 0.05
_FIT_SIDE = 96  # polynomial fit on a block-averaged grid of about this many samples per side


class FlatFieldError(CalibrationError):
    """Flat-field input or correction is invalid; the message names the argument and the shapes."""


@dataclass(frozen=True, eq=False)
class FlatField:
    """Gain maps of the illumination per light and channel.

    Parameters
    ----------
    gain : (K, H, W, C) float32 ndarray
        Mean 1 over the target per light and channel; images are divided by it.
    method : str
    options : dict
        Smoother options (``degree`` or ``sigma_mm``/``pixel_size_mm``).
    residual : (K, C) float64 ndarray
        Relative RMS of the target's images around the smooth gain (texture + noise + unmodelled shading).
    """

    gain: np.ndarray
    method: str
    options: dict
    residual: np.ndarray

    @property
    def shape(self) -> tuple:
        return self.gain.shape


def _smooth_polynomial(img: np.ndarray, mask: np.ndarray, *, degree: int = 4) -> np.ndarray:
    """Least-squares polynomial of total degree ``degree`` through the masked pixels of (N, H, W) images.

    Coordinates are normalised to [-1, 1] (well-conditioned monomials). The fit uses block means of about
    ``_FIT_SIDE`` per side (the same polynomial from far fewer rows); the result is evaluated separably,
    ``P(y, x) = Y C Xᵀ`` with the power matrices Y (H, d+1), X (W, d+1), so no (H, W, terms) array is built.
    """
    if not 0 <= int(degree) <= 8:
        raise FlatFieldError(f"degree must be in 0..8, got {degree}")
    degree = int(degree)
    n, h, w = img.shape
    step = max(1, min(h, w) // _FIT_SIDE)
    hb, wb = h // step, w // step
    def blk(a):  # block sums over step × step pixels
        return a[..., :hb * step, :wb * step].reshape(*a.shape[:-2], hb, step, wb, step).sum(axis=(-3, -1))

    cnt = blk(mask.astype(np.float64))
    sums = blk(img * mask)
    ok = cnt > 0.5 * step * step
    norm = lambda idx, size: 2 * idx / max(size - 1, 1) - 1  # noqa: E731 (pixel index -> [-1, 1])
    yc = norm(np.arange(hb) * step + (step - 1) / 2, h)  # block centres, same coordinates as the full grid
    xc = norm(np.arange(wb) * step + (step - 1) / 2, w)
    yy, xx = np.meshgrid(yc, xc, indexing="ij")
    terms = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]  # x^i y^j
    if ok.sum() < 2 * len(terms):
        raise FlatFieldError(f"the target covers too few pixels for a degree-{degree} fit ({int(ok.sum())} blocks)")
    A = np.stack([xx[ok] ** i * yy[ok] ** j for i, j in terms], axis=-1)
    b = (sums[:, ok] / cnt[ok]).T  # (blocks, N)
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)  # (terms, N)
    C = np.zeros((n, degree + 1, degree + 1))  # C[n, j, i]: coefficient of y^j x^i
    for t, (i, j) in enumerate(terms):
        C[:, j, i] = coef[t]
    Y = norm(np.arange(h), h)[:, None] ** np.arange(degree + 1)  # (H, d+1)
    X = norm(np.arange(w), w)[:, None] ** np.arange(degree + 1)  # (W, d+1)
    return (Y @ C @ X.T).astype(np.float32)


def _smooth_gaussian(img: np.ndarray, mask: np.ndarray, *, sigma_mm: float, pixel_size_mm: float) -> np.ndarray:
    """Normalised (masked) Gaussian smoothing of (N, H, W) images, σ in mm [1]_."""
    if not (sigma_mm > 0 and pixel_size_mm > 0):
        raise FlatFieldError(f"sigma_mm ({sigma_mm}) and pixel_size_mm ({pixel_size_mm}) must be > 0")
    s = float(sigma_mm) / float(pixel_size_mm)
    m = mask.astype(np.float32)
    den = ndimage.gaussian_filter(m, s, mode="nearest")
    num = ndimage.gaussian_filter(img * m, (0, s, s), mode="nearest")
    return num / np.maximum(den, np.float32(1e-12))


#: Smoothers of the gain map: name → function(images (N, H, W), mask (H, W), **options) → (N, H, W).
FLATFIELD_METHODS = {"polynomial": _smooth_polynomial, "gaussian": _smooth_gaussian}


def flat_field(images, *, mask=None, method: str = "polynomial", dark=None, **options) -> FlatField:
    """Gain maps from images of a flat white target, one per light and channel.

    Parameters
    ----------
    images : (K, H, W, C) array_like
        The flat target under each light (the same lights and channels as the acquisitions), linear.
    mask : (H, W) bool array_like, optional
        Target pixels (default: the whole frame). The gain is extrapolated outside it by the smoother.
    method : {"polynomial", "gaussian"}
        See :data:`FLATFIELD_METHODS`.
    dark : (H, W, C) or (K, H, W, C) array_like, optional
        Dark frame subtracted first.
    **options
        ``degree`` (polynomial, default 4) or ``sigma_mm`` and ``pixel_size_mm`` (gaussian).

    Returns
    -------
    FlatField

    Raises
    ------
    FlatFieldError
        Wrong shapes, unknown method, an empty mask, a dark target.
    """
    if method not in FLATFIELD_METHODS:
        raise FlatFieldError(f"flat-field method {method!r} is unknown; choose one of {list(FLATFIELD_METHODS)}")
    a = np.asarray(images, dtype=np.float32)
    if a.ndim == 3:
        a = a[..., None]
    if a.ndim != 4:
        raise FlatFieldError(f"images must be (K lights, H, W, C channels), got shape {a.shape}")
    k, h, w, c = a.shape
    if dark is not None:
        d = np.asarray(dark, dtype=np.float32)
        if d.shape not in ((h, w, c), (k, h, w, c)):
            raise FlatFieldError(f"dark must be {(h, w, c)} or {(k, h, w, c)}, got shape {d.shape}")
        a = a - d
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != (h, w):
        raise FlatFieldError(f"mask must be {(h, w)} like the images, got shape {m.shape}")
    if not m.any():
        raise FlatFieldError("mask selects no pixel of the flat target")
    stack = np.array(a.transpose(0, 3, 1, 2), dtype=np.float32, order="C").reshape(k * c, h, w)  # a copy
    means = stack[:, m].mean(axis=1, dtype=np.float64)
    if np.any(~(means > 0)):
        bad = np.flatnonzero(~(means > 0))
        raise FlatFieldError(f"flat-target images (light, channel) {[divmod(int(i), c) for i in bad]} are dark; "
                             "each light must light the target")
    stack /= means.astype(np.float32)[:, None, None]
    smooth = FLATFIELD_METHODS[method](stack, m, **options).astype(np.float32)
    smooth /= smooth[:, m].mean(axis=1, dtype=np.float64).astype(np.float32)[:, None, None]
    rel = stack[:, m] / np.where(np.abs(smooth[:, m]) > 1e-12, smooth[:, m], np.float32(1))
    residual = np.sqrt(np.mean((rel.astype(np.float64) - 1) ** 2, axis=1)).reshape(k, c)
    gain = np.ascontiguousarray(smooth.reshape(k, c, h, w).transpose(0, 2, 3, 1))
    return FlatField(gain, method, dict(options), residual)


def correct_flat_field(images, flat: FlatField, *, mask=None) -> np.ndarray:
    """Divide images by the flat field's gain maps.

    Parameters
    ----------
    images : (K, H, W, C) array_like
        Linear images taken with the same lights, channels and framing as the flat target.
    flat : FlatField
    mask : (H, W) bool array_like, optional
        Pixels that must be correctable (default: all).

    Returns
    -------
    (K, H, W, C) float32 ndarray

    Raises
    ------
    FlatFieldError
        Shape mismatch (names both shapes), or a gain below :data:`MIN_GAIN` inside ``mask`` (outside the lit
        field of the flat target).
    """
    a = np.asarray(images)
    g = flat.gain
    if a.shape != g.shape:
        raise FlatFieldError(f"images are {a.shape} (K, H, W, C) but the flat field is {g.shape}; it must come "
                             "from the same lights, channels and image size")
    m = np.ones(a.shape[1:3], bool) if mask is None else np.asarray(mask, dtype=bool)
    low = (g < MIN_GAIN) & m[None, :, :, None]
    if low.any():
        raise FlatFieldError(f"{int(low.sum())} pixel(s) have a flat-field gain below {MIN_GAIN}: outside the "
                             "field lit during flat-field calibration; crop or mask them")
    return (a.astype(np.float32, copy=False) / np.maximum(g, np.float32(MIN_GAIN))).astype(np.float32)
