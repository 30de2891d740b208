"""Gradient-spread interreflection correction in gradient space (thesis §4.7.3, Fig. 4.13, Appendix B.2).

The integrator-free half of the ``"gradient_spread"`` method of :mod:`napari_skinps.interreflection.correction`: from the
red, green and blue gradients, the per-pixel path parameter t along the red → green (→ blue) search curve that
minimises the integrability residual plus a prior and a smoothness term, solved as one sparse least-squares
problem (Gauss–Newton + matrix-free CG). Equations: ``docs/interreflection.md``. Qt-free.

Public objects
--------------
spread_gradients        red, green, blue gradients → corrected gradients (p, q) and t
GradientSpreadParams    frozen record of the method's parameters
SPREAD_PATHS            the search curves (``GradientSpreadParams.path``): linear, quadratic
integrability_residual  discrete curl ``∂p/∂y − ∂q/∂x`` on the cell grid (Dong & Liang constraint)
InterreflectionError    invalid input (a ``ValueError``), shared with :mod:`napari_skinps.interreflection.correction`

References
----------
.. [Thesis] §4.7.3 (eqs. 4.3–4.9, Fig. 4.13), Appendix B.2 (``|r·P(c,r) − c·Q(c,r)|``).
.. [DL] Q. Dong, J. Liang (thesis refs. [113, 114]): ``r·P = c·Q`` for the gradients of a height field; by
   Parseval ``Σ|r·P − c·Q|² ∝ ‖∂p/∂y − ∂q/∂x‖²``.
.. [ISO] ISO 16610-61 areal Gaussian filter, σ = λc·√(ln 2/(2π²)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import linalg as splinalg

from .errors import InterreflectionError

__all__ = ["SPREAD_PATHS", "GradientSpreadParams", "InterreflectionError", "integrability_residual",
           "spread_gradients"]

#: ISO 16610-61 Gaussian: σ = λc · √(ln 2 / (2π²)).
_SIGMA_PER_CUTOFF = math.sqrt(math.log(2) / (2 * math.pi ** 2))
#: Search curves in gradient space (:attr:`GradientSpreadParams.path`).
SPREAD_PATHS = ("linear", "quadratic")
#: ``cg_maxiter`` that turns the integrability optimisation on (truncated CG ~1 µm from converged; the dock's box).
OPTIMISED_CG_ITERATIONS = 4


@dataclass(frozen=True)
class GradientSpreadParams:
    """Gradient-spread method (thesis §4.7.3); the energy is in ``docs/interreflection.md``.

    Parameters
    ----------
    path : {"linear", "quadratic"}
        Search curve of each pixel in gradient space (Fig. 4.13): the line red → green, ``g(t) = g_r + tΔ_g``,
        or the quadratic through red (t = 0), green (t = 1) and blue (t = 2).
    t0 : float
        Prior path parameter (1 = green).
    t_bounds : (float, float)
        The search space: t is clipped to it (default red … green, the thesis's search space).
    closeness : float
        λ, weight of ``(t − t0)²`` against the normalised integrability residual (dimensionless, > 0).
    smoothness_mm : float
        ℓ, length of the smoothness term ``λ ℓ² |∇t|²`` (mm, ≥ 0).
    spread_cutoff_mm : float or None
        λc of the Gaussian high-pass applied to the channel differences Δ (mm): the spread is kept at the
        scale of wrinkles, the slowly varying offset between channels (specular bias of the form) is not an
        interreflection effect and is dropped. None keeps the raw differences.
    gauss_newton_steps : int
        Linearisations of the quadratic path (the linear path needs 1).
    cg_maxiter : int
        Conjugate-gradient iterations per Gauss–Newton step of the integrability optimisation; ``cg_rtol``
        their relative tolerance. The default 0 skips the optimisation: ``t = t0`` everywhere (clipped to
        ``t_bounds``), i.e. ``g = g_r + t0·HP(g_g − g_r)``. On rendered skin this is as accurate as the
        optimised t and 2× faster; the optimisation (e.g. 4, truncated CG within ~1 µm of the converged
        solution) lowers the RMS error only when the green/blue gradients are much noisier than red, and
        then makes wrinkles shallower (ablation in ``docs/interreflection.md``).
    """

    path: str = "linear"
    t0: float = 1.0
    t_bounds: tuple[float, float] = (0.0, 1.0)
    closeness: float = 1.0
    smoothness_mm: float = 0.1
    spread_cutoff_mm: float | None = 5.0
    gauss_newton_steps: int = 2
    cg_maxiter: int = 0
    cg_rtol: float = 1e-3

    def __post_init__(self):
        if self.path not in SPREAD_PATHS:
            raise InterreflectionError(f"path must be one of {list(SPREAD_PATHS)}, got {self.path!r}")
        lo, hi = self.t_bounds
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise InterreflectionError(f"t_bounds must be finite (lo, hi) with lo <= hi, got {self.t_bounds}")
        if not self.closeness > 0:
            raise InterreflectionError(f"closeness must be > 0, got {self.closeness}")
        if not self.smoothness_mm >= 0:
            raise InterreflectionError(f"smoothness_mm must be >= 0, got {self.smoothness_mm}")
        if self.spread_cutoff_mm is not None and not self.spread_cutoff_mm > 0:
            raise InterreflectionError(f"spread_cutoff_mm must be > 0 or None, got {self.spread_cutoff_mm}")
        if int(self.gauss_newton_steps) < 1 or int(self.cg_maxiter) < 0:
            raise InterreflectionError(f"gauss_newton_steps must be >= 1 and cg_maxiter >= 0, got "
                                       f"{self.gauss_newton_steps} and {self.cg_maxiter}")


def integrability_residual(p, q) -> np.ndarray:
    """Discrete curl ``∂p/∂y − ∂q/∂x`` of a gradient field on the (H−1, W−1) cell grid (per pixel).

    The space-domain form of the Dong–Liang constraint ``|r·P − c·Q|`` (thesis eq. 4.9, B.21): zero for the
    gradients of any height field sampled on the grid (central cell differences, y up = −row).

    Parameters
    ----------
    p, q : (H, W) array_like
        Gradients (any consistent unit).

    Returns
    -------
    (H − 1, W − 1) float32 ndarray
    """
    p, q = np.asarray(p, np.float32), np.asarray(q, np.float32)
    return _curl(p, q)


def _curl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    # ∂p/∂y = −∂p/∂row averaged over the cell's two columns, ∂q/∂x = ∂q/∂col averaged over its two rows.
    # Expanded over the cell's 4 corners this is −½(s₁₁ − s₀₀ + d₁₀ − d₀₁) with s = p + q, d = p − q
    # (corner ij = row offset i, column offset j): 2 full-size and 3 cell-size passes instead of 8.
    s = p + q
    d = p - q
    out = s[1:, 1:] - s[:-1, :-1]
    out += d[1:, :-1]
    out -= d[:-1, 1:]
    out *= -0.5
    return out


def _curl_adjoint(c: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """Adjoint of :func:`_curl` (cell grid → (p̄, q̄) on the pixel grid)."""
    h = -0.5 * c
    sb = np.zeros(shape, np.float32)
    sb[1:, 1:] += h
    sb[:-1, :-1] -= h
    db = np.zeros(shape, np.float32)
    db[1:, :-1] += h
    db[:-1, 1:] -= h
    return sb + db, sb - db


def _laplacian(t: np.ndarray) -> np.ndarray:
    """``DᵀD t`` for forward differences with Neumann boundary (the graph Laplacian of the pixel grid)."""
    out = np.zeros_like(t)
    d = t[1:] - t[:-1]
    out[:-1] -= d
    out[1:] += d
    d = t[:, 1:] - t[:, :-1]
    out[:, :-1] -= d
    out[:, 1:] += d
    return out


def _highpass(a: np.ndarray, cutoff_mm: float | None, pixel_size_mm: float) -> np.ndarray:
    """ISO 16610-61 Gaussian high-pass (reflect at the border) of a (..., H, W) stack.

    The low-pass is computed on a grid ``k`` times coarser (block means, ``k ≤ σ/3``) and interpolated back
    bilinearly (OpenCV ``resize``): for σ ≳ 6 px this is ~10× faster than the full-resolution filter and the error is far below
    the signal (the block mean's variance k²/12 adds < 1 % to σ²; the low-pass varies over ≫ k px).
    """
    if cutoff_mm is None:
        return a
    sigma = _SIGMA_PER_CUTOFF * cutoff_mm / pixel_size_mm
    lead = a.ndim - 2
    k = max(1, int(sigma // 3))
    H, W = a.shape[-2:]
    if k == 1:
        return a - ndimage.gaussian_filter(a, (0,) * lead + (sigma, sigma), mode="reflect", truncate=3.0)
    ph, pw = -H % k, -W % k
    padded = np.pad(a, [(0, 0)] * lead + [(0, ph), (0, pw)], mode="reflect") if ph or pw else a
    coarse = padded.reshape(*a.shape[:-2], (H + ph) // k, k, (W + pw) // k, k).mean(axis=(-3, -1))
    coarse = ndimage.gaussian_filter(coarse, (0,) * lead + (sigma / k,) * 2, mode="reflect", truncate=3.0)
    # OpenCV's bilinear resize maps fine pixel x to coarse (x + ½)/k − ½, i.e. onto the block centres
    import cv2

    low = np.empty_like(padded)
    for idx in np.ndindex(*a.shape[:-2]):
        low[idx] = cv2.resize(coarse[idx].astype(np.float32), (W + pw, H + ph), interpolation=cv2.INTER_LINEAR)
    return a - low[..., :H, :W]


def spread_gradients(g: dict, *, pixel_size_mm: float, valid: np.ndarray,
                     params: GradientSpreadParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Choose the gradients on each pixel's red → green (→ blue) path (validated inputs).

    Parameters
    ----------
    g : dict of str to (p, q)
        ``"red"``, ``"green"``, ``"blue"`` (H, W) float32 gradients, 0 outside ``valid``.
    pixel_size_mm : float
    valid : (H, W) bool ndarray
    params : GradientSpreadParams

    Returns
    -------
    p, q : (H, W) float32 ndarray
        ``g(t)``, the corrected gradients.
    t : (H, W) float32 ndarray
        The path parameter (0 = red, 1 = green, 2 = blue on the quadratic path).
    cg_iterations : list of int
        CG iterations of each Gauss–Newton step.
    """
    pr, qr = g["red"]
    # channel differences at the scale of wrinkles, 0 outside the valid mask (inputs are 0 there already)
    others = ("green",) if params.path == "linear" else ("green", "blue")
    diff = np.empty((len(others), 2) + pr.shape, np.float32)
    for i, c in enumerate(others):
        np.subtract(g[c][0], pr, out=diff[i, 0])
        np.subtract(g[c][1], qr, out=diff[i, 1])
    full = bool(valid.all())
    diff = _highpass(diff, params.spread_cutoff_mm, pixel_size_mm).astype(np.float32, copy=False)
    if not full:
        diff *= valid
    if params.path == "linear":
        d1, d2 = diff[0], None                                       # g(t) = g_r + tΔ_g
    else:                                                            # Lagrange through t = 0, 1, 2
        dg, db = diff[0], diff[1]
        d1, d2 = 2 * dg - 0.5 * db, 0.5 * db - dg                    # g(t) = g_r + t d1 + t² d2
    gr = (pr, qr)

    def path(t):
        """g(t) as two (H, W) float32 arrays; t a scalar or an (H, W) array."""
        out = []
        for k in (0, 1):
            a = d1[k] * t if d2 is None else (d1[k] + d2[k] * t) * t
            a += gr[k]
            out.append(a.astype(np.float32, copy=False))
        return out

    n_steps = 0 if params.cg_maxiter == 0 else 1 if d2 is None else int(params.gauss_newton_steps)
    if n_steps == 0:                                                 # t ≡ t0 (clipped to the bounds)
        t0c = np.float32(np.clip(params.t0, *params.t_bounds))
        p, q = path(t0c)
        return p, q, np.full(pr.shape, t0c, np.float32), []

    # E(t) = ‖C(g(t))‖²/s² + λ(‖t − t0‖² + (ℓ/Δx)²‖∇t‖²), C the cell curl (Dong–Liang constraint in the space
    # domain). Gauss–Newton around t_k with j = ∂g/∂t: (JᵀJ/s² + λ(I + (ℓ/Δx)²L)) δ = −JᵀC(g(t_k))/s²
    # − λ((t_k − t0) + (ℓ/Δx)²L t_k), J δ = C(j δ); solved matrix-free by Jacobi-preconditioned CG.
    shape = pr.shape
    s2 = float(np.mean(np.sum(d1 * d1, axis=0), dtype=np.float64)) or 1.0   # residual normalisation
    lam = float(params.closeness)
    ell2 = float((params.smoothness_mm / pixel_size_mm) ** 2)
    t0 = np.float32(params.t0)
    t = np.full(shape, t0, np.float32)
    n = t.size
    iters = []
    inv_s = np.float32(1 / math.sqrt(s2))
    for _ in range(n_steps):
        j = (d1 if d2 is None else d1 + 2 * t * d2) * inv_s          # ∂g/∂t at t_k, scaled by 1/s
        c_k = _curl(*path(t))
        c_k *= inv_s

        def normal_op(x, j=j):
            x = x.reshape(shape).astype(np.float32, copy=False)
            jp, jq = _curl_adjoint(_curl(j[0] * x, j[1] * x), shape)
            out = j[0] * jp
            out += j[1] * jq
            reg = _laplacian(x)
            reg *= ell2
            reg += x
            reg *= lam
            out += reg
            return out.ravel()

        jp, jq = _curl_adjoint(c_k, shape)
        rhs = -(j[0] * jp + j[1] * jq) - lam * ((t - t0) + ell2 * _laplacian(t))
        diag = j[0] ** 2 + j[1] ** 2 + lam * (1 + 4 * ell2)          # Jacobi preconditioner
        A = splinalg.LinearOperator((n, n), matvec=normal_op, dtype=np.float32)
        M = splinalg.LinearOperator((n, n), matvec=lambda x, d=(1 / diag).ravel(): x * d, dtype=np.float32)
        count = [0]
        delta, _info = splinalg.cg(A, rhs.ravel(), rtol=params.cg_rtol, maxiter=int(params.cg_maxiter), M=M,
                                   callback=lambda _x: count.__setitem__(0, count[0] + 1))
        iters.append(count[0])
        t = np.clip(t + delta.reshape(shape).astype(np.float32), *params.t_bounds).astype(np.float32)
    p, q = path(t)
    return p, q, t, iters
