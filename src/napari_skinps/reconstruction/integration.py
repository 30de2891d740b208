"""Normal integration: height maps from surface gradients (p, q).

Public objects
--------------
integrate          ``integrate(p, q, *, method="dct", mask=None, pixel_size_mm=None)`` -> (H, W) float32 height.
INTEGRATORS        registry ``name -> function`` used by :func:`integrate`: ``"dct"``, ``"fft"``, ``"lsq"``.
poisson_dct        least-squares Poisson solver, Neumann boundary, via DCT (Simchony et al. 1990).
frankot_chellappa  Fourier projection onto integrable fields (Frankot & Chellappa 1988).
masked_lsq         sparse least squares on an arbitrary (non-rectangular, disconnected) mask.
IntegrationError   raised for invalid inputs (a ``ValueError``).

Frame (project-wide, see ``docs/CONTRACTS.md``): x right (column index increasing), y up (row index
decreasing). ``p = dz/dx`` and ``q = dz/dy``, so in array terms ``dz/dcol = p`` and ``dz/drow = -q``.

The registry functions take validated float32 ``(H, W)`` gradients in *per-pixel* units and a boolean mask (or
``None``) and return a float32 height in pixels with an arbitrary offset; :func:`integrate` validates, scales to
mm, removes the mean over the mask and writes NaN outside it. A new method is added with
``INTEGRATORS["name"] = function`` of that signature.

Choosing a method: ``"dct"`` (default) for a full rectangle, ~25 ms per megapixel; ``"lsq"`` whenever the
valid pixels are not the full rectangle (holes, hair, background), ~2-5 s per megapixel; ``"fft"`` as the
classic spectral reference (periodic surfaces, or mirror-extended), slower than dct and no better on masks.

References
----------
Y. Queau, J.-D. Durou, J.-F. Aujol, "Normal integration: a survey", J. Math. Imaging Vis. 60:576-593, 2018.
doi:10.1007/s10851-017-0773-x (methods, boundary conditions and benchmarks compared).
"""

from __future__ import annotations

import importlib
import math
import numbers
import warnings
from functools import lru_cache

import numpy as np

from ..errors import SkinpsError


class _OnFirstUse:
    """A module imported when first used: scipy.sparse and scipy.ndimage serve only the masked lsq integrator
    (~0.1-0.2 s of imports), and scipy.fft (~0.3-0.5 s) is imported by ``skinps reconstruct`` while it decodes
    the images, not when the parser reads the integrators' names (issue 14)."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr):
        return getattr(importlib.import_module(self._name), attr)


fft, ndimage, sparse, csgraph, splinalg = (_OnFirstUse(f"scipy.{m}") for m in ("fft", "ndimage", "sparse",
                                                                               "sparse.csgraph", "sparse.linalg"))

__all__ = ["INTEGRATORS", "IntegrationError", "frankot_chellappa", "integrate", "masked_lsq", "poisson_dct"]


class IntegrationError(SkinpsError, ValueError):
    """Invalid input to normal integration; the message names the argument and the problem."""


# --- DCT Poisson solver (Neumann) ---------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _neumann_inverse_eigenvalues(shape: tuple[int, int]) -> np.ndarray:
    """``1 / eigenvalues`` (float32, read-only) of the Neumann Laplacian ``D^T D`` in the orthonormal DCT-II
    basis; the constant mode (0, 0) gets 0, which yields a zero-mean solution."""
    h, w = shape
    lam_r = 4.0 * np.sin(np.pi * np.arange(h) / (2 * h)) ** 2
    lam_c = 4.0 * np.sin(np.pi * np.arange(w) / (2 * w)) ** 2
    denom = lam_r[:, None] + lam_c[None, :]
    denom[0, 0] = 1.0
    inv = (1.0 / denom).astype(np.float32)
    inv[0, 0] = 0.0
    inv.setflags(write=False)
    return inv


def _edge_rhs(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``D^T g`` for forward differences ``D`` and edge gradients ``g`` = mean of the two pixels' gradients.

    Horizontal edge (r, c)-(r, c+1) carries ``(p[r,c] + p[r,c+1]) / 2`` (= dz/dcol); vertical edge
    (r, c)-(r+1, c) carries ``-(q[r,c] + q[r+1,c]) / 2`` (= dz/drow, y up). ``(D^T g)[i] = g[i-1] - g[i]``.
    """
    b = np.zeros(p.shape, dtype=np.float32)
    e = p[:, 1:] + p[:, :-1]
    b[:, 1:] += e
    b[:, :-1] -= e
    e = q[1:] + q[:-1]  # = -2 dz/drow
    b[1:] -= e
    b[:-1] += e
    b *= 0.5
    return b


