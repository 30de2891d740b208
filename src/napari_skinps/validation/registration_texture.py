"""The ICP on the texture (``register(..., icp_highpass_mm=...)``, Qt-free): form removed over the surface both maps
share, then the tilt and piston fitted on the full heights with the lateral transform kept.

Why: when the two maps' relief differs in amplitude (a follow-up visit 20 % shallower; the synthetic study's
0.35 mm RMS form against its 27 µm texture), an ICP on the full heights explains the form's change by moving
laterally — a lateral scale of 1/√0.8 = 1.118 when it may rescale, a rigid ICP that never settles (issue 17,
S039 of the 100 × 500² study). The texture (wrinkles, furrows) alone fixes where a point lies.

Public objects
--------------
common_highpass   both maps' texture over their common surface (the reference's border band left out)
fit_vertical      tilt and piston on the full heights, the lateral transform kept
"""

from __future__ import annotations

import numpy as np

from .registration_coarse import affine, fill_nan, highpass

__all__ = ["common_highpass", "fit_vertical"]


def common_highpass(h, ref, M2, ps: float, rps: float, sigma_mm: float):
    """The ICP's texture: both maps minus their plane and their Gaussian mean (σ ``sigma_mm``,
    :func:`~.registration_coarse.highpass`) over the surface they share at the coarse transform ``M2``
    (reference mm → ours); NaN elsewhere, and the reference's also within 2σ of that common border.

    A mean taken on one side of a curved surface (near a border) differs from the centred one, and differently in
    the two maps, whose borders are not the same pixels: those border pixels would pull the ICP's rotation and
    scale (on a 5 mm reference: 0.2° and 0.6 % with each map's own border, 0.2 % with the common one, 0.03 %
    with the border band left out)."""
    from scipy import ndimage

    def seen_by(valid, shape, M, ps_from, ps_to):
        """Which pixels of a (shape, ps_to) grid land, through ``M`` (their mm → the other's mm), on ``valid``."""
        rows, cols = np.indices(shape)
        x, y = cols * ps_to, -rows * ps_to
        xo, yo = M[0, 0] * x + M[0, 1] * y + M[0, 2], M[1, 0] * x + M[1, 1] * y + M[1, 2]
        return ndimage.map_coordinates(valid.astype(np.float32), [-yo / ps_from, xo / ps_from], order=1,
                                       cval=0.0) > 0.5

    v_h, v_ref = np.isfinite(h), np.isfinite(ref)
    common_h = v_h & seen_by(v_ref, h.shape, np.linalg.inv(M2), rps, ps)
    common_ref = v_ref & seen_by(v_h, ref.shape, M2, ps, rps)
    inner = ndimage.distance_transform_edt(np.pad(common_ref, 1))[1:-1, 1:-1] > 2 * sigma_mm / rps
    if common_h.sum() < 64 or inner.sum() < 64:  # the coarse placement is off our map: the ICP reports it
        common_h, common_ref, inner = v_h, v_ref, v_ref
    return (highpass(_detrend(h, common_h), common_h, sigma_mm / ps),
            np.where(inner, highpass(_detrend(ref, common_ref), common_ref, sigma_mm / rps), np.nan))


def _detrend(z, mask):
    """``z`` minus its least-squares plane over ``mask`` (so a relative tilt of the maps leaves no border bias)."""
    rows, cols = np.nonzero(mask)
    A = np.column_stack([np.ones(rows.size), rows, cols])
    c = np.linalg.lstsq(A, z[rows, cols], rcond=None)[0]
    r, k = np.indices(z.shape)
    return z - (c[0] + c[1] * r + c[2] * k)


def fit_vertical(T, src, height, ps: float, rounds: int = 3) -> np.ndarray:
    """``T`` with the tilt and piston that best put the full-height reference points ``src`` onto our full
    ``height`` (the lateral fit kept; ``icp_highpass_mm``).

    The gap ``h(x, y) − z`` at the transformed points is fitted by a plane ``a·x + b·y + c`` (least squares,
    pairs beyond 3 × the median |residual| trimmed, as in the ICP); the tilt is applied as the rotation of
    rotation vector ``(b, −a, 0)`` about the points' centroid (its first order adds ``a·x + b·y`` to z), the
    piston as a shift in z. A few rounds: the small rotation moves the points laterally by tilt × height."""
    from scipy import ndimage
    from scipy.spatial.transform import Rotation

    h = np.asarray(height, dtype=np.float64)
    filled, valid = fill_nan(h), np.isfinite(h).astype(np.float32)
    for _ in range(rounds):
        p = affine(T, src)
        coords = [-p[:, 1] / ps, p[:, 0] / ps]
        inside = ndimage.map_coordinates(valid, coords, order=1, cval=0.0) > 0.999
        if inside.sum() < 10:
            return T
        gap = ndimage.map_coordinates(filled, coords, order=1)[inside] - p[inside, 2]
        c = p[inside].mean(axis=0)
        A = np.column_stack([np.ones(gap.size), p[inside, 0] - c[0], p[inside, 1] - c[1]])
        coef = np.linalg.lstsq(A, gap, rcond=None)[0]
        keep = np.abs(gap - A @ coef) <= 3.0 * np.median(np.abs(gap - A @ coef)) + 1e-12
        piston, a, b = np.linalg.lstsq(A[keep], gap[keep], rcond=None)[0]
        dT = np.eye(4)
        dT[:3, :3] = Rotation.from_rotvec([b, -a, 0.0]).as_matrix()
        dT[:3, 3] = c - dT[:3, :3] @ c + [0.0, 0.0, piston]
        T = dT @ T
    return T
