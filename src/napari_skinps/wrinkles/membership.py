"""Which wrinkles belong to an ROI, and the per-ROI wrinkle numbers (count, density, area fraction, totals).

Public objects
--------------
MEMBERSHIP_RULES      registry ``rule -> f(centroid_inside, overlap_fraction) -> member?`` (vectorised):
                      ``"centroid"`` -- the pixel nearest to the wrinkle's centroid (mean row, col of its pixels)
                      lies in the ROI, so ROIs that tile a map share out every wrinkle exactly once;
                      ``"overlap"`` -- at least half of the wrinkle's pixels lie in the ROI (a wrinkle split
                      50 / 50 belongs to both).
WRINKLE_TOTALS        per-ROI total -> the wrinkle-table column it sums (``napari_skinps.wrinkles.metrics.WRINKLE_COLUMNS``).
label_geometry        rounded centroid and pixel count of every label (vectorised with ``np.bincount``).
wrinkle_roi_numbers   count, density (1/cm²), area fraction (%), total length (mm) and volume (mm³) of one ROI.

Used by :func:`napari_skinps.roughness.measurement.measure`; docs/measurement.md defines the numbers.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MEMBERSHIP_RULES", "WRINKLE_TOTALS", "label_geometry", "wrinkle_roi_numbers"]

#: rule -> ``f(centroid_inside (n,) bool, overlap_fraction (n,) float) -> (n,) bool``.
MEMBERSHIP_RULES = {
    "centroid": lambda centroid_inside, overlap: centroid_inside,
    "overlap": lambda centroid_inside, overlap: overlap >= 0.5,
}

#: per-ROI total -> summed wrinkle-table column.
WRINKLE_TOTALS = {"wrinkle_total_length": "length_mm", "wrinkle_total_volume": "volume_mm3"}


def label_geometry(labels, ids):
    """Rounded centroid and pixel count of each label.

    Parameters
    ----------
    labels : (H, W) int ndarray
        Wrinkle labels, 0 = background, non-negative.
    ids : (n,) int ndarray
        Labels to describe (each present in ``labels``).

    Returns
    -------
    rows, cols : (n,) int ndarray
        Pixel nearest to each label's centroid (mean row, mean column of its pixels).
    count : (n,) float ndarray
        Pixels per label.
    """
    flat = labels.ravel()
    n = int(flat.max()) + 1 if flat.size else 1
    count = np.bincount(flat, minlength=n).astype(np.float64)
    rr, cc = np.indices(labels.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.bincount(flat, weights=rr.ravel(), minlength=n) / count
        c = np.bincount(flat, weights=cc.ravel(), minlength=n) / count
    return (np.clip(np.rint(r[ids]), 0, labels.shape[0] - 1).astype(int),
            np.clip(np.rint(c[ids]), 0, labels.shape[1] - 1).astype(int), count[ids])


def wrinkle_roi_numbers(roi_pixels, roi_ok, labels, table, geometry, rule, area_mm2):
    """Wrinkle numbers of one ROI and its member labels.

    Parameters
    ----------
    roi_pixels : (H, W) bool ndarray
        The ROI's pixels (membership is geometric: invalid pixels inside the ROI still count).
    roi_ok : (H, W) bool ndarray
        The ROI's valid pixels (denominator of the area fraction).
    labels : (H, W) int ndarray
        Wrinkle labels.
    table : Mapping[str, (n,) ndarray]
        Per-wrinkle columns with ``"label"`` and the :data:`WRINKLE_TOTALS` columns.
    geometry : tuple or None
        :func:`label_geometry` of ``table["label"]`` (None when there is no wrinkle).
    rule : callable
        A :data:`MEMBERSHIP_RULES` entry.
    area_mm2 : float
        Valid area of the ROI in mm² (density denominator).

    Returns
    -------
    values : dict
        ``wrinkle_count`` (1), ``wrinkle_density`` (per cm²), ``wrinkle_area_fraction`` (% of valid pixels that
        are wrinkle pixels, any wrinkle), ``wrinkle_total_length`` (mm), ``wrinkle_total_volume`` (mm³).
    members : tuple of int
        Member labels.
    """
    ids = table["label"]
    if ids.size:
        rows, cols, npx = geometry
        overlap = np.bincount(labels[roi_pixels], minlength=int(labels.max()) + 1)[ids] / npx
        sel = np.asarray(rule(roi_pixels[rows, cols], overlap), dtype=bool)
    else:
        sel = np.zeros(0, bool)
    n_ok = int(np.count_nonzero(roi_ok))
    values = {"wrinkle_count": float(sel.sum()), "wrinkle_density": float(sel.sum()) / (area_mm2 / 100.0),
              "wrinkle_area_fraction": 100.0 * np.count_nonzero(roi_ok & (labels > 0)) / n_ok}
    for out, col in WRINKLE_TOTALS.items():
        values[out] = float(np.nansum(table[col][sel])) if col in table else math.nan
    return values, tuple(int(i) for i in ids[sel])