def poisson_dct(p: np.ndarray, q: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Least-squares integration on the full rectangle with natural (Neumann) boundary conditions, via DCT.

    Parameters
    ----------
    p, q : (H, W) float32 ndarray
        Gradients dz/dx and dz/dy (y up) in per-pixel units, finite. Outside ``mask`` they are treated as 0.
    mask : (H, W) bool ndarray, optional
        Pixels to trust; gradients elsewhere are zeroed (an approximation, see Notes).

    Returns
    -------
    (H, W) float32 ndarray
        Height in pixels, zero mean over the whole rectangle.

    Notes
    -----
    Minimises ``sum_edges (z_j - z_i - g_ij)^2`` over all 4-neighbour edges of the grid, ``g_ij`` being the mean
    of the two pixels' gradients (second-order accurate). The normal equations are the 5-point Neumann Poisson
    equation, diagonalised exactly by the DCT-II, so this is the exact discrete least-squares solution (it equals
    ``masked_lsq`` with a full mask) at the cost of two 2-D DCTs. With a non-rectangular mask the zeroed
    gradients outside act as a flat surround that biases the result near the mask border; use ``"lsq"``.

    References
    ----------
    T. Simchony, R. Chellappa, M. Shao, "Direct analytical methods for solving Poisson equations in computer
    vision problems", IEEE TPAMI 12(5):435-446, 1990. doi:10.1109/34.55103
    Queau et al. 2018 (survey; see the module docstring).
    """
    if mask is not None:
        p, q = np.where(mask, p, np.float32(0)), np.where(mask, q, np.float32(0))
    spec = fft.dctn(_edge_rhs(p, q), type=2, norm="ortho", workers=-1, overwrite_x=True)
    spec *= _neumann_inverse_eigenvalues(p.shape)  # solves D^T D z = D^T g; zero mean
    return fft.idctn(spec, type=2, norm="ortho", workers=-1, overwrite_x=True)


# --- Frankot-Chellappa (FFT) --------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _fc_kernels(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(w_row, w_col) / (w_row^2 + w_col^2)`` for ``rfft2`` of ``shape``: (H, 1) and (1, W//2+1), float32,
    0 at DC, read-only."""
    h, w = shape
    w_r = (2 * np.pi * fft.fftfreq(h))[:, None]
    w_c = (2 * np.pi * fft.rfftfreq(w))[None, :]
    denom = w_r**2 + w_c**2
    denom[0, 0] = 1.0
    k_r, k_c = (w_r / denom).astype(np.float32), (w_c / denom).astype(np.float32)
    k_r[0, 0] = k_c[0, 0] = 0.0
    k_r.setflags(write=False), k_c.setflags(write=False)
    return k_r, k_c


def frankot_chellappa(
    p: np.ndarray, q: np.ndarray, mask: np.ndarray | None = None, *, boundary: str = "mirror"
) -> np.ndarray:
    """Frankot-Chellappa integration: projection of (p, q) onto integrable Fourier fields.

    Parameters
    ----------
    p, q : (H, W) float32 ndarray
        Gradients dz/dx and dz/dy (y up) in per-pixel units, finite. Outside ``mask`` they are treated as 0.
    mask : (H, W) bool ndarray, optional
        Pixels to trust; gradients elsewhere are zeroed (use ``"lsq"`` for non-rectangular domains).
    boundary : {"mirror", "periodic"}
        ``"mirror"`` (default) integrates the even extension of z to (2H, 2W) (p odd in x, q odd in y), which
        removes the periodicity assumption: correct for tilts and non-periodic borders, about 4x the time and
        memory. ``"periodic"`` uses the image as is: fastest and spectrally exact for periodic surfaces, but
        loses the mean slope (a tilted plane integrates to 0) and rings at mismatched borders.

    Returns
    -------
    (H, W) float32 ndarray
        Height in pixels, arbitrary offset.

    Notes
    -----
    ``Z = -i (w_x P + w_y Q) / (w_x^2 + w_y^2)`` with ``rfft2`` in float32. Spectral derivatives make it the
    most accurate method for smooth, band-limited (or periodic) surfaces; the mirrored variant has the
    boundary condition of ``poisson_dct`` but is ~7x slower.

    References
    ----------
    R. T. Frankot, R. Chellappa, "A method for enforcing integrability in shape from shading algorithms",
    IEEE TPAMI 10(4):439-451, 1988. doi:10.1109/34.3909
    Queau et al. 2018 (survey; see the module docstring).
    """
    if boundary not in ("mirror", "periodic"):
        raise IntegrationError(f"boundary must be 'mirror' or 'periodic', got {boundary!r}")
    if mask is not None:
        p, q = np.where(mask, p, np.float32(0)), np.where(mask, q, np.float32(0))
    h, w = p.shape
    gc, gr = p, -q  # dz/dcol, dz/drow
    if boundary == "mirror":  # z even about both borders -> dz/dcol odd in col, dz/drow odd in row
        gc = np.block([[gc, -gc[:, ::-1]], [gc[::-1], -gc[::-1, ::-1]]])
        gr = np.block([[gr, gr[:, ::-1]], [-gr[::-1], -gr[::-1, ::-1]]])
    k_r, k_c = _fc_kernels(gc.shape)
    spec = fft.rfft2(gc, workers=-1) * k_c
    spec += fft.rfft2(gr, workers=-1) * k_r
    spec *= np.complex64(-1j)
    return fft.irfft2(spec, s=gc.shape, workers=-1)[:h, :w]


# --- Masked sparse least squares ----------------------------------------------------------------------------
_COARSEST = 4000  # unknowns at which the multigrid hierarchy ends in a direct solve
_JACOBI, _OVERCORRECT = 2.0 / 3.0, 1.8  # smoother damping; coarse-correction scaling (< 2; tuned)


def _pinned_lu(lap: sparse.csr_array) -> splinalg.SuperLU:
    """LU of a graph Laplacian with one node pinned per connected component (makes it non-singular)."""
    labels = csgraph.connected_components(lap, directed=False)[1]
    first = np.unique(labels, return_index=True)[1]
    pin = sparse.csr_array((np.ones(first.size), (first, first)), shape=lap.shape)
    return splinalg.splu((lap + pin).tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})


