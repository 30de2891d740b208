"""Per-wrinkle measurements of a labelled height map (length, width, depth, cross-section, volume, orientation).

Public objects
--------------
WRINKLE_COLUMNS     column name -> unit of the table returned by :func:`measure_wrinkles`.
measure_wrinkles    one row per wrinkle label, as a dict of (N,) arrays (usable as napari layer ``features``);
                    with ``return_fields=True`` also the per-pixel :class:`WrinkleFields` they were summed from.
WrinkleFields       per-pixel depth, centre line and tips of the labelled wrinkles (mm, px).
totals_in_region    centre-line length (mm) and volume (mm³) of the wrinkles' parts inside a region: the
                    per-ROI wrinkle numbers clipped to the ROI like its area fraction.
wrinkle_depth       depth map (mm) below the surrounding reference surface with the wrinkles bridged.

Definitions (docs/segmentation.md gives the equations): the reference surface is the ISO 16610-61 Gaussian
low-pass (cut-off ``reference_cutoff_mm``) of the height computed by normalised convolution with zero weight on
every wrinkle and on a margin around it (the largest wrinkle width), so it bridges the wrinkle at the
level of the surrounding skin; depth ``D = reference - z``. Length is measured along the skeleton
(skimage.morphology.skeletonize; 1 px per pixel along an axis, √2 px on a diagonal, from the local direction),
the mean width as area / length, the maximum width from the Euclidean distance transform on the skeleton
(``2 d - ½`` px), orientation from the second central moments.

References
----------
Zhang T. Y., Suen C. Y. (1984) A fast parallel algorithm for thinning digital patterns. Commun. ACM
27(3):236-239. doi:10.1145/357994.358023 (skeleton). ISO 16610-61:2015 (Gaussian reference surface).
ISO 25178-2:2012 §4.4 (void volume below a reference, here the bridged reference surface).
Thesis §2.7 and §4.6.4 (wrinkle depth and width as skin ageing markers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .skeleton import label_interiors, label_skeleton, skeleton_length_px
from .valleys import SegmentationError, check_height, check_pixel_size, valley_depth

__all__ = ["WRINKLE_COLUMNS", "WrinkleFields", "measure_wrinkles", "totals_in_region", "wrinkle_depth"]

#: column -> unit of :func:`measure_wrinkles` (``"1"`` = dimensionless).
WRINKLE_COLUMNS = {
    "label": "1",
    "length_mm": "mm",
    "mean_width_mm": "mm",
    "max_width_mm": "mm",
    "mean_depth_mm": "mm",
    "max_depth_mm": "mm",
    "cross_section_mm2": "mm²",
    "volume_mm3": "mm³",
    "orientation_deg": "deg",
    "area_mm2": "mm²",
    "centroid_row_mm": "mm",
    "centroid_col_mm": "mm",
}


@dataclass(frozen=True, eq=False)
class WrinkleFields:
    """The per-pixel fields :func:`measure_wrinkles` sums per wrinkle (kept to clip the sums to a region).

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Wrinkle labels on the valid pixels (0 elsewhere).
    depth_mm : (H, W) ndarray
        Depth below the bridged reference (mm), NaN at invalid pixels.
    skeleton : (H, W) int32 ndarray
        Centre lines (the label on centre-line pixels, else 0).
    tip_distance_px : (H, W) ndarray
        Distance to the wrinkle's boundary (px) at the centre line's true tips (ends of the whole wrinkle's
        centre line), 0 elsewhere: a cut made by a region's border adds no tip length.
    pixel_size_mm : float
    """

    labels: np.ndarray
    depth_mm: np.ndarray
    skeleton: np.ndarray
    tip_distance_px: np.ndarray
    pixel_size_mm: float


def totals_in_region(fields: WrinkleFields, region) -> tuple[float, float]:
    """Centre-line length (mm) and volume (mm³) of every wrinkle's part inside ``region``.

    The length is :func:`napari_skinps.wrinkles.skeleton.skeleton_length_px` of the centre-line pixels inside
    the region (a tip inside it adds its half width, a cut by its border adds nothing); the volume is
    ``Σ max(D, 0)·Δx²`` over the wrinkle pixels inside it. So a 25 mm ROI across a 48 mm wrinkle reports
    25 mm, as its area fraction counts only the wrinkle pixels inside it.

    Parameters
    ----------
    fields : WrinkleFields
        From ``measure_wrinkles(..., return_fields=True)``.
    region : (H, W) bool array_like
        The region's pixels (e.g. an ROI's valid pixels).

    Returns
    -------
    (float, float)
        Length in mm, volume in mm³ (0 when no wrinkle pixel lies inside).
    """
    region = np.asarray(region, dtype=bool)
    dx = fields.pixel_size_mm
    skel = np.where(region, fields.skeleton, 0)
    length = float(skeleton_length_px(skel, int(skel.max()), inner_distance=fields.tip_distance_px)[1:].sum()) \
        if skel.any() else 0.0
    inside = region & (fields.labels > 0)
    volume = float(np.sum(np.maximum(np.nan_to_num(fields.depth_mm[inside]), 0.0))) * dx * dx
    return length * dx, volume


def _true_tips(skel: np.ndarray, d_in: np.ndarray) -> np.ndarray:
    """``d_in`` at the skeleton's end points (fewer than two 8-neighbours on the same centre line), else 0."""
    on = skel > 0
    nb = ndimage.convolve(on.astype(np.int16), np.ones((3, 3), np.int16), mode="constant") - on
    return np.where(on & (nb <= 1), d_in, 0.0)


