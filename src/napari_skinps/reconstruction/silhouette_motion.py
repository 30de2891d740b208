"""The motion of a frame from the object's outline: textureless objects on a dark background.

A smooth object (a ball, a sphere) has no texture the phase-doubled tiles can lock on, and its shading moves with
the light, not with the object. Its outline against a dark background is the cue that moves with the object
whatever the light: the object's mask in the reference pose (the acquisition's mask) gives a signed distance
field, and each frame's outline points are fitted to its zero level by a robust Euclidean Gauss–Newton fit
(chamfer matching, Barrow et al. 1977; Borgefors 1988).

A frame's outline points come in two steps (both sampled to a fraction of a pixel):

1. the iso-contour at 10 % from the background level to the object's median (:func:`skimage.measure.find_contours`)
   — its steeper half, where a lit rim meets the background; a wide basin, it converges from no motion;
2. the gradient maxima along the gradient (edges whose position does not depend on the rim's brightness), fitted
   from the first estimate.

Points inside the outline (a shadow's edge, a terminator) are far from the mask's outline and are down-weighted by
Tukey's biweight. A rotation the outline does not constrain (a circle) is kept near zero by a small ridge: the
object's own pixels are then moved right and only the reported rotation is not the true one. Measured on real
frames moved by known motions (docs/motion.md): the object's centroid within 1.3 px (UW gray sphere) and 1.6 px
(DiLiGenT ball) of the applied motion — the rim's brightness, which changes with the light, moves the outline —
enough for photometric stereo of a smooth object (its normals change slowly), not for a textured one; the caller
applies a fit only when it shows more motion than that (``MIN_OUTLINE_SHIFT_PX``).

Public objects
--------------
silhouette_motions   per frame, the reference → frame map fitted to the reference mask's outline.
signed_distance      the signed distance (px) to a mask's outline, negative inside.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi

__all__ = ["signed_distance", "silhouette_motions"]

#: Fewest outline points that must agree with the fitted motion for a frame to be measured from its outline.
MIN_OUTLINE_POINTS = 60
#: Largest RMS distance (px) of the agreeing outline points from the mask's outline for the fit to count.
MAX_OUTLINE_RMS_PX = 1.0


def signed_distance(mask) -> np.ndarray:
    """(H, W) float32 distance (px) to the outline of ``mask`` (halfway between inside and outside pixels),
    negative inside."""
    m = np.asarray(mask, dtype=bool)
    inside, outside = ndi.distance_transform_edt(m), ndi.distance_transform_edt(~m)
    return np.where(m, 0.5 - inside, outside - 0.5).astype(np.float32)


def _contour_points(img: np.ndarray, level: float):
    """(N, 2) (col, row) points of the iso-contour at ``level`` of the smoothed image and their steepness."""
    from skimage.measure import find_contours

    g = cv2.GaussianBlur(img, (0, 0), 1.0)
    pieces = [c for c in find_contours(g, level) if len(c) > 20]  # short pieces: noise, specks
    if not pieces:
        return np.zeros((0, 2)), np.zeros(0)
    pts = np.concatenate(pieces)
    gy, gx = np.gradient(g)
    steep = ndi.map_coordinates(np.hypot(gx, gy), pts.T, order=1)
    return pts[:, ::-1], steep


def _edge_points(img: np.ndarray, rel: float = 0.1):
    """(N, 2) (col, row) gradient maxima along the gradient (a 3-point parabola across the edge) and their
    gradient magnitudes: edges above ``rel`` × the 99.5th percentile of the gradient."""
    g = cv2.GaussianBlur(img, (0, 0), 1.0)
    gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8, cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8
    G = np.hypot(gx, gy)
    r, c = np.nonzero(G > rel * np.percentile(G[::3, ::3], 99.5))
    ux, uy, g0 = gx[r, c] / G[r, c], gy[r, c] / G[r, c], G[r, c]
    ahead = ndi.map_coordinates(G, [r + uy, c + ux], order=1)
    behind = ndi.map_coordinates(G, [r - uy, c - ux], order=1)
    keep = (g0 >= ahead) & (g0 > behind)  # non-maximum suppression (Canny 1986)
    den = ahead - 2 * g0 + behind
    off = np.clip(np.where(den < 0, 0.5 * (behind - ahead) / np.where(den < 0, den, -1.0), 0.0), -0.5, 0.5)
    pts = np.column_stack([c + off * ux, r + off * uy])
    return pts[keep], g0[keep]


def _fit(points, field, weights, M0, iterations: int = 30):
    """Reference → frame map ``M`` (3×3, (col, row)) minimising the Tukey-weighted squared distance ``D(M⁻¹ p)``
    over the frame's points (``field``: (H, W, 3) float32 D, dD/dcol, dD/drow); returns (M, agreeing points, their
    RMS distance)."""
    Minv = np.linalg.inv(M0)
    c, res, w = 3.0, np.zeros(len(points)), np.zeros(len(points))
    for it in range(iterations):
        q = points @ Minv[:2, :2].T + Minv[:2, 2]
        # bilinear look-up of the field and its gradient at once (cv2.remap: 10× scipy's map_coordinates)
        at = cv2.remap(field, q[:, :1].astype(np.float32), q[:, 1:].astype(np.float32), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)[:, 0].astype(np.float64)
        res, jx, jy = at.T
        if it > 2:  # a wide window first (the basin), then Tukey's scale from the residuals
            c = max(min(c, 4.685 * 1.4826 * float(np.median(np.abs(res)))), 0.5)
        w = weights * np.clip(1 - (res / c) ** 2, 0, None) ** 2
        if w.sum() <= 0:
            break
        ctr = np.average(q, axis=0, weights=w)
        u, v = q[:, 0] - ctr[0], q[:, 1] - ctr[1]
        J = np.column_stack([jx, jy, u * jy - v * jx])  # shift (col, row) and a small rotation about ctr
        A, b = (J * w[:, None]).T @ J, -(J * w[:, None]).T @ res
        # ridge on the total rotation: one the outline does not constrain (a circle) stays ~0; 5 % of the
        # stiffness of an outline that constrains it fully
        ridge = 0.05 * np.trace(A[:2, :2]) * np.average(u * u + v * v, weights=w)
        A[2, 2] += ridge
        b[2] -= ridge * np.arctan2(Minv[1, 0], Minv[0, 0])
        delta = np.linalg.solve(A + 1e-9 * np.eye(3), b)
        R = np.array([[np.cos(delta[2]), -np.sin(delta[2])], [np.sin(delta[2]), np.cos(delta[2])]])
        step = np.eye(3)
        step[:2, :2], step[:2, 2] = R, ctr - R @ ctr + delta[:2]
        Minv = step @ Minv
        if np.abs(delta[:2]).max() < 2e-3 and abs(delta[2]) < 1e-5:  # 1e-5 rad: 0.003 px at 300 px
            break
    good = w > 0
    rms = float(np.sqrt(np.average(res[good] ** 2, weights=w[good]))) if good.any() else np.inf
    return np.linalg.inv(Minv), int(good.sum()), rms


def silhouette_motions(frames, mask, which) -> dict:
    """Per frame in ``which``, the reference → frame map (3×3, (col, row)) fitted to the outline of ``mask``.

    Parameters
    ----------
    frames : (K, H, W) ndarray
        Linear registration images.
    mask : (H, W) bool ndarray
        The object in the reference pose; its outline must not touch the frame's border.
    which : iterable of int
        The frames to fit (include the reference: the maps are made relative to it by the caller).

    Returns
    -------
    dict
        ``{k: (M, agreeing points, RMS px)}`` for each frame whose fit has at least :data:`MIN_OUTLINE_POINTS`
        agreeing points within :data:`MAX_OUTLINE_RMS_PX`; empty when the mask has no outline to fit (it fills
        the frame, or touches its border, or the object is not brighter than its background).
    """
    m = np.asarray(mask, dtype=bool)
    near = cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    if not m.any() or near.all() or m[[0, -1]].any() or m[:, [0, -1]].any() or (~near).sum() < 1000:
        return {}
    D = signed_distance(m)
    field = np.dstack([D, *np.gradient(D)[::-1]]).astype(np.float32)  # D, dD/dcol, dD/drow
    out = {}
    for k in which:
        img = np.asarray(frames[k], dtype=np.float32)
        # percentiles of every third row and column: as good, 9× faster
        bg, fg = float(np.percentile(img[::3, ::3][~near[::3, ::3]], 99)), float(np.median(img[m]))
        if not fg > 2 * bg + 1e-6:
            continue  # no contrast between the object and its background
        pts, steep = _contour_points(img, bg + 0.1 * (fg - bg))
        if len(pts) < MIN_OUTLINE_POINTS:
            continue
        M, _, _ = _fit(pts, field, (steep >= np.median(steep)).astype(float), np.eye(3))
        edges, strength = _edge_points(img / fg)
        if len(edges) >= MIN_OUTLINE_POINTS:
            M, n, rms = _fit(edges, field, strength, M)
            if n >= MIN_OUTLINE_POINTS and rms <= MAX_OUTLINE_RMS_PX:
                out[k] = (M, n, rms)
    return out