def _hierarchy(lap: sparse.csr_array, row: np.ndarray, col: np.ndarray) -> tuple[list, splinalg.SuperLU]:
    """Aggregation multigrid levels ``(A, damping / diag(A), P, P^T)`` and the LU of the coarsest level.

    Aggregates are the connected pieces of each 2x2 block of nodes (nothing is merged across a cut in the
    mask); P is piecewise constant, so ``A_coarse = P^T A P`` is again a graph Laplacian.
    """
    levels = []
    while lap.shape[0] > _COARSEST:
        n = lap.shape[0]
        row, col = row // 2, col // 2
        key = row * (int(col.max()) + 1) + col
        coo = lap.tocoo()
        inner = (coo.row != coo.col) & (key[coo.row] == key[coo.col])
        links = sparse.csr_array((np.ones(int(inner.sum())), (coo.row[inner], coo.col[inner])), shape=(n, n))
        n_agg, agg = csgraph.connected_components(links, directed=False)
        if n_agg > 0.8 * n:  # coarsening stalls (scattered pixels): stop and solve directly
            break
        prolong = sparse.csr_array((np.ones(n), (np.arange(n, dtype=np.int32), agg)), shape=(n, n_agg))
        diag = lap.diagonal()
        smooth = np.divide(_JACOBI, diag, out=np.zeros(n), where=diag > 0)
        levels.append((lap, smooth, prolong, prolong.T.tocsr()))
        lap = (levels[-1][3] @ lap @ prolong).tocsr()
        row_c, col_c = np.empty(n_agg, np.int64), np.empty(n_agg, np.int64)
        row_c[agg], col_c[agg] = row, col
        row, col = row_c, col_c
    return levels, _pinned_lu(lap)