def _check_labels(labels, shape) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.shape != shape:
        raise SegmentationError(f"labels must have the shape of height_mm {shape}, got {lab.shape}")
    if not np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool:
        raise SegmentationError(f"labels must be an integer array (0 = background), got dtype {lab.dtype}")
    if lab.size and lab.min() < 0:
        raise SegmentationError(f"labels must be >= 0, got a minimum of {int(lab.min())}")
    if lab.size and lab.max() > np.iinfo(np.int32).max:
        raise SegmentationError(f"labels must fit in int32, got a maximum of {int(lab.max())}")
    return lab.astype(np.int32)


def _inner_distance(inner: np.ndarray) -> np.ndarray:
    """Distance (px) of each wrinkle pixel to its wrinkle's boundary (``inner`` = :func:`label_interiors`);
    the image border counts as boundary."""
    import cv2  # OpenCV's exact Euclidean transform (Felzenszwalb) is 2-5x faster than scipy's

    padded = np.pad(inner, 1)
    d32 = cv2.distanceTransform(padded.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    if d32.size and d32.max() >= 2000:  # d² no longer recoverable from float32: scipy's float64 transform
        return ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    # d² is an integer, exact after rounding below 2000 px: the same float64 distances as scipy's
    return np.sqrt(np.rint(d32.astype(np.float64) ** 2))


def _exclusion(lab: np.ndarray, margin_px: np.ndarray) -> np.ndarray:
    """Each wrinkle dilated by a square of half-width ``margin_px[label]`` (its own margin).

    A light loop over the wrinkles: each is dilated inside its bounding box grown by its margin, with
    separable running maxima (O(box area)).
    """
    out = np.zeros(lab.shape, dtype=bool)
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        r = max(1, int(round(margin_px[k])))
        box = tuple(slice(max(0, s.start - r), s.stop + r) for s in sl)
        m = (lab[box] == k).astype(np.uint8)
        for ax in (0, 1):
            m = ndimage.maximum_filter1d(m, 2 * r + 1, axis=ax, mode="constant")
        out[box] |= m > 0
    return out


def wrinkle_depth(height_mm, labels, *, pixel_size_mm: float, mask=None,
                  reference_cutoff_mm: float = 2.5) -> np.ndarray:
    """Depth below the surrounding reference surface (mm, positive in valleys), wrinkles bridged.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map in mm; NaN = invalid.
    labels : (H, W) integer array_like
        Wrinkle labels (0 = background).
    pixel_size_mm : float
        Pixel pitch in mm.
    mask : (H, W) bool array_like, optional
        Valid pixels / ROI (True = use).
    reference_cutoff_mm : float
        Cut-off λc (mm) of the Gaussian reference surface; several times the widest wrinkle.

    Returns
    -------
    (H, W) float64 ndarray
        ``D = reference - z`` in mm, NaN at invalid pixels.
    """
    dx = check_pixel_size(pixel_size_mm)
    z, valid = check_height(height_mm, mask)
    lab = np.where(valid, _check_labels(labels, z.shape), 0)
    fg = lab > 0
    d_max = _label_max(_inner_distance(label_interiors(lab))[fg], lab[fg], int(lab.max()))
    return _depth(z, valid, lab, dx, reference_cutoff_mm, d_max)


def _label_max(values: np.ndarray, lab: np.ndarray, n: int) -> np.ndarray:
    """(n + 1,) maximum of ``values`` per label (0 where a label has no pixel); unbuffered ``np.maximum.at``."""
    out = np.full(n + 1, -np.inf)
    np.maximum.at(out, lab, values)
    return np.where(np.isfinite(out), out, 0.0)


def _depth(z, valid, lab, dx, cutoff_mm, d_max):
    """Depth below the reference with every wrinkle and a margin of its own width around it excluded.

    ``d_max[label]`` is the wrinkle's largest distance to its boundary (px); its margin ``2 d_max + ½`` px (a
    Gaussian groove falls to 1 % of its depth 1.3 FWHM from its centre line) is capped at ``λc / 2`` so that
    a large painted region cannot exclude the whole map; a margin wider than needed would make the bridged
    reference miss the skin's curvature.
    """
    if not lab.any():
        return valley_depth(z, pixel_size_mm=dx, cutoff_mm=cutoff_mm, mask=valid)
    margin = np.minimum(2.0 * d_max + 0.5, 0.5 * cutoff_mm / dx)
    ex = _exclusion(lab, margin)
    return valley_depth(z, pixel_size_mm=dx, cutoff_mm=cutoff_mm, mask=valid, exclude=ex)


def measure_wrinkles(height_mm, labels, *, pixel_size_mm: float, mask=None,
                     reference_cutoff_mm: float = 2.5, return_fields: bool = False):
    """Measure every labelled wrinkle: length, widths, depths, cross-section, volume, orientation, area.

    Parameters
    ----------
    height_mm : (H, W) array_like of float
        Height map in mm (z toward the camera); NaN = invalid.
    labels : (H, W) integer array_like
        Wrinkle labels, 0 = background (e.g. :func:`napari_skinps.wrinkles.segmentation.segment_wrinkles` output or
        a hand-painted napari Labels layer).
    pixel_size_mm : float
        Pixel pitch in mm.
    mask : (H, W) bool array_like, optional
        ROI / valid pixels (True = use); wrinkle pixels outside it are ignored.
    reference_cutoff_mm : float
        Cut-off λc (mm) of the reference surface the depths are measured from (default 2.5 mm: with the wrinkles bridged a short cut-off follows the skin form best; 5 mm overestimates depths by up to 6 % on the renderer).
    return_fields : bool
        Also return the :class:`WrinkleFields` (for :func:`totals_in_region`).

    Returns
    -------
    dict of str -> (N,) ndarray
        One entry per :data:`WRINKLE_COLUMNS` key, one row per label with at least one valid pixel, in
        increasing label order (``"label"`` int32, the rest float64, units as in ``WRINKLE_COLUMNS``):
        ``length_mm`` centre-line (skeleton) length tip to tip; ``mean_width_mm`` ``area / length`` (the
        local width averaged along the centre line); ``max_width_mm`` maximum over the skeleton of
        ``(2 d - ½)·Δx`` (``d`` = distance transform to the wrinkle's boundary, px); ``mean_depth_mm`` mean depth over the skeleton (centre line),
        ``max_depth_mm`` maximum over the wrinkle; ``volume_mm3`` ``Σ max(D, 0)·Δx²`` over the wrinkle;
        ``cross_section_mm2`` ``volume / length`` (the integrated depth across the wrinkle, averaged along it);
        ``orientation_deg`` major axis of the second moments, 0° along +x (columns), counter-clockwise
        positive with y up, in (-90, 90]; ``area_mm2``; ``centroid_row_mm``/``centroid_col_mm`` in the
        napari world frame (pixel centres at index · pixel size). With ``return_fields``: ``(table, fields)``.

    Raises
    ------
    SegmentationError
        Missing or non-positive pixel size, labels of another shape or a non-integer dtype, negative labels,
        mask of another shape, no valid pixel.
    """
    dx = check_pixel_size(pixel_size_mm)
    z, valid = check_height(height_mm, mask)
    lab = np.where(valid, _check_labels(labels, z.shape), 0)
    n = int(lab.max())
    counts = np.bincount(lab.ravel(), minlength=n + 1)
    ids = np.flatnonzero(counts[1:]) + 1
    if ids.size == 0:
        empty = {k: np.zeros(0, dtype=np.int32 if k == "label" else np.float64) for k in WRINKLE_COLUMNS}
        zero = np.zeros(z.shape)
        fields = WrinkleFields(lab, zero, lab, zero, dx)
        return (empty, fields) if return_fields else empty

    inner = label_interiors(lab)
    d_in = _inner_distance(inner)
    skel = label_skeleton(lab, interiors=inner)
    on = skel > 0
    sk_lab = skel[on]
    width_px = 2.0 * d_in[on] - 0.5
    max_w = _label_max(width_px, sk_lab, n)
    depth = _depth(z, valid, lab, dx, reference_cutoff_mm, (max_w + 0.5) / 2)   # d_max on the skeleton
    sk_n = np.bincount(sk_lab, minlength=n + 1).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_d = np.bincount(sk_lab, weights=np.nan_to_num(depth[on]), minlength=n + 1) / sk_n
    length = skeleton_length_px(skel, n, inner_distance=d_in) * dx
    fgm = lab > 0
    lf = lab[fgm]
    dval = np.nan_to_num(depth[fgm])
    max_d = _label_max(dval, lf, n)
    volume = np.bincount(lf, weights=np.maximum(dval, 0.0), minlength=n + 1) * dx * dx
    area = counts * dx * dx

    rows, cols = np.nonzero(fgm)
    cnt = counts.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mr = np.bincount(lf, weights=rows, minlength=n + 1) / cnt
        mc = np.bincount(lf, weights=cols, minlength=n + 1) / cnt
        x, y = cols - mc[lf], -(rows - mr[lf])           # project frame: x right, y up
        mu20 = np.bincount(lf, weights=x * x, minlength=n + 1) / cnt
        mu02 = np.bincount(lf, weights=y * y, minlength=n + 1) / cnt
        mu11 = np.bincount(lf, weights=x * y, minlength=n + 1) / cnt
        cross = volume / length                           # mean integrated depth across (mm²)
        mean_w = area / length                            # mean local width along the centre line (mm)
    theta = np.degrees(0.5 * np.arctan2(2.0 * mu11, mu20 - mu02))   # in (-90, 90]
    theta = np.where(theta <= -90.0, theta + 180.0, theta)
    out = {
        "label": ids.astype(np.int32),
        "length_mm": length[ids],
        "mean_width_mm": mean_w[ids],
        "max_width_mm": max_w[ids] * dx,
        "mean_depth_mm": mean_d[ids],
        "max_depth_mm": max_d[ids],
        "cross_section_mm2": cross[ids],
        "volume_mm3": volume[ids],
        "orientation_deg": theta[ids],
        "area_mm2": area[ids].astype(np.float64),
        "centroid_row_mm": mr[ids] * dx,
        "centroid_col_mm": mc[ids] * dx,
    }
    if return_fields:
        return out, WrinkleFields(lab, depth, skel, _true_tips(skel, d_in), dx)
    return out

