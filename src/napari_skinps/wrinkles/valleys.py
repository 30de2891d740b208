"""Valley depth below a bridged Gaussian reference surface (the wrinkle detector's and meter's high-pass).

Public objects
--------------
valley_depth        depth (mm) of every pixel below the surrounding reference surface, wrinkles excluded.
masked_lowpass      normalised ISO 16610-61 Gaussian low-pass over chosen pixels, defined on all of them.
check_height        validate a height map + mask -> (float64 heights, bool valid).
check_pixel_size    validate ``pixel_size_mm``.
SegmentationError   raised for invalid inputs of the wrinkle modules (a ``ValueError``).

The reference surface is ``P + L_w(z - P)``: ``P`` the least-squares quadric (form) of the contributing pixels
``w``, ``L_w`` the Gaussian low-pass of ISO 16610-61 (thesis eq. 4.2) as a normalised convolution over them, so
pixels of zero weight (wrinkles) are bridged at the level of the surrounding skin. Depth ``D = reference - z``.

References
----------
ISO 16610-61:2015 (areal Gaussian filter); ISO 16610-28:2016 (normalised end correction); Knutsson H.,
Westin C.-F. (1993) Normalized and differential convolution. CVPR'93:515-523. doi:10.1109/CVPR.1993.341081;
thesis §4.6.3, eq. 4.2.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from scipy import ndimage

from .errors import SegmentationError
from ..roughness.filters import _surface_form, gaussian_weights
from ..roughness.result import RoughnessError, valid_data

__all__ = ["SegmentationError", "check_height", "check_pixel_size", "masked_lowpass", "valley_depth"]


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _is_pos(v) -> bool:
    return _is_real(v) and v > 0


# --- validation ---------------------------------------------------------------------------------------------
def check_pixel_size(pixel_size_mm) -> float:
    """Validate ``pixel_size_mm`` (positive finite mm) and return it as float."""
    if not _is_pos(pixel_size_mm):
        raise SegmentationError(f"pixel_size_mm must be a positive finite number (mm per pixel), got "
                                f"{pixel_size_mm!r}; read it from the layer scale or the result metadata")
    return float(pixel_size_mm)


def check_height(height_mm, mask=None, *, name: str = "height_mm") -> tuple[np.ndarray, np.ndarray]:
    """Validate a height map and a mask; return (float64 height, bool valid) with ``valid = finite & mask``.

    The checks of :func:`napari_skinps.roughness.result.valid_data` (raised here as :class:`SegmentationError`), plus a
    boolean mask and a map of at least 3 x 3 pixels.
    """
    if mask is not None and np.asarray(mask).dtype != bool:
        raise SegmentationError(f"mask must be a boolean array (True = use the pixel), got dtype "
                                f"{np.asarray(mask).dtype}")
    try:
        z, valid = valid_data(name, height_mm, 2, mask)
    except RoughnessError as err:
        raise SegmentationError(str(err)) from None
    if min(z.shape) < 3:
        raise SegmentationError(f"{name} must be at least 3 x 3 pixels, got shape {z.shape}")
    return z, valid


def _quadric(z: np.ndarray, keep: np.ndarray, step: int = 1) -> np.ndarray:
    """Least-squares quadric ``Σ a_ij x^i y^j`` (i + j <= 2) through ``z[keep]``, evaluated on the whole grid.

    The skin's form (curvature radii of hundreds of mm) is removed before the Gaussian reference: near the
    borders and wrinkle tips the normalised convolution sees a one-sided neighbourhood and would turn a tilt
    or a curvature into false valleys. :func:`napari_skinps.roughness.filters.fit_polynomial_form`'s fit with
    ``degree=2`` from the moments of the normal equations, on every ``step``-th row and column (the form is
    smooth; ``step`` << λc).
    """
    return _surface_form(z, keep, 2, step)


def _square_max(x: np.ndarray, r: int) -> np.ndarray:
    """Running maximum over a (2r+1)² square (separable 1-D maximum filters; dilation for a bool/uint8 mask)."""
    for ax in (0, 1):
        x = ndimage.maximum_filter1d(x, 2 * r + 1, axis=ax, mode="constant",
                                     cval=-np.inf if x.dtype.kind == "f" else 0)
    return x


def _block_sum(x: np.ndarray, f: int) -> np.ndarray:
    H, W = x.shape
    if H % f or W % f:
        x = np.pad(x, ((0, -H % f), (0, -W % f)))
    return x.reshape(x.shape[0] // f, f, x.shape[1] // f, f).sum(axis=(1, 3))


def masked_lowpass(z: np.ndarray, keep: np.ndarray, *, cutoff_mm: float, pixel_size_mm: float,
                   min_weight: float = 1e-4) -> np.ndarray:
    """Masked (normalised) ISO 16610-61 Gaussian low-pass that bridges the pixels it must not use.

    ``L = (s * (keep z)) / (s * keep)`` with ``s`` the ISO weighting function
    (:func:`napari_skinps.roughness.filters.gaussian_weights`) and zero weight outside the array -- the "normalised"
    end effect of :func:`napari_skinps.roughness.filters.areal_filter`. Unlike ``areal_filter`` (NaN wherever the
    weight is 0) the result is defined on excluded pixels too, so the reference surface spans a wrinkle.

    For speed, when ``cutoff_mm >= 16 Δx`` the convolution runs on block means over ``f × f`` pixels
    (``f = floor(λc / (8 Δx))``, so λc stays >= 8 coarse pixels) and the ratio is brought back by bilinear
    interpolation: the extra box/triangle smoothing of width ``f Δx <= λc / 8`` changes the transmission by
    < 3 % for wavelengths >= λc (sinc(1/8) = 0.97 at worst) and divides the cost by ~``f³``.

    Parameters
    ----------
    z : (H, W) float64 ndarray
        Heights (mm; any finite value where ``keep`` is False).
    keep : (H, W) bool ndarray
        Pixels that contribute.
    cutoff_mm, pixel_size_mm : float
        Cut-off λc and pixel pitch (mm).
    min_weight : float
        Where less than this fraction of the kernel's weight lies on kept pixels the result is NaN.

    Returns
    -------
    (H, W) float64 ndarray
        The low-pass (mm).
    """
    f = max(1, int(cutoff_mm / (8.0 * pixel_size_mm)))
    # float32 convolutions: half the memory traffic; heights of ~1 mm keep ~0.1 nm resolution
    zw = np.where(keep, z, 0.0).astype(np.float32)
    w = keep.astype(np.float32)
    if f > 1:
        zw, w = _block_sum(zw, f) / f**2, _block_sum(w, f) / f**2
    k = gaussian_weights(cutoff_mm, pixel_size_mm * f)

    def conv(x):
        for ax in (0, 1):
            x = ndimage.correlate1d(x, k, axis=ax, mode="constant", cval=0.0)
        return x

    num = conv(zw)
    if keep.all() and f == 1:   # uniform weights: the denominator is the outer product of 1-D kernel sums
        den = np.outer(*[ndimage.correlate1d(np.ones(n), k, mode="constant") for n in keep.shape]).astype(np.float32)
    else:
        den = conv(w)
    with np.errstate(invalid="ignore", divide="ignore"):
        low = np.where(den >= min_weight, num / den, np.nan).astype(np.float64)
    return _upsample(low, f, z.shape) if f > 1 else low


def _upsample(x: np.ndarray, f: int, shape: tuple[int, int]) -> np.ndarray:
    """Linear interpolation from block centres back to the pixel centres (separable, clamped at the ends)."""
    x = np.asarray(x, dtype=np.float64)
    for ax, n in enumerate(shape):
        m = x.shape[ax]
        pos = np.clip((np.arange(n) + 0.5) / f - 0.5, 0, m - 1)
        i0 = np.floor(pos).astype(np.intp)
        t = pos - i0
        i1 = np.minimum(i0 + 1, m - 1)
        if ax == 0:
            t = t[:, None]
        a, b = (x[i0], x[i1]) if ax == 0 else (x[:, i0], x[:, i1])
        a *= 1.0 - t   # in place: the same products and sum as a * (1 - t) + b * t, two full arrays fewer
        b *= t
        a += b
        x = a
    return x


def valley_depth(height_mm, *, pixel_size_mm: float, cutoff_mm: float = 5.0, mask=None, exclude=None,
                 exclusion_mm: float = 0.0) -> np.ndarray:
    """Depth of each pixel below the surrounding reference surface (mm, positive in valleys).

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map (mm, z toward the camera); NaN = invalid.
    pixel_size_mm : float
        Pixel pitch (mm).
    cutoff_mm : float
        Cut-off λc (mm) of the ISO 16610-61 Gaussian low-pass that defines the reference surface.
    mask : (H, W) bool array_like, optional
        Valid pixels (True = use).
    exclude : (H, W) bool array_like, optional
        Pixels (wrinkles) that must not contribute to the reference surface; they are dilated by
        ``exclusion_mm`` and get zero weight in the normalised convolution, so the reference bridges them.
    exclusion_mm : float
        Margin (mm) added around ``exclude``.

    Returns
    -------
    (H, W) float64 ndarray
        ``D = P + L(z - P) - z`` in mm, with ``P`` the least-squares quadric (form) of the contributing pixels
        (removed first: the normalised convolution reproduces a tilt or a curvature only where the
        contributing neighbourhood is symmetric, i.e. not at borders and wrinkle tips) and ``L``
        :func:`masked_lowpass` over the contributing pixels. NaN at invalid pixels; where less than 0.01 %
        of the kernel weight lies on contributing pixels the unbridged reference is used.
    """
    dx = check_pixel_size(pixel_size_mm)
    z, valid = check_height(height_mm, mask)
    if not _is_pos(cutoff_mm):
        raise SegmentationError(f"cutoff_mm must be a positive finite number (mm), got {cutoff_mm!r}")
    ex = None
    if exclude is not None:
        ex = np.asarray(exclude, dtype=bool)
        if ex.shape != z.shape:
            raise SegmentationError(f"exclude must have the shape of height_mm {z.shape}, got {ex.shape}")
    return _valley_depth(z, valid, dx, cutoff_mm, ex, exclusion_mm)


def _valley_depth(z, valid, dx, cutoff_mm, exclude=None, exclusion_mm=0.0):
    """:func:`valley_depth` on validated input (float64 ``z``, bool ``valid``)."""
    keep = valid
    if exclude is not None and exclude.any():
        ex = exclude
        if exclusion_mm > 0:
            ex = _square_max(ex.astype(np.uint8), max(1, int(round(exclusion_mm / dx)))) > 0
        if np.count_nonzero(valid & ~ex) >= 6:
            keep = valid & ~ex
    step = max(1, int(cutoff_mm / (8.0 * dx)))
    zp = np.where(valid, z - _quadric(z, keep, step), 0.0)
    d = masked_lowpass(zp, keep, cutoff_mm=cutoff_mm, pixel_size_mm=dx) - zp
    hole = ~np.isfinite(d) & valid
    if keep is not valid and hole.any():   # the exclusion leaves no support: the plain (unbridged) reference
        plain = masked_lowpass(zp, valid, cutoff_mm=cutoff_mm, pixel_size_mm=dx) - zp
        d[hole] = plain[hole]
    d[~valid] = np.nan
    return d
