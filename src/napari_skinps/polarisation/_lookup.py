"""The solver behind :func:`napari_skinps.polarisation.specular_shape.shape_from_specular` (private).

The model's intensity is tabulated once per call over normal space (:class:`Table`), then per pixel a coarse
grid inside the thesis's slant/tilt search space (§5.6) is scanned with nearest-node look-ups and refined by
Levenberg–Marquardt with the bilinearly interpolated table and its gradient (:func:`solve_chunk`), in chunks on a
thread pool (:func:`solve`). Everything is float32 and channel-major ((K, n) arrays, pixels on the last axis):
numpy's inner loops then run over pixels, not over the 4 lights.
"""

from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..reflectance import VIEW_DIR
from .separation import PolarisationError

MAX_SLANT = float(np.deg2rad(85.0))
_R_MAX = float(np.tan(MAX_SLANT / 2))  # stereographic radius of the largest slant
_TRUST = 0.25  # largest Levenberg–Marquardt step in (u, v) (≈ 0.5 in gradient units near the pole)
HEADROOM = math.radians(10.0)  # table extent beyond the steepest search space (the refinement may leave it)


def slant_tilt(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.arccos(np.clip(n[..., 2], -1, 1)), np.arctan2(n[..., 1], n[..., 0])


def ranges(nu: np.ndarray, nl: np.ndarray, margin: float):
    """Slant range ``[s0, s1]`` and tilt centre/half-width of the search space between two normal sets (N, 3)."""
    su, tu = slant_tilt(nu)
    sl, tl = slant_tilt(nl)
    s0 = np.clip(np.minimum(su, sl) - margin, 0, MAX_SLANT)
    s1 = np.clip(np.maximum(su, sl) + margin, 0, MAX_SLANT)
    dt = np.mod(tu - tl + np.pi, 2 * np.pi) - np.pi      # signed shorter arc from tl to tu
    half = np.minimum(np.pi, np.abs(dt) / 2 + margin / np.maximum(np.sin((s0 + s1) / 2), math.sin(max(margin, 1e-3))))
    return s0, s1, tl + dt / 2, half


def unit_grid(n: int, lo: float) -> np.ndarray:
    return np.linspace(lo, 1, int(n), dtype=np.float32) if n > 1 else np.array([(lo + 1) / 2], np.float32)


def uv_normals(u, v) -> np.ndarray:
    """Unit normals (..., 3) from stereographic coordinates ``(u, v) = (n_x, n_y) / (1 + n_z)``."""
    r2 = u * u + v * v
    s = 1 / (1 + r2)
    return np.stack([2 * u * s, 2 * v * s, (1 - r2) * s], axis=-1)


class Table:
    """The model's intensity of every light over normal space, sampled once per call.

    With a distant camera (view (0, 0, 1)) and distant lights the specular intensity depends on the normal
    only, so it is tabulated on a grid of stereographic coordinates ``(u, v) = (n_x, n_y) / (1 + n_z)`` (half the
    (f, g) of Ikeuchi & Horn 1981, "Numerical shape from shading and occluding boundaries", Artif. Intell. 17:
    smooth and bounded over the hemisphere, unlike the gradients (p, q)) with the
    spacing of ``size`` samples over ``|u|, |v| ≤ tan(85°/2)`` (0.4° of slant at 512), restricted to
    ``|u|, |v| ≤ R = tan(max_slant / 2)``, and interpolated bilinearly per pixel, with the interpolant's exact
    gradient for Gauss–Newton (relative error of the Torrance–Sparrow default 1e-4 at 512). ``cells[i]`` holds,
    per grid cell, the coefficients ``a, b, c, d`` of ``a + b·du + c·dv + d·du·dv`` for each channel (specular ×
    gain per light, then ``max(0, n·l)`` per light when ``lambert``): one gather of a (4·C,) row per pixel and
    evaluation; ``values`` (C, nodes) serves the nearest-node look-ups of the grid search.
    (Hand-written rather than ``scipy.ndimage.map_coordinates``: that returns values only, one channel per call;
    for 4 lights it takes 108 ns per pixel against 37 ns here for the values and both derivatives.)
    """

    def __init__(self, rm, params, light_dirs, gain, *, lambert: bool, size: int, max_slant: float):
        self.K = len(light_dirs)
        h = 2 * _R_MAX / (int(size) - 1)
        half = max(2, math.ceil(math.tan(min(max_slant, MAX_SLANT) / 2) / h))
        self.size, self.R, self.h = 2 * half + 1, np.float32(half * h), np.float32(h)
        g = (np.arange(-half, half + 1) * h).astype(np.float32)
        u, v = np.meshgrid(g, g)                                     # rows: v, columns: u
        n = uv_normals(u, v).reshape(-1, 3)
        spec = np.asarray(rm(n, light_dirs, VIEW_DIR, params), np.float32) * np.float32(gain)[:, None]
        self._spec = np.nan_to_num(spec, posinf=1e30)                # (K, size²)
        self._lam = np.maximum(np.float32(light_dirs) @ n.T, 0) if lambert else None

    def scaled(self, scale: float) -> "Table":
        """Pack ``values`` (C, size²) and ``cells`` ((size − 1)², 4·C) float32 with the specular × ``scale``."""
        chans = [self._spec * np.float32(scale)] + ([self._lam] if self._lam is not None else [])
        s, h = self.size, self.h
        flat = np.concatenate(chans)                                             # (C, size²)
        t = np.ascontiguousarray(flat.T).reshape(s, s, -1)
        a = t[:-1, :-1]
        b, c = (t[:-1, 1:] - a) / h, (t[1:, :-1] - a) / h
        d = (t[1:, 1:] - t[1:, :-1] - t[:-1, 1:] + a) / (h * h)
        self.values = flat
        self.cells = np.ascontiguousarray(np.stack([a, b, c, d], axis=2)).reshape((s - 1) ** 2, -1)
        return self

    def nearest(self, u, v, albedo):
        """Model at the grid node nearest ``(u, v)`` (M, n) → (K, M, n)."""
        c = self.R / self.h + 0.5                             # + 0.5: truncation rounds to the nearest node
        i = (np.floor(v / self.h + c) * self.size + np.floor(u / self.h + c)).astype(np.intp)
        f = np.take(self.values, i, axis=1, mode="clip")
        return f if albedo is None else f[:self.K] + albedo * f[self.K:]

    def bilinear(self, u, v, albedo):
        """Model and its derivatives in u and v at ``(u, v)`` (n,) → three (K, n) arrays."""
        m = self.size - 2
        x, y = (u + self.R) / self.h, (v + self.R) / self.h                    # float32 grid coordinates
        fx, fy = np.minimum(np.floor(x), m), np.minimum(np.floor(y), m)
        du, dv = (x - fx) * self.h, (y - fy) * self.h
        cell = np.take(self.cells, fy.astype(np.intp) * (m + 1) + fx.astype(np.intp), axis=0, mode="clip")
        a, b, c, d = np.ascontiguousarray(cell.T).reshape(4, -1, len(u))        # each (C, n)
        jv = c + d * du
        f = a + b * du + jv * dv
        ju = b + d * dv
        if albedo is not None:
            k = self.K
            f, ju, jv = (x[:k] + albedo * x[k:] for x in (f, ju, jv))
        return f, ju, jv


def argmax_light(S: np.ndarray) -> np.ndarray:
    """(H, W) int16 index of the brightest of the K images (first on ties); K − 1 passes, cheaper than
    ``np.argmax(S, axis=0)`` (which reduces over a non-contiguous axis)."""
    best, top = np.zeros(S.shape[1:], np.int16), S[0].copy()
    for k in range(1, len(S)):
        gt = S[k] > top
        best[gt] = k
        np.maximum(top, S[k], out=top)
    return best


def weights(obs: np.ndarray, mode: str) -> np.ndarray | None:
    """(K, N) weights of the lights per pixel: None (all ones), or one-hot on the brightest specular light."""
    if mode == "all":
        return None
    w = np.zeros_like(obs)
    np.put_along_axis(w, np.argmax(obs, axis=0)[None], 1.0, axis=0)
    return w


def normal_equations(f, ju, jv, obs, w):
    """(6, n): per pixel Σ_k of JᵀJ (a11, a22, a12), Jᵀr (g1, g2) and r² with r = obs − f (weights w or 1);
    (K, n) arrays in."""
    r = obs - f
    if w is not None:
        r, ju, jv = r * w, ju * w, jv * w              # w is 0/1: w·x² = (w·x)²
    prod = np.empty((6,) + r.shape, np.float32)
    for k, (x, y) in enumerate(((ju, ju), (jv, jv), (ju, jv), (ju, r), (jv, r), (r, r))):
        np.multiply(x, y, out=prod[k])
    return prod.sum(axis=1)


def clip_radius(u, v, lo, hi):
    r = np.sqrt(u * u + v * v)
    s = np.clip(r, lo, hi) / np.maximum(r, 1e-12)
    return u * s, v * s


def solve_chunk(tab: Table, obs, w, nu, nl, albedo, mu2, opts):
    """Grid search + Levenberg–Marquardt for one chunk of pixels (``obs``, ``w`` (K, n); normals (n, 3))
    → (u, v, RMS residual) each (n,)."""
    n_slant, n_tilt, margin, refine, bounded = opts
    s0, s1, tc, half = ranges(nu, nl, margin)
    r0, r1 = np.tan(s0 / 2), np.tan(s1 / 2)                                     # slant bounds in (u, v)
    d0 = np.maximum(1 + nl[:, 2], 0.05)
    u0, v0 = nl[:, 0] / d0, nl[:, 1] / d0                                       # the prior: diffuse normal
    # 1. coarse grid inside the search space, nearest table node (thesis §5.6, eq. 5.4); axes (slant, tilt, n)
    rs = r0 + (r1 - r0) * unit_grid(n_slant, 0)[:, None]
    tilt = tc + half * unit_grid(n_tilt, -1)[:, None]
    gu = (rs[:, None] * np.cos(tilt)).reshape(-1, len(mu2))
    gv = (rs[:, None] * np.sin(tilt)).reshape(-1, len(mu2))
    # + the diffuse normal itself (the prior): where a single highlight leaves one direction free, LM from there
    # moves straight onto the lobe's iso-intensity contour near the prior (Phong sphere, 3 × 3 grid: mean error
    # 0.06° vs 1.2° without)
    gu, gv = np.vstack([gu, u0]), np.vstack([gv, v0])
    res = obs[:, None] - tab.nearest(gu, gv, albedo)
    if w is not None:
        res *= w[:, None]
    cost = (res * res).sum(axis=0) + mu2 * ((gu - u0) ** 2 + (gv - v0) ** 2)
    u, v, cmin = gu[0].copy(), gv[0].copy(), cost[0].copy()
    for k in range(1, len(cost)):                      # running arg-min (cheaper than argmin over axis 0)
        better = (cost[k] < cmin).astype(np.float32)
        np.minimum(cmin, cost[k], out=cmin)
        u += better * (gu[k] - u)
        v += better * (gv[k] - v)
    # 2. Levenberg–Marquardt on (u, v) with the interpolated Jacobian
    # state rows: a11, a22, a12, g1, g2, r², u, v, total cost; accepted steps are blended in arithmetically
    # (``x += ok·(x_new − x)``: several times faster than ``np.where`` on random masks; everything stays finite)
    st = np.empty((9, len(u)), np.float32)
    st[:6] = normal_equations(*tab.bilinear(u, v, albedo), obs, w)
    st[6], st[7] = u, v
    st[8] = st[5] + mu2 * ((u - u0) ** 2 + (v - v0) ** 2)
    trial = np.empty_like(st)
    lam = np.full(len(u), 1e-2, np.float32)
    for _ in range(int(refine)):
        a11, a22, a12, g1, g2, _, u, v, total = st
        b1, b2 = g1 - mu2 * (u - u0), g2 - mu2 * (v - v0)
        d1, d2 = (a11 + mu2) * (1 + lam) + 1e-12, (a22 + mu2) * (1 + lam) + 1e-12
        det = d1 * d2 - a12 * a12                      # > 0: a11·a22 ≥ a12² and lam > 0
        su, sv = (d2 * b1 - a12 * b2) / det, (d1 * b2 - a12 * b1) / det
        shrink = np.minimum(1, _TRUST / np.maximum(np.sqrt(su * su + sv * sv), 1e-12))
        if bounded:
            trial[6], trial[7] = clip_radius(u + su * shrink, v + sv * shrink, r0, r1)
        else:                                          # stay on the table
            np.clip(u + su * shrink, -tab.R, tab.R, out=trial[6])
            np.clip(v + sv * shrink, -tab.R, tab.R, out=trial[7])
        trial[:6] = normal_equations(*tab.bilinear(trial[6], trial[7], albedo), obs, w)
        trial[8] = trial[5] + mu2 * ((trial[6] - u0) ** 2 + (trial[7] - v0) ** 2)
        ok = (trial[8] < total).astype(np.float32)
        st += ok * (trial - st)
        lam = np.minimum(lam * (10 - 9.7 * ok), 1e6)   # × 0.3 on success, × 10 on failure (capped)
    nw = obs.shape[0] if w is None else w.sum(axis=0)
    return st[6], st[7], np.sqrt(st[5] / nw)


@dataclass(frozen=True)
class Pixels:
    """The fitted pixels: flat (row-major) images and the indices ``idx`` (N,) of the pixels with evidence."""

    S: np.ndarray            # (K, H·W) specular
    D: np.ndarray            # (K, H·W) diffuse
    upper: np.ndarray        # (H·W, 3) PS normals of S + D
    lower: np.ndarray        # (H·W, 3) PS normals of D
    albedo: np.ndarray | None  # (H·W,) PS albedo of D for target "diffuse+specular", else None
    mu2: np.ndarray          # (H·W,) prior weight
    idx: np.ndarray
    lights: str

    def chunk(self, s: slice):
        """Inputs of :func:`solve_chunk` for ``idx[s]``: obs, weights, n_upper, n_lower, albedo, mu2."""
        i = self.idx[s]
        spec = self.S[:, i]
        obs = spec if self.albedo is None else spec + self.D[:, i]
        return (obs, weights(spec, self.lights), self.upper[i], self.lower[i],
                None if self.albedo is None else self.albedo[i], self.mu2[i])


def solve(tab: Table, px: Pixels, opts, chunk: int, normals: np.ndarray, resid: np.ndarray) -> None:
    """:func:`solve_chunk` over chunks of ``chunk`` evidence pixels on a thread pool (numpy releases the GIL in
    the arithmetic and the gathers); writes unit normals into ``normals`` (H·W, 3) and the RMS residual into
    ``resid`` (H·W,) at ``px.idx``."""
    def work(a):
        s = slice(a, a + chunk)
        u, v, r = solve_chunk(tab, *px.chunk(s), opts)
        i = px.idx[s]
        normals[i], resid[i] = uv_normals(u, v), r

    starts = range(0, px.idx.size, chunk)
    with ThreadPoolExecutor(max_workers=min(len(starts), os.cpu_count() or 1)) as pool:
        list(pool.map(work, starts))


def model_scale(tab: Table, normals, obs) -> float:
    """Least-squares factor matching the model (as tabulated) at ``normals`` (N, 3) to the observations (K, N)."""
    d = np.maximum(1 + normals[:, 2], 0.05)
    pred = tab.bilinear(normals[:, 0] / d, normals[:, 1] / d, None)[0][:tab.K].astype(np.float64)
    denom = float((pred ** 2).sum())
    if denom <= 0:
        raise PolarisationError("the specular model is 0 at every pixel's normal; cannot fit its scale")
    return float((pred * obs).sum()) / denom


SCALE_PIXELS = 10000       # evidence pixels (an even stride through them) of the scale search
_SCALE_STEPS = (2 ** 0.25, 2 ** (1 / 32))  # coarse and fine factor between candidate scales (log grid)


def search_scale(tab: Table, px: Pixels, opts, chunk: int, start: float) -> float:
    """Global factor on the model minimising the total squared residual of the per-pixel normal fits.

    The scale is a 1-D unknown shared by all pixels: each candidate on a log grid is scored by the sum over a
    stride subsample (≤ :data:`SCALE_PIXELS`) of the per-pixel residuals after the normal fit *at that scale*,
    so the score does not depend on any starting normals. Coarse grid ``start × 2^(k/4)``, k = −8 … 8 (0.25–4
    × ``start``), then a fine grid (steps of 2^(1/32)) around the best, and a parabola in log scale through the
    fine minimum and its neighbours.
    """
    sub = dataclasses.replace(px, idx=px.idx[:: max(1, px.idx.size // SCALE_PIXELS)])
    n = np.zeros((px.S.shape[1], 3), np.float32)
    r = np.zeros(px.S.shape[1], np.float32)

    def score(s: float) -> float:
        solve(tab.scaled(s), sub, opts, chunk, n, r)
        return float(np.sum(r[sub.idx].astype(np.float64) ** 2))

    best = start
    for step, k in ((_SCALE_STEPS[0], 8), (_SCALE_STEPS[1], 4)):
        cands = best * step ** np.arange(-k, k + 1, dtype=np.float64)
        costs = np.array([score(s) for s in cands])
        i = int(np.argmin(costs))
        best = float(cands[i])
    if 0 < i < len(cands) - 1:                          # vertex of the parabola through the fine minimum (log s)
        c0, c1, c2 = costs[i - 1:i + 2]
        curv = c0 - 2 * c1 + c2
        if curv > 0:
            best *= step ** (0.5 * (c0 - c2) / curv)
    return best
