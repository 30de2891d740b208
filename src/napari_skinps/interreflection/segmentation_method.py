"""The segmentation-based interreflection correction (thesis §4.6.3): replace the wrinkle gradients.

Inside the segmented wrinkles the red gradients are replaced by ``T = (1 − w)·g_red + w·(g_green + g_blue)/2``,
the result integrated, and the deeper of it and the red height kept (the pseudo-code's min rule). Dispatched by
:func:`napari_skinps.interreflection.correction.correct_interreflection` (``method="segmentation"``); Qt-free.

Public objects
--------------
SegmentationParams        parameters: segmentation, mask growth γ, weight w
grow_wrinkle_mask         grow each wrinkle region by a multiple of its own half-width
segmentation_correction   the method itself, on checked inputs (the dispatcher's signature)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..reconstruction.integration import integrate
from .gradient_spread import InterreflectionError

__all__ = ["SegmentationParams", "grow_wrinkle_mask", "segmentation_correction"]


@dataclass(frozen=True)
class SegmentationParams:
    """Segmentation-based method (thesis §4.6.3).

    Parameters
    ----------
    segmentation_method : str
        Passed to :func:`napari_skinps.wrinkles.segmentation.segment_wrinkles` when no labels are given.
    segmentation_params : dict or napari_skinps.wrinkles.segmentation.SegmentationParams, optional
        Detection parameters of ``segment_wrinkles`` (a dict is passed to its params class; lengths in mm).
    mask_growth : float
        γ ≥ 0 (dimensionless): each connected wrinkle region W_i is grown by γ times its own half-width
        ``w_i`` (the largest distance from a pixel of W_i to its border) before the gradients are replaced:
        ``W = ⋃_i {x : dist(x, W_i) ≤ γ w_i}``. A segmentation that stops at the half-depth (FWHM) of a
        Gaussian wrinkle covers only half of its depth; γ = 1 reaches ±FWHM, i.e. 94 % of the depth. 0 is
        the pseudo-code as written (the segmented pixels only). Our addition, see ``docs/interreflection.md``.
    weight : float
        w in ``T = (1 − w)·g_red + w·(g_green + g_blue)/2``, in [0, 1]. The pseudo-code's T has w = ½
        (the default); w = 1 replaces red by the green–blue mean.
    """

    segmentation_method: str = "watershed"
    segmentation_params: dict | None = None
    mask_growth: float = 1.0
    weight: float = 0.5

    def __post_init__(self):
        for name, lo, hi in (("mask_growth", 0.0, math.inf), ("weight", 0.0, 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not lo <= v <= hi:
                raise InterreflectionError(f"{name} must be a number in [{lo}, {hi}], got {v!r}")


def segmentation_correction(g: dict, *, valid, pixel_size_mm, integrator, labels, params: SegmentationParams,
                            z_red: np.ndarray, **_) -> tuple:
    """Corrected height, gradients, acted mask and diagnostics from the checked red, green, blue gradients ``g``."""
    (pr, qr), (pg, qg), (pb, qb) = (g[c] for c in ("red", "green", "blue"))
    if labels is None:
        try:
            from ..wrinkles.segmentation import segment_wrinkles
        except ImportError:
            raise InterreflectionError("no wrinkle labels given and napari_skinps.wrinkles.segmentation is not "
                                       "available; pass labels= (an (H, W) labels or boolean array)") from None
        from ..wrinkles.segmentation import SegmentationParams as _DetectionParams

        detect = params.segmentation_params
        detect = _DetectionParams(**detect) if isinstance(detect, dict) else detect
        labels = segment_wrinkles(np.where(valid, z_red, 0).astype(np.float32), pixel_size_mm=pixel_size_mm,
                                  method=params.segmentation_method, params=detect, mask=valid)
    segmented = (np.asarray(labels) > 0) & valid
    wrinkles = grow_wrinkle_mask(segmented, params.mask_growth) & valid       # our step 1b (γ = 0: as written)
    # §4.6.3 steps 1–3: T = (1 − w)·g_red + w·(g_green + g_blue)/2 on the wrinkle pixels (the pseudo-code's
    # T1, T2 with w = ½), red elsewhere.
    w = np.float32(params.weight)
    p = np.where(wrinkles, (1 - w) * pr + w * 0.5 * (pg + pb), pr).astype(np.float32)
    q = np.where(wrinkles, (1 - w) * qr + w * 0.5 * (qg + qb), qr).astype(np.float32)
    z_a = integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)     # step 4
    # Not in the pseudo-code but needed for step 6: both heights have an arbitrary offset; z_a is aligned to
    # z_red on the skin outside the wrinkles (median difference) before the min rule.
    outside = valid & ~wrinkles
    if outside.any():
        z_a = z_a + np.float32(np.median(z_red[outside] - z_a[outside]))
    z = np.where(wrinkles, np.minimum(z_a, z_red), z_red)                                   # step 6
    return z, p, q, wrinkles, {"segmented_fraction": float(segmented.mean()),
                               "corrected_fraction": float(wrinkles.mean()), "segmented_mask": segmented}



def grow_wrinkle_mask(mask, growth: float) -> np.ndarray:
    """Grow each connected wrinkle region by ``growth`` times its own half-width.

    ``W = ⋃_i {x : dist(x, W_i) ≤ γ·w_i}`` with ``w_i = max_{y ∈ W_i} dist(y, ∁W_i)`` (exact Euclidean
    distance transforms; an outside pixel is assigned to its nearest region W_i, the 8-connected components of
    the mask). Scale-free: the result does not depend on the pixel size for the same wrinkles. OpenCV's
    ``distanceTransformWithLabels`` gives the distance and the nearest region in one pass, ~2× faster than
    ``scipy.ndimage.distance_transform_edt(return_indices=True)`` + ``label`` at 1000².

    Parameters
    ----------
    mask : (H, W) bool array_like
        Segmented wrinkle pixels.
    growth : float
        γ ≥ 0; 0 returns the mask unchanged.

    Returns
    -------
    (H, W) bool ndarray
    """
    import cv2

    m = np.asarray(mask, bool)
    if growth == 0 or not m.any() or m.all():
        return m.copy()
    # distance of every pixel to the nearest wrinkle pixel and the label of that pixel's region
    dist, region = cv2.distanceTransformWithLabels(np.ascontiguousarray(~m, np.uint8), cv2.DIST_L2,
                                                   cv2.DIST_MASK_PRECISE, labelType=cv2.DIST_LABEL_CCOMP)
    inside = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    half_width = np.asarray(ndimage.maximum(inside, region * m, index=np.arange(1, int(region.max()) + 1)))
    return m | (dist <= growth * half_width[region - 1])

