"""Accuracy measures against ground truth: angular error of normals, residual of heights.

Public objects
--------------
angular_error_deg         per-pixel angle between two normal maps, degrees (NaN outside the mask).
summarise_angular_error   mean / median / max / RMS of an angular-error map.
AngularErrorSummary       record returned by :func:`summarise_angular_error`.
height_error              per-pixel height residual after removing piston or a best-fit plane.
height_rms                RMS of :func:`height_error`.
relief                    height minus its NaN-aware Gaussian-smoothed form (the wrinkles and texture).
HEIGHT_REMOVALS           the valid ``remove`` options.
ValidationError           raised for invalid input (a ``ValueError``).

Frame: normals in the camera frame (x right, y up, z toward the camera); heights in mm (or pixels when the
pixel size is unknown). The mean angular error over the object mask is the metric of the DiLiGenT benchmark [1]_.

References
----------
.. [1] B. Shi et al., "A benchmark dataset and evaluation for non-Lambertian and uncalibrated photometric
       stereo", CVPR 2016, 3707-3716. :doi:`10.1109/CVPR.2016.403`
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import SkinpsError

__all__ = [
    "HEIGHT_REMOVALS",
    "AngularErrorSummary",
    "ValidationError",
    "angular_error_deg",
    "height_error",
    "height_rms",
    "relief",
    "summarise_angular_error",
]

#: What :func:`height_error` subtracts from the difference before measuring it.
HEIGHT_REMOVALS = ("none", "piston", "plane")


class ValidationError(SkinpsError, ValueError):
    """Invalid input to a validation measure; the message names the argument and its actual value.

    ``setting`` names the :class:`~napari_skinps.validation.workflow.ValidationSettings` field that would fix it
    (e.g. ``"reference_pixel_size_mm"``); the message spells it so, and each front end replaces that name by its
    own spelling (:func:`napari_skinps.validation.errors.message_for`).
    """

    def __init__(self, message: str = "", *, setting: str | None = None):
        super().__init__(message)
        self.setting = setting


def angular_error_deg(normals, normals_gt, mask=None) -> np.ndarray:
    """Angle between estimated and true normals at every pixel.

    Parameters
    ----------
    normals, normals_gt : (H, W, 3) array_like
        Estimated and true normals, same frame; need not be unit length.
    mask : (H, W) bool array_like, optional
        Pixels to compare (default: all).

    Returns
    -------
    (H, W) float32 ndarray
        Angle in degrees, in [0, 180]; NaN outside ``mask``, where either normal is zero or non-finite.

    Notes
    -----
    Computed as ``atan2(|a × b|, a · b)`` in float64, which is accurate at small angles where ``arccos`` of a
    float32 dot product loses about 0.03°.

    Examples
    --------
    >>> a = np.array([[[0.0, 0.0, 1.0]]]); b = np.array([[[0.0, np.sin(0.1), np.cos(0.1)]]])
    >>> round(float(angular_error_deg(a, b)[0, 0]), 4)
    5.7296
    """
    a = np.asarray(normals, dtype=np.float64)
    b = np.asarray(normals_gt, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValidationError(f"normals must be (H, W, 3), got shape {a.shape}")
    if b.shape != a.shape:
        raise ValidationError(f"normals_gt must be {a.shape} like normals, got shape {b.shape}")
    m = _mask(mask, a.shape[:2])
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("hwi,hwi->hw", a, b)
    with np.errstate(invalid="ignore"):
        err = np.degrees(np.arctan2(cross, dot))
        zero = (np.linalg.norm(a, axis=-1) == 0) | (np.linalg.norm(b, axis=-1) == 0)
    err[zero | ~np.isfinite(err)] = np.nan
    if m is not None:
        err[~m] = np.nan
    return err.astype(np.float32)


@dataclass(frozen=True)
class AngularErrorSummary:
    """Statistics of an angular-error map, degrees, over its finite pixels.

    Parameters
    ----------
    mean_deg, median_deg, max_deg, rms_deg : float
        Mean, median, maximum and root-mean-square angular error, degrees.
    n_pixels : int
        Number of pixels the statistics are over.
    """

    mean_deg: float
    median_deg: float
    max_deg: float
    rms_deg: float
    n_pixels: int

    def as_dict(self) -> dict:
        return asdict(self)


def summarise_angular_error(error_deg, mask=None) -> AngularErrorSummary:
    """Mean, median, max and RMS of an angular-error map.

    Parameters
    ----------
    error_deg : array_like
        Angular errors in degrees, e.g. from :func:`angular_error_deg`; NaN values are ignored.
    mask : bool array_like, optional
        Same shape as ``error_deg``; only these pixels count.

    Returns
    -------
    AngularErrorSummary
    """
    e = np.asarray(error_deg, dtype=np.float64)
    m = _mask(mask, e.shape)
    v = e[np.isfinite(e) & (True if m is None else m)]
    if v.size == 0:
        raise ValidationError("error_deg has no finite value inside the mask; nothing to summarise")
    return AngularErrorSummary(float(v.mean()), float(np.median(v)), float(v.max()),
                               float(np.sqrt(np.mean(v * v))), int(v.size))


def height_error(height, height_gt, mask=None, *, remove: str = "piston") -> np.ndarray:
    """Height residual ``height - height_gt`` after removing what integration cannot recover.

    Parameters
    ----------
    height, height_gt : (H, W) array_like
        Estimated and true heights, same unit (mm, or pixels). NaN marks unknown pixels.
    mask : (H, W) bool array_like, optional
        Pixels to compare (default: all pixels where both heights are finite).
    remove : {"piston", "plane", "none"}
        ``"piston"`` subtracts the mean difference (heights from gradients are known up to a constant);
        ``"plane"`` subtracts the least-squares plane ``a + b·col + c·row`` of the difference (also removes
        a tilt, e.g. from a light-calibration bias); ``"none"`` subtracts nothing.

    Returns
    -------
    (H, W) float32 ndarray
        Residual in the unit of the heights; NaN outside the mask and where either height is NaN.
    """
    h = np.asarray(height, dtype=np.float64)
    g = np.asarray(height_gt, dtype=np.float64)
    if h.ndim != 2:
        raise ValidationError(f"height must be (H, W), got shape {h.shape}")
    if g.shape != h.shape:
        raise ValidationError(f"height_gt must be {h.shape} like height, got shape {g.shape}")
    if remove not in HEIGHT_REMOVALS:
        raise ValidationError(f"remove={remove!r} is unknown; valid options are {HEIGHT_REMOVALS}")
    m = _mask(mask, h.shape)
    d = h - g
    valid = np.isfinite(d) & (True if m is None else m)
    if not valid.any():
        raise ValidationError("height and height_gt have no finite pixel in common inside the mask")
    if remove == "piston":
        d = d - d[valid].mean()
    elif remove == "plane":
        rows, cols = np.nonzero(valid)
        A = np.column_stack([np.ones(rows.size), cols, rows]).astype(np.float64)
        coef = np.linalg.lstsq(A, d[valid], rcond=None)[0]
        rr, cc = np.indices(h.shape)
        d = d - (coef[0] + coef[1] * cc + coef[2] * rr)
    d[~valid] = np.nan
    return d.astype(np.float32)


def height_rms(height, height_gt, mask=None, *, remove: str = "piston") -> float:
    """Root-mean-square of :func:`height_error` over the compared pixels, in the unit of the heights."""
    d = height_error(height, height_gt, mask, remove=remove).astype(np.float64)
    return float(np.sqrt(np.nanmean(d * d)))


def _mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ValidationError(f"mask must be {tuple(shape)}, got shape {m.shape}")
    return m.astype(bool)


def relief(height, *, sigma_px: float) -> np.ndarray:
    """Height minus its Gaussian-smoothed form: what is left is the microrelief (wrinkles, lines).

    A simple, documented separation for reporting and display (normalised convolution, so NaN pixels outside
    the mask neither contribute nor spread). It is not an ISO 16610 filter; measurements of roughness use the
    roughness module's standard filters.

    Parameters
    ----------
    height : (H, W) array_like
        Height (any unit), NaN where invalid.
    sigma_px : float
        Standard deviation of the Gaussian form estimate, pixels (> 0).

    Returns
    -------
    (H, W) float32 ndarray
        ``height − G_σ * height``, NaN where ``height`` is NaN.
    """
    from scipy import ndimage

    if not sigma_px > 0:
        raise ValidationError(f"sigma_px must be > 0, got {sigma_px}")
    h = np.asarray(height, dtype=np.float32)
    if h.ndim != 2:
        raise ValidationError(f"height must be (H, W), got shape {h.shape}")
    valid = np.isfinite(h)
    num = ndimage.gaussian_filter(np.where(valid, h, 0).astype(np.float32), sigma_px, mode="reflect")
    den = ndimage.gaussian_filter(valid.astype(np.float32), sigma_px, mode="reflect")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid, h - num / den, np.nan).astype(np.float32)
