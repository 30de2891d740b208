"""Wrinkle depth against a known wrinkle mask: the measure the interreflection corrections are judged by.

Photometric stereo recovers wrinkles too shallow in red light and too deep in green and blue (thesis §4.5);
the corrections of :mod:`napari_skinps.interreflection` are judged by how close each wrinkle's depth comes to
the truth. The depth of wrinkle *i* (pixels ``labels == i``) is

    ``depth_i = median(relief on the ring) − P5(relief inside)``

on the relief (the height minus its Gaussian form of σ = ``form_sigma_mm``,
:func:`napari_skinps.validation.metrics.relief`): the ring is the skin ``inner_px`` < d ≤ ``outer_px`` pixels
outside the wrinkle (4-connected dilations), P5 the 5th percentile inside (robust to single noisy pixels).
With the renderer's FWHM masks the ring lies on the wrinkle's flanks, so the measure is below the wrinkle's
nominal depth for the truth as for the result; only the two compared matter.

This is a validation measure with a mask given (the renderer's labels, a user's drawing). Wrinkle depths of a
measurement, from a segmentation and a bridged reference surface, are
:func:`napari_skinps.wrinkles.metrics.wrinkle_depth` and :func:`~napari_skinps.wrinkles.metrics.measure_wrinkles`.

Public objects
--------------
wrinkle_depths           depth (mm) of each labelled wrinkle of a height map
compare_wrinkle_depths   depths of a result and of the truth, their mean ratio and mean absolute error
WrinkleDepthComparison   the record :func:`compare_wrinkle_depths` returns
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .metrics import ValidationError, relief

__all__ = ["WrinkleDepthComparison", "compare_wrinkle_depths", "wrinkle_depths"]

#: Gaussian σ (mm) of the form removed before the depths are taken (wrinkles are < 1 mm wide).
FORM_SIGMA_MM = 2.0


def wrinkle_depths(height_mm, labels, *, pixel_size_mm: float, form_sigma_mm: float = FORM_SIGMA_MM,
                   n_wrinkles: int | None = None, inner_px: int = 2, outer_px: int = 6,
                   bottom_percentile: float = 5.0, min_pixels: int = 20) -> np.ndarray:
    """Depth of each labelled wrinkle: ring median minus the low percentile inside, on the relief.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height, mm, NaN where invalid.
    labels : (H, W) int array_like
        Wrinkle ``i`` is ``labels == i`` (1 … N); 0 is skin.
    pixel_size_mm : float
        Pixel side, mm (converts ``form_sigma_mm`` to pixels).
    form_sigma_mm : float
        σ of the Gaussian form removed first (mm); default 2 mm, the evidence script's.
    n_wrinkles : int, optional
        N, the number of wrinkles; default ``labels.max()``. A label without pixels gives NaN.
    inner_px, outer_px : int
        The ring: pixels more than ``inner_px`` and at most ``outer_px`` 4-connected steps outside the wrinkle.
    bottom_percentile : float
        Percentile of the relief inside the wrinkle taken as its bottom (5: robust to a few noisy pixels).
    min_pixels : int
        Wrinkles with fewer pixels get NaN (too small for a percentile).

    Returns
    -------
    (N,) float64 ndarray
        Depth per wrinkle, mm (positive: the bottom is below the ring); NaN for too small wrinkles.

    Raises
    ------
    ValidationError
        Mismatched shapes, a pixel size that is not positive, or an empty ring (``outer_px <= inner_px``).

    Examples
    --------
    A 30 µm deep flat-bottomed groove in flat skin:

    >>> z = np.zeros((60, 60)); z[:, 25:35] = -0.03
    >>> lab = np.zeros((60, 60), int); lab[:, 25:35] = 1
    >>> wrinkle_depths(z, lab, pixel_size_mm=0.02).round(4)
    array([0.03])
    """
    h = np.asarray(height_mm, dtype=np.float64)
    lab = np.asarray(labels)
    if h.ndim != 2 or lab.shape != h.shape:
        raise ValidationError(f"height ({h.shape}) and labels ({lab.shape}) must be (H, W) arrays of one shape")
    if not (isinstance(pixel_size_mm, (int, float, np.floating)) and pixel_size_mm > 0):
        raise ValidationError(f"pixel_size_mm must be a positive number, got {pixel_size_mm!r}")
    if not 0 <= inner_px < outer_px:
        raise ValidationError(f"the ring needs 0 <= inner_px < outer_px, got {inner_px}, {outer_px}")
    n = int(lab.max()) if n_wrinkles is None else int(n_wrinkles)
    rel = relief(h, sigma_px=form_sigma_mm / pixel_size_mm)
    out = np.full(max(n, 0), np.nan)
    for i in range(1, n + 1):
        m = lab == i
        if m.sum() < min_pixels:
            continue
        near = ndimage.binary_dilation(m, iterations=inner_px) if inner_px else m
        ring = ndimage.binary_dilation(m, iterations=outer_px) & ~near
        out[i - 1] = np.nanmedian(rel[ring]) - np.nanpercentile(rel[m], bottom_percentile)
    return out


@dataclass(frozen=True, eq=False)
class WrinkleDepthComparison:
    """Depths of a result against the truth (:func:`compare_wrinkle_depths`).

    Attributes
    ----------
    depth_mm, true_depth_mm : (N,) float64 ndarray
        Per wrinkle, mm (NaN for too small wrinkles).
    ratio : float
        Mean of ``depth / true depth`` (1 = exact, < 1 too shallow).
    mean_abs_error_mm : float
        Mean of ``|depth − true depth|``, mm.
    """

    depth_mm: np.ndarray
    true_depth_mm: np.ndarray
    ratio: float
    mean_abs_error_mm: float


def compare_wrinkle_depths(height_mm, true_height_mm, labels, *, pixel_size_mm: float,
                           **options) -> WrinkleDepthComparison:
    """Wrinkle depths of ``height_mm`` and ``true_height_mm`` on the same labels, and how far apart they are.

    Parameters
    ----------
    height_mm, true_height_mm : (H, W) array_like
        The result and the truth (mm, NaN where invalid).
    labels : (H, W) int array_like
        The wrinkles (``labels == i``), e.g. the renderer's ``wrinkle_labels``.
    pixel_size_mm : float
    **options
        Passed to :func:`wrinkle_depths` (``form_sigma_mm``, ``n_wrinkles``, ring, percentile).

    Returns
    -------
    WrinkleDepthComparison
    """
    d = wrinkle_depths(height_mm, labels, pixel_size_mm=pixel_size_mm, **options)
    t = wrinkle_depths(true_height_mm, labels, pixel_size_mm=pixel_size_mm, **options)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = d / t
    both = np.isfinite(ratio)
    return WrinkleDepthComparison(depth_mm=d, true_depth_mm=t,
                                  ratio=float(np.mean(ratio[both])) if both.any() else float("nan"),
                                  mean_abs_error_mm=float(np.mean(np.abs(d - t)[both])) if both.any()
                                  else float("nan"))