def _vcycle(levels: list, lu: splinalg.SuperLU, b: np.ndarray, k: int = 0) -> np.ndarray:
    """Symmetric V-cycle (2 damped-Jacobi sweeps before and after) approximating ``A^+ b``."""
    if k == len(levels):
        return lu.solve(b)
    lap, smooth, prolong, restrict = levels[k]
    x = smooth * b
    x += smooth * (b - lap @ x)
    x += _OVERCORRECT * (prolong @ _vcycle(levels, lu, restrict @ (b - lap @ x), k + 1))
    x += smooth * (b - lap @ x)
    x += smooth * (b - lap @ x)
    return x


def masked_lsq(
    p: np.ndarray,
    q: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    solver: str = "cg",
    rtol: float = 1e-5,
    maxiter: int = 200,
) -> np.ndarray:
    """Least-squares integration restricted to the mask (any shape, several components).

    Parameters
    ----------
    p, q : (H, W) float32 ndarray
        Gradients dz/dx and dz/dy (y up) in per-pixel units; only values inside ``mask`` are used.
    mask : (H, W) bool ndarray, optional
        Domain; ``None`` means the full rectangle: the problem is then that of ``poisson_dct``, which
        ``solver="cg"`` calls.
    solver : {"cg", "direct"}
        ``"cg"`` (default): conjugate gradients preconditioned by an aggregation-multigrid V-cycle; 8-20
        iterations whatever the mask's shape (disk, hair cuts), a few seconds per megapixel. ``"direct"``: sparse LU
        (SuperLU), exact but ~15 s and ~1 GB at 1 MP; fine below ~0.1 MP.
    rtol : float
        Relative residual tolerance of CG.
    maxiter : int
        CG iteration limit; a ``RuntimeWarning`` is issued if it is reached.

    Returns
    -------
    (H, W) float32 ndarray
        Height in pixels, NaN outside the mask, zero mean over **each** 4-connected component of the mask
        (the offset between components is not observable from gradients; an isolated pixel gets 0).

    Notes
    -----
    Unknowns are the masked pixels only. Each 4-neighbour pair with *both* pixels in the mask gives one
    equation ``z_j - z_i = g_ij`` (mean of the two gradients, as in ``poisson_dct``); no equation crosses the
    mask border, so gradients outside (shadows, hair, background, NaN) cannot leak in. The normal equations
    ``D^T D z = D^T g`` (graph Laplacian of the mask) are singular by one constant per component: CG solves
    the consistent system (right-hand side projected to zero mean per component, SPD preconditioner), the
    direct solver pins one pixel per component; the means are removed afterwards. Choose this method
    whenever the valid domain is not the full rectangle; note that thin cuts (hairs) that split the mask give
    pieces with independent offsets.

    References
    ----------
    Queau et al. 2018 (survey; see the module docstring).
    Y. Notay, "An aggregation-based algebraic multigrid method", Electron. Trans. Numer. Anal. 37:123-146,
    2010 (aggregation multigrid as a CG preconditioner; the journal assigns no DOI).
    """
    if solver not in ("cg", "direct"):
        raise IntegrationError(f"solver must be 'cg' or 'direct', got {solver!r}")
    h, w = p.shape
    if mask is None or mask.all():
        if solver == "cg":  # the same least-squares problem, solved exactly and much faster
            return poisson_dct(p, q)
        mask = np.ones((h, w), dtype=bool)
    out = np.full((h, w), np.nan, dtype=np.float32)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    m, gc, gr = mask[box], p[box].astype(np.float64), -q[box].astype(np.float64)
    flat = np.flatnonzero(m)
    n = flat.size
    nodes = np.arange(n, dtype=np.int32)  # int32 sparse indices: less memory traffic
    index = np.full(m.shape, -1, dtype=np.int32)
    index.flat[flat] = nodes
    hor, ver = m[:, :-1] & m[:, 1:], m[:-1] & m[1:]
    a = np.concatenate([index[:, :-1][hor], index[:-1][ver]])
    b = np.concatenate([index[:, 1:][hor], index[1:][ver]])
    g = np.concatenate([(0.5 * (gc[:, :-1] + gc[:, 1:]))[hor], (0.5 * (gr[:-1] + gr[1:]))[ver]])
    # Graph Laplacian D^T D and right-hand side D^T g (D: one row per edge, -1 at a, +1 at b).
    degree = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    values = np.concatenate([-np.ones(2 * a.size), degree.astype(np.float64)])
    lap = sparse.csr_array((values, (np.concatenate([a, b, nodes]), np.concatenate([b, a, nodes]))), shape=(n, n))
    rhs = np.bincount(b, g, minlength=n) - np.bincount(a, g, minlength=n)
    labels, n_comp = ndimage.label(m)  # default structure = 4-connectivity, matching the edges
    comp = labels.flat[flat] - 1
    counts = np.bincount(comp, minlength=n_comp)

    def demean(x: np.ndarray) -> np.ndarray:
        if n_comp == 1:
            return x - x.mean()
        return x - (np.bincount(comp, x, minlength=n_comp) / counts)[comp]

    if solver == "direct":
        z = demean(_pinned_lu(lap).solve(rhs))
    else:
        levels, lu = _hierarchy(lap, *np.divmod(flat, m.shape[1]))
        M = splinalg.LinearOperator((n, n), matvec=lambda r: _vcycle(levels, lu, r), dtype=np.float64)
        z, info = splinalg.cg(lap, demean(rhs), rtol=rtol, atol=0.0, maxiter=maxiter, M=M)
        if info > 0:
            warnings.warn(f"lsq integration: CG did not reach rtol={rtol} in {maxiter} iterations; "
                          "try solver='direct' or a larger maxiter", RuntimeWarning, stacklevel=3)
        z = demean(z)
    out[box].flat[flat] = z  # out[box] is a view
    return out


