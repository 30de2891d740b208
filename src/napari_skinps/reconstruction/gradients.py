"""Conversions between unit surface normals and surface gradients.

Public objects
--------------
normals_to_gradients  unit normals -> gradients ``(p, q)``, steep normals clipped to ``max_slope`` (no warnings).
gradients_to_normals  gradients ``(p, q)`` -> unit normals.
GradientError         raised for invalid input (a ``ValueError``).

Frame: x right (column index increasing), y up (row index decreasing), z toward the camera. Gradients are
dimensionless: ``p = dz/dx = -nx/nz`` (along columns), ``q = dz/dy = -ny/nz`` (y up, so ``q = -dz/drow``).
A normal ``n`` and the gradients are related by ``n = (-p, -q, 1) / sqrt(p² + q² + 1)``.
"""

from __future__ import annotations

import numpy as np

from ..errors import SkinpsError

__all__ = ["GradientError", "gradients_to_normals", "normals_to_gradients"]


class GradientError(SkinpsError, ValueError):
    """Invalid normals / gradients input; the message names the argument and its actual value."""


def normals_to_gradients(normals, *, mask=None, max_slope: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Surface gradients from unit normals: ``p = -nx/nz``, ``q = -ny/nz``.

    Parameters
    ----------
    normals : (H, W, 3) array_like
        Normals, camera frame (x right, y up, z toward the camera); need not be unit length.
    mask : (H, W) bool array_like, optional
        Where the normals are valid; gradients are 0 elsewhere.
    max_slope : float
        Largest gradient magnitude ``sqrt(p² + q²)`` (10 ≈ 84.3°). Steeper normals, including those with
        ``nz <= 0``, keep their direction and get this magnitude.

    Returns
    -------
    p, q : (H, W) float32 ndarray
        ``p = dz/dx`` (x right, along columns), ``q = dz/dy`` (y up, against rows); dimensionless. 0 outside
        ``mask`` and where no direction is defined (``nx = ny = 0`` with ``nz <= 0``, non-finite normals).

    Notes
    -----
    Emits no floating-point ``RuntimeWarning`` (division by zero, overflow, invalid) for any finite or
    non-finite input; such pixels get 0 as documented above.

    Examples
    --------
    >>> p, q = normals_to_gradients([[[0.6, 0.0, 0.8], [1.0, 0.0, 0.0]]], max_slope=5.0)
    >>> p.round(4).tolist(), bool(np.all(q == 0))
    ([[-0.75, -5.0]], True)
    """
    n = np.asarray(normals, dtype=np.float32)
    if n.ndim != 3 or n.shape[2] != 3:
        raise GradientError(f"normals must be (H, W, 3), got shape {n.shape}")
    if not max_slope > 0:
        raise GradientError(f"max_slope must be > 0, got {max_slope}")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != n.shape[:2]:
            raise GradientError(f"mask must be {n.shape[:2]} like the normals, got shape {mask.shape}")
        mask = mask.astype(bool, copy=False)
    nx, ny, nz = (n[..., i].copy() for i in range(3))  # C-order copies: strided views are ~3× slower below
    # Every floating-point condition is expected here (nz = 0, tiny or huge non-unit vectors, NaN / inf);
    # pixels without a finite result are set to 0 below.
    with np.errstate(all="ignore"):
        # steep ⇔ |(nx, ny)| >= max_slope·nz, tested on squares (np.hypot is 5× slower than the products)
        t2 = nx * nx
        t2 += ny * ny
        steep = nz * nz * np.float32(max_slope**2) <= t2
        steep |= nz <= 0
        idx = np.flatnonzero(steep) if steep.any() else None
        if idx is not None:  # rare: redone in float64 (float32 squares under/overflow for non-unit vectors)
            sx, sy, sz = (c.flat[idx].astype(np.float64) for c in (nx, ny, nz))
            r = np.hypot(sx, sy)
            clamp = (sz <= 0) | (r >= max_slope * sz)  # direction-keeping clamp; nx = ny = 0 there: gradient 0
            f = np.where(clamp, -max_slope / np.where(r == 0, np.inf, r), -1 / sz)
            sx *= f
            sy *= f
        scale = np.reciprocal(nz, out=nz)
        p = np.multiply(nx, scale, out=nx)
        q = np.multiply(ny, scale, out=ny)
        np.negative(p, out=p)
        np.negative(q, out=q)
        if idx is not None:
            p.flat[idx] = sx
            q.flat[idx] = sy
    good = np.isfinite(p)
    good &= np.isfinite(q)
    if mask is not None:
        good &= mask
    np.copyto(p, 0, where=~good)
    np.copyto(q, 0, where=~good)
    return p, q


def gradients_to_normals(p, q) -> np.ndarray:
    """Unit normals ``(-p, -q, 1) / sqrt(p² + q² + 1)`` from gradients.

    Parameters
    ----------
    p, q : (H, W) array_like
        ``p = dz/dx`` (x right), ``q = dz/dy`` (y up); dimensionless. Non-finite values give NaN normals.

    Returns
    -------
    (H, W, 3) float32 ndarray
        Unit normals, camera frame (x right, y up, z toward the camera).
    """
    p, q = np.asarray(p, dtype=np.float32), np.asarray(q, dtype=np.float32)
    if p.shape != q.shape:
        raise GradientError(f"p and q must have the same shape, got {p.shape} and {q.shape}")
    inv = 1 / np.sqrt(p * p + q * q + 1)
    return np.stack([-p * inv, -q * inv, inv], axis=-1).astype(np.float32)
