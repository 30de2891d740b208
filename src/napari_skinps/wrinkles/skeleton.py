"""Per-label skeletons and their lengths (shared by wrinkle segmentation and measurement).

Public objects
--------------
label_interiors     labelled pixels that touch no other label (keeps skeletons inside their own wrinkle).
label_skeleton      skeleton of every label at once (skimage.morphology.skeletonize).
skeleton_length_px  tip-to-tip centre-line length of each label's skeleton (pixels).

References
----------
Zhang T. Y., Suen C. Y. (1984) A fast parallel algorithm for thinning digital patterns. Commun. ACM
27(3):236-239. doi:10.1145/357994.358023. Freeman H. (1970) Boundary encoding and processing. In: Picture
Processing and Psychopictorics, Academic Press, pp. 241-266.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage import morphology

__all__ = ["label_interiors", "label_skeleton", "skeleton_length_px"]

_EIGHT = np.ones((3, 3), dtype=bool)


def label_interiors(labels: np.ndarray) -> np.ndarray:
    """(H, W) bool: labelled pixels none of whose 8 neighbours carries another non-zero label.

    Removing the pixels where two labels touch keeps skeletons and distance transforms inside their own
    wrinkle (the distance transform of this mask is the distance to the wrinkle's boundary, px).
    """
    lab = np.asarray(labels).astype(np.int32, copy=False)
    fg = lab > 0
    big = np.iinfo(np.int32).max
    hi = ndimage.maximum_filter(lab, footprint=_EIGHT, mode="constant", cval=0)
    lo = ndimage.minimum_filter(np.where(fg, lab, big), footprint=_EIGHT, mode="constant", cval=big)
    return fg & (hi == lab) & (lo == lab)


def label_skeleton(labels: np.ndarray, *, touching: bool = True, interiors: np.ndarray | None = None) -> np.ndarray:
    """Skeleton of every label separately: (H, W) int32, the label on its centre-line pixels, else 0.

    One call of :func:`skimage.morphology.skeletonize` on :func:`label_interiors` serves all labels;
    ``touching=False`` asserts that no two labels touch (e.g. connected components) and skips that step;
    ``interiors`` passes an already computed :func:`label_interiors`.
    """
    lab = np.asarray(labels).astype(np.int32, copy=False)
    if interiors is None:
        interiors = label_interiors(lab) if touching else lab > 0
    return np.where(morphology.skeletonize(interiors), lab, 0).astype(np.int32)


def skeleton_length_px(skeleton: np.ndarray, n_labels: int, *, inner_distance=None,
                       window_px: int = 3) -> np.ndarray:
    """Centre-line length (pixels) of each label's skeleton, tip to tip.

    A thin 8-connected digital curve running at angle θ has one pixel per column (|θ| <= 45°) or per row
    (Freeman 1970), so each skeleton pixel stands for ``1 / max(|cos θ|, |sin θ|)`` pixels of length (1 along
    an axis, √2 on a diagonal), with θ the local direction from the second moments of the skeleton within
    ``±window_px``. Unlike counting links (orthogonal 1, diagonal √2), which overestimates oblique lines by up
    to 8 % (at 27°), this is exact for straight lines at every angle. If ``inner_distance`` (px, distance
    transform of the wrinkle) is given, each end point (one skeleton neighbour) adds its distance to the
    boundary (``d - 1`` px) -- a skeleton stops about half a width short of each tip -- and an isolated pixel adds
    twice it.

    Returns
    -------
    (n_labels + 1,) float64 ndarray
        Length in pixels indexed by label (entry 0 unused).

    References
    ----------
    Freeman H. (1970) Boundary encoding and processing. In: Picture Processing and Psychopictorics,
    Academic Press, pp. 241-266.
    """
    on = skeleton > 0
    rr, cc = np.nonzero(on)
    w = window_px
    bp = np.pad(on, w)
    mxx = myy = mxy = 0.0
    for dr in range(-w, w + 1):          # (2w+1)² gathers at the skeleton pixels only
        for dc in range(-w, w + 1):
            hit = bp[rr + w + dr, cc + w + dc]
            mxx = mxx + hit * (dc * dc)
            myy = myy + hit * (dr * dr)
            mxy = mxy - hit * (dc * dr)          # y up = -row
    theta = 0.5 * np.arctan2(2.0 * mxy, mxx - myy)
    per_px = 1.0 / np.maximum(np.abs(np.cos(theta)), np.abs(np.sin(theta)))
    lab = skeleton[on]
    m = n_labels + 1
    length = np.bincount(lab, weights=per_px, minlength=m)[:m]
    if inner_distance is not None:
        nb = sum(bp[rr + w + dr, cc + w + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)) - 1
        ends = np.where(nb == 1, 1.0, np.where(nb == 0, 2.0, 0.0))
        # the end pixel already counts half a pixel beyond its centre, and the boundary lies half a pixel
        # before the nearest background pixel centre measured by the distance transform: d - 1 beyond it
        beyond = np.maximum(inner_distance[on] - 1.0, 0.0)
        length += np.bincount(lab, weights=ends * beyond, minlength=m)[:m]
    return length