# --- Registry and dispatcher --------------------------------------------------------------------------------
#: name -> integrator ``f(p, q, mask, **options) -> (H, W) float32`` height in pixels (see module docstring).
INTEGRATORS = {"dct": poisson_dct, "fft": frankot_chellappa, "lsq": masked_lsq}


def _as_gradient(name: str, arr) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim != 2 or arr.size == 0:
        raise IntegrationError(f"{name} must be a non-empty 2-D (H, W) array, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise IntegrationError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def _check_finite(name: str, arr: np.ndarray, mask: np.ndarray | None) -> None:
    bad = ~np.isfinite(arr)
    if bad.any() and (n_bad := int(np.count_nonzero(bad if mask is None else bad & mask))):
        raise IntegrationError(f"{name} has {n_bad} non-finite value(s) (NaN/inf) inside the mask")


def integrate(
    p, q, *, method: str = "dct", mask=None, pixel_size_mm: float | None = None, **options
) -> np.ndarray:
    """Integrate a gradient field into a height map.

    Parameters
    ----------
    p, q : (H, W) array_like
        Surface gradients ``p = dz/dx`` (x = column index, right) and ``q = dz/dy`` (y up, so
        ``q = -dz/drow``). Dimensionless slopes when ``pixel_size_mm`` is given, else height per pixel. Must
        be finite inside ``mask``; values outside it are ignored.
    method : {"dct", "fft", "lsq"} or another key of :data:`INTEGRATORS`
        ``"dct"`` (default): Poisson/Neumann via DCT, fastest, for rectangular domains. ``"fft"``:
        Frankot-Chellappa (option ``boundary="mirror"|"periodic"``). ``"lsq"``: sparse least squares on the
        mask only -- the right choice for non-rectangular or disconnected domains (options ``solver``,
        ``rtol``, ``maxiter``). For dct/fft the gradients outside the mask are set to 0.
    mask : (H, W) array_like of bool, optional
        Valid pixels (at least one); ``None`` means all.
    pixel_size_mm : float, optional
        Pixel pitch in mm (> 0). Then the height is in mm: ``z = sum(slope * pixel_size_mm)``.
    **options
        Passed to the integrator.

    Returns
    -------
    (H, W) float32 ndarray
        Height (mm if ``pixel_size_mm`` else pixels), NaN outside the mask, zero mean over the mask (for
        ``"lsq"``: over each connected component).

    Raises
    ------
    IntegrationError
        Unknown method (the message lists the valid ones), bad shapes, non-finite gradients inside the mask,
        empty or mis-shaped mask, non-positive pixel size.

    Notes
    -----
    Timings at 1000 x 1000 on the project's 2-core machine (best of several runs, machine shared):
    dct ~20-30 ms with float32 input (float64 input adds the conversion), fft ~0.2 s (mirror) / ~40 ms
    (periodic), lsq ~1.5-3.5 s for a disk mask, ~5 s for a mask cut by many hairs
    (``benchmarks/bench_integration.py``). On a rectangle dct and lsq solve the same problem; fft (mirror)
    agrees to < 0.1 % on smooth surfaces. Only lsq is unbiased on non-rectangular masks.
    """
    if method not in INTEGRATORS:
        valid = ", ".join(repr(k) for k in sorted(INTEGRATORS))
        raise IntegrationError(f"unknown integration method {method!r}; valid methods: {valid}")
    p, q = _as_gradient("p", p), _as_gradient("q", q)
    if p.shape != q.shape:
        raise IntegrationError(f"p and q must have the same shape, got {p.shape} and {q.shape}")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != p.shape:
            raise IntegrationError(f"mask must have the gradients' shape {p.shape}, got {mask.shape}")
        mask = mask.astype(bool, copy=False)
        if not mask.any():
            raise IntegrationError("mask is empty: no pixel to integrate")
        if mask.all():
            mask = None
    _check_finite("p", p, mask)
    _check_finite("q", q, mask)
    scale = None
    if pixel_size_mm is not None:
        if isinstance(pixel_size_mm, bool) or not isinstance(pixel_size_mm, numbers.Real):
            raise IntegrationError(f"pixel_size_mm must be a positive number, got {pixel_size_mm!r}")
        if not (math.isfinite(pixel_size_mm) and pixel_size_mm > 0):
            raise IntegrationError(f"pixel_size_mm must be finite and > 0, got {pixel_size_mm!r}")
        scale = np.float32(pixel_size_mm)
    z = np.asarray(INTEGRATORS[method](p, q, mask, **options), dtype=np.float32)
    if mask is None:
        z -= np.float32(z.mean(dtype=np.float64))
    else:
        z = np.where(mask, z, np.float32(np.nan))
        z -= np.float32(z[mask].mean(dtype=np.float64))
    if scale is not None:
        z *= scale
    return z
