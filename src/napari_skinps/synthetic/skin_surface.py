"""Deterministic synthetic skin height fields: microrelief network, forehead-like wrinkles, smooth form.

The surface is a sum of three layers, all defined as functions of physical position (mm) and sampled at
pixel centres, so the same seed and the same patch extent give the same physical surface at any pixel size:

* **microrelief**: primary and secondary lines (Hashimoto's classification, thesis §2.2): shallow grooves
  along the edges of two jittered-grid Voronoi networks (polygons ≈ 1 mm and ≈ 0.45 mm across, the
  primary one elongated), Gaussian cross-section; depth drawn per line. The networks are hashed from
  absolute cell indices, so they are defined over the whole plane (a sub-window of a larger patch with the
  same origin is identical).
* **wrinkles**: a few long, roughly horizontal, arched grooves (forehead-like), 20–300 µm deep and
  0.2–1 mm wide (FWHM), Gaussian or V cross-section, tapered at their ends. Placed relative to the patch.
* **form**: gentle curvature (elliptic paraboloid, radii of hundreds of mm) plus a low-amplitude undulation.

Coordinates: ``u`` = (column + ½)·pixel size (mm, rightward), ``v`` = (row + ½)·pixel size (mm, downward);
heights are z toward the camera (mm), so grooves are negative.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import SyntheticError

__all__ = ["SkinSurface", "SkinSurfaceParams", "skin_height_field"]

_FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))
_CHUNK = 8192  # pixels per chunk in the Voronoi evaluation (temporaries stay in cache)


@dataclass(frozen=True)
class SkinSurfaceParams:
    """Physical parameters of :func:`skin_height_field` (lengths in mm; ``(lo, hi)`` are uniform ranges).

    Parameters
    ----------
    primary_spacing_mm, secondary_spacing_mm : float
        Mean polygon size of the primary / secondary line networks.
    primary_depth_mm, secondary_depth_mm : (float, float)
        Depth range of one line (drawn per line).
    primary_width_mm, secondary_width_mm : float
        Line width (FWHM of the Gaussian cross-section).
    anisotropy : float
        Elongation (≥ 1) of the primary polygons along a seed-dependent direction.
    jitter : float
        Site jitter of the Voronoi grids, fraction of a cell (0–0.45).
    n_wrinkles : int or None
        Number of wrinkles; None: ``max(1, round(patch height / wrinkle_spacing_mm))``.
    wrinkle_spacing_mm : float
        Mean vertical spacing of wrinkles when ``n_wrinkles`` is None.
    wrinkle_depth_mm, wrinkle_width_mm : (float, float)
        Range of the maximum depth and of the width (FWHM) of a wrinkle. Must lie within 0.02–0.3 mm and
        0.2–1 mm.
    wrinkle_profile : {"gaussian", "v"}
        Cross-section. For "v" the groove is ``depth·max(0, 1 − |d|/width)`` (half depth at FWHM/2).
    form_radius_mm : (float, float)
        Radii of curvature of the convex form along x and y (``np.inf`` for flat).
    form_undulation_mm : float
        Amplitude of a smooth random undulation (wavelengths 10–30 mm).
    """

    primary_spacing_mm: float = 1.0
    primary_depth_mm: tuple[float, float] = (0.035, 0.06)
    primary_width_mm: float = 0.2
    secondary_spacing_mm: float = 0.45
    secondary_depth_mm: tuple[float, float] = (0.02, 0.03)
    secondary_width_mm: float = 0.1
    anisotropy: float = 1.4
    jitter: float = 0.4
    n_wrinkles: int | None = None
    wrinkle_spacing_mm: float = 12.0
    wrinkle_depth_mm: tuple[float, float] = (0.04, 0.25)
    wrinkle_width_mm: tuple[float, float] = (0.3, 0.9)
    wrinkle_profile: str = "gaussian"
    form_radius_mm: tuple[float, float] = (300.0, 600.0)
    form_undulation_mm: float = 0.05

    def __post_init__(self):
        for name in ("primary_depth_mm", "secondary_depth_mm", "wrinkle_depth_mm", "wrinkle_width_mm"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise SyntheticError(f"{name} must be (lo, hi) with 0 <= lo <= hi, got {(lo, hi)}")
        lo, hi = self.wrinkle_depth_mm
        if lo < 0.02 or hi > 0.3:
            raise SyntheticError(f"wrinkle_depth_mm {self.wrinkle_depth_mm} must lie within (0.02, 0.3) mm")
        lo, hi = self.wrinkle_width_mm
        if lo < 0.2 or hi > 1.0:
            raise SyntheticError(f"wrinkle_width_mm {self.wrinkle_width_mm} must lie within (0.2, 1.0) mm")
        for name in ("primary_spacing_mm", "secondary_spacing_mm", "primary_width_mm",
                     "secondary_width_mm", "wrinkle_spacing_mm"):
            if not getattr(self, name) > 0:
                raise SyntheticError(f"{name} must be > 0")
        if self.anisotropy < 1:
            raise SyntheticError(f"anisotropy must be >= 1, got {self.anisotropy}")
        if not 0 <= self.jitter <= 0.45:
            raise SyntheticError(f"jitter must be in [0, 0.45], got {self.jitter}")
        if self.wrinkle_profile not in ("gaussian", "v"):
            raise SyntheticError(f"wrinkle_profile must be 'gaussian' or 'v', got {self.wrinkle_profile!r}")
        if self.n_wrinkles is not None and self.n_wrinkles < 0:
            raise SyntheticError("n_wrinkles must be >= 0")
        if min(self.form_radius_mm) <= 0:
            raise SyntheticError("form_radius_mm must be > 0 (np.inf for flat)")


@dataclass(frozen=True, eq=False)
class SkinSurface:
    """A synthetic skin patch.

    Parameters
    ----------
    height_mm : (H, W) float32
        Total height (form + microrelief + wrinkles), mm, z toward the camera.
    wrinkle_mask : (H, W) bool
        Inside a wrinkle (its own depth ≥ half its local maximum, i.e. within the FWHM).
    wrinkle_labels : (H, W) int32
        0 outside wrinkles, ``i + 1`` inside wrinkle ``i``.
    wrinkle_depth_mm, wrinkle_width_mm : (N,) float64
        Maximum depth and FWHM of each wrinkle.
    microrelief_mm, wrinkles_mm, form_mm : (H, W) float32
        The three layers (their sum is ``height_mm``).
    pixel_size_mm : float
    seed : int
    params : SkinSurfaceParams
    """

    height_mm: np.ndarray
    wrinkle_mask: np.ndarray
    wrinkle_labels: np.ndarray
    wrinkle_depth_mm: np.ndarray
    wrinkle_width_mm: np.ndarray
    microrelief_mm: np.ndarray
    wrinkles_mm: np.ndarray
    form_mm: np.ndarray
    pixel_size_mm: float
    seed: int
    params: SkinSurfaceParams

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_mm.shape

    @property
    def n_wrinkles(self) -> int:
        return len(self.wrinkle_depth_mm)


# ------------------------------------------------------------------------------------ hashing
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_K = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9),
      np.uint64(0xD6E8FEB86659FD93))


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on a uint64 array (wrapping arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _M1
    x = x ^ (x >> np.uint64(27))
    x = x * _M2
    return x ^ (x >> np.uint64(31))


def _hash_uniform(seed: int, layer: int, *keys) -> np.ndarray:
    """Uniform [0, 1) values that depend only on (seed, layer, keys): position-keyed randomness."""
    with np.errstate(over="ignore"):
        h = _mix(np.asarray([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64) * _K[0] + np.uint64(layer))
        for i, k in enumerate(keys):
            h = _mix(h ^ (np.asarray(k).astype(np.int64).astype(np.uint64) * _K[(i + 1) % 4]))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


# ------------------------------------------------------------------------------------ layers
def _line_network(u, v, *, spacing, width, depth, jitter, anisotropy, angle, seed, layer) -> np.ndarray:
    """Depth (≤ 0, mm) of grooves along the edges of a jittered-grid Voronoi network; ``u``, ``v`` (H, W) mm.

    Sites: one per cell of a grid of side ``spacing`` in a frame stretched by ``anisotropy`` along
    ``angle``, jittered by a hash of the absolute cell index (so the network covers the whole plane and does
    not depend on the sampling). The distance of a point to the bisector of its nearest site ``a`` and
    another site ``b`` is ``(|x−b|² − |x−a|²) / (2|a−b|)`` (exact, in the stretched frame; converted to mm
    along the bisector's normal). The groove is ``max_b depth_ab · exp(−d²/2σ²)`` over the 3×3 neighbouring
    sites, continuous across cell edges; ``depth_ab`` is hashed from the (unordered) site pair.
    """
    ca, sa = np.cos(angle), np.sin(angle)
    ax, ay = np.sqrt(anisotropy), 1.0 / np.sqrt(anisotropy)
    # stretched = A · physical / spacing,  A = diag(1/ax, 1/ay) · R(-angle)
    a11, a12, a21, a22 = ca / ax, sa / ax, -sa / ay, ca / ay
    x = (a11 * u + a12 * v) / spacing
    y = (a21 * u + a22 * v) / spacing
    ci, cj = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    i0, j0 = int(ci.min()) - 2, int(cj.min()) - 2
    ni, nj = int(ci.max()) - i0 + 3, int(cj.max()) - j0 + 3
    gi, gj = np.meshgrid(np.arange(i0, i0 + ni), np.arange(j0, j0 + nj), indexing="ij")
    jx = (0.5 + jitter * (2 * _hash_uniform(seed, layer, gi, gj, 0) - 1)).astype(np.float32).ravel()
    jy = (0.5 + jitter * (2 * _hash_uniform(seed, layer, gi, gj, 1) - 1)).astype(np.float32).ravel()
    # depth of the line between cell a and cell a + (di, dj), di, dj in -2..2 (symmetric in a <-> b)
    d5 = np.arange(-2, 3)
    id_a = (gi * 1_000_003 + gj)[:, :, None, None]
    id_b = ((gi[:, :, None, None] + d5[None, None, :, None]) * 1_000_003 + gj[:, :, None, None]
            + d5[None, None, None, :])
    pair = _hash_uniform(seed, layer + 100, np.minimum(id_a, id_b), np.maximum(id_a, id_b))
    pair_depth = (depth[0] + (depth[1] - depth[0]) * pair).astype(np.float32).reshape(-1, 25)
    offs = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)]
    code = np.array([5 * di + dj for di, dj in offs])               # column in the pair table
    lin_off = np.array([di * nj + dj for di, dj in offs])
    # site position relative to the pixel's cell, for each of the 9 neighbour cells: (9, n_cells) tables
    cells = np.arange(ni * nj)
    tab_x = np.stack([di + jx[np.clip(cells + o, 0, ni * nj - 1)] for (di, _), o in zip(offs, lin_off)])
    tab_y = np.stack([dj + jy[np.clip(cells + o, 0, ni * nj - 1)] for (_, dj), o in zip(offs, lin_off)])
    inv_two_s2 = np.float32(0.5 / (width * _FWHM_TO_SIGMA) ** 2)
    pd_flat = pair_depth.ravel()
    anisotropic = anisotropy != 1.0
    a11, a12, a21, a22 = (np.float32(a) for a in (a11, a12, a21, a22))
    out = np.empty(u.size, dtype=np.float32)
    xf, yf, cif, cjf = x.ravel(), y.ravel(), ci.ravel(), cj.ravel()
    for start in range(0, u.size, _CHUNK):
        sl = slice(start, start + _CHUNK)
        fx = (xf[sl] - cif[sl]).astype(np.float32)
        fy = (yf[sl] - cjf[sl]).astype(np.float32)
        lin = (cif[sl] - i0) * nj + (cjf[sl] - j0)
        sx = np.take(tab_x, lin, axis=1)                                 # (9, n), cell units
        sy = np.take(tab_y, lin, axis=1)
        d2 = (fx - sx) ** 2 + (fy - sy) ** 2
        k1 = np.argmin(d2, axis=0)
        rows = np.arange(k1.size)
        s1x, s1y, d1 = sx[k1, rows], sy[k1, rows], d2[k1, rows]
        base = (lin + lin_off[k1]) * 25 + 12 - code[k1]
        groove = np.zeros(k1.size, dtype=np.float32)
        for k in range(9):
            ex, ey = sx[k] - s1x, sy[k] - s1y
            if anisotropic:
                bx, by = a11 * ex + a21 * ey, a12 * ex + a22 * ey         # Aᵀ e (e: stretched-frame)
                norm2 = bx * bx + by * by
            else:
                norm2 = ex * ex + ey * ey
            # distance (mm) to the bisector: (|x−b|² − |x−a|²)·spacing / (2 |Aᵀ(b − a)|)
            dist = (d2[k] - d1) * np.float32(0.5 * spacing) / np.sqrt(np.maximum(norm2, np.float32(1e-12)))
            g = pd_flat[base + code[k]] * np.exp(-inv_two_s2 * dist * dist)
            g[k1 == k] = 0.0
            np.maximum(groove, g, out=groove)
        out[sl] = -groove
    return out.reshape(u.shape)


def _wrinkles(uu, vv, extent, p: SkinSurfaceParams, seed: int):
    """Wrinkle layer (mm), labels and per-wrinkle depth/width; ``uu`` (W,), ``vv`` (H,) pixel centres in mm.

    Each wrinkle has a centre line ``v = y0 + tilt·(u−xc) + sag·t² + amp·sin(2πu/λ + φ)``,
    ``t = (u − xc)/(L/2)``, an arched, gently undulating curve; the cross-section is evaluated at the
    distance ``(v − v_c(u)) / sqrt(1 + v_c'(u)²)`` (perpendicular distance for a slowly bending line) and
    tapered with a smoothstep over the last quarter of its half-length. Only the band of rows the
    wrinkle can reach is evaluated.
    """
    ext_u, ext_v = extent
    n = p.n_wrinkles if p.n_wrinkles is not None else max(1, int(round(ext_v / p.wrinkle_spacing_mm)))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED_0001]))
    height = np.zeros((vv.size, uu.size), dtype=np.float64)
    labels = np.zeros(height.shape, dtype=np.int32)
    depths, widths = np.empty(n), np.empty(n)
    for i in range(n):
        y0 = (i + 0.5 + 0.5 * (rng.random() - 0.5)) * ext_v / n
        length = ext_u * rng.uniform(0.6, 1.1)
        xc = ext_u * rng.uniform(0.3, 0.7)
        sag = rng.choice([-1, 1]) * rng.uniform(0.3, 2.0) * min(1.0, length / 40.0)
        tilt = np.tan(np.deg2rad(rng.uniform(-4, 4)))
        amp, lam, phase = rng.uniform(0.1, 0.4), rng.uniform(8, 25), rng.uniform(0, 2 * np.pi)
        depth = rng.uniform(*p.wrinkle_depth_mm)
        width = rng.uniform(*p.wrinkle_width_mm)
        depths[i], widths[i] = depth, width
        t = (uu - xc) / (0.5 * length)
        arg = 2 * np.pi * uu / lam + phase
        yc = y0 + tilt * (uu - xc) + sag * t * t + amp * np.sin(arg)
        slope = tilt + 2 * sag * t / (0.5 * length) + amp * 2 * np.pi / lam * np.cos(arg)
        inv_norm = 1.0 / np.sqrt(1 + slope * slope)
        c = np.clip((1 - np.abs(t)) / 0.25, 0, 1)
        taper = c * c * (3 - 2 * c)                              # smoothstep over the last quarter
        cols = np.flatnonzero(taper > 0)
        reach = 6 * width
        rows = np.flatnonzero((vv >= yc[cols].min() - reach) & (vv <= yc[cols].max() + reach)) if cols.size else []
        if len(cols) == 0 or len(rows) == 0:
            continue
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        d = (vv[r0:r1, None] - yc[None, c0:c1]) * inv_norm[None, c0:c1]
        if p.wrinkle_profile == "gaussian":
            prof = np.exp(-0.5 * (d / (width * _FWHM_TO_SIGMA)) ** 2)
        else:
            prof = np.maximum(0.0, 1.0 - np.abs(d) / width)
        height[r0:r1, c0:c1] -= depth * taper[None, c0:c1] * prof
        lab = labels[r0:r1, c0:c1]
        lab[(prof >= 0.5) & (taper[None, c0:c1] > 0.05) & (lab == 0)] = i + 1
    return height, labels, depths, widths


def _form(u, v, extent, p: SkinSurfaceParams, seed: int) -> np.ndarray:
    uc, vc = extent[0] / 2, extent[1] / 2
    rx, ry = p.form_radius_mm
    z = -(u - uc) ** 2 / (2 * rx) - (v - vc) ** 2 / (2 * ry)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED_0002]))
    for _ in range(3):
        lam, th, ph = rng.uniform(10, 30), rng.uniform(0, np.pi), rng.uniform(0, 2 * np.pi)
        z += p.form_undulation_mm / 3 * np.cos(2 * np.pi * (np.cos(th) * u + np.sin(th) * v) / lam + ph)
    return z


def skin_height_field(shape: tuple[int, int], *, pixel_size_mm: float, seed: int = 0,
                      params: SkinSurfaceParams | None = None, **overrides) -> SkinSurface:
    """Synthetic forehead-like skin patch (deterministic from ``seed``).

    Parameters
    ----------
    shape : (int, int)
        (H, W) in pixels.
    pixel_size_mm : float
        Side of one pixel, mm. Features are specified in mm, so the same seed and extent
        ``shape × pixel_size_mm`` give the same physical surface at any pixel size (sampled at pixel centres).
    seed : int
        Seed of every random choice.
    params : SkinSurfaceParams, optional
        Physical parameters (defaults: :class:`SkinSurfaceParams`).
    **overrides
        Field replacements for ``params``, e.g. ``n_wrinkles=2``.

    Returns
    -------
    SkinSurface
    """
    h, w = (int(s) for s in shape)
    if h < 2 or w < 2:
        raise SyntheticError(f"shape must be at least (2, 2), got {shape}")
    ps = float(pixel_size_mm)
    if not np.isfinite(ps) or ps <= 0:
        raise SyntheticError(f"pixel_size_mm must be finite and > 0, got {pixel_size_mm}")
    p = dataclasses.replace(params or SkinSurfaceParams(), **overrides)
    seed = int(seed)
    uu = (np.arange(w) + 0.5) * ps
    vv = (np.arange(h) + 0.5) * ps
    u, v = np.meshgrid(uu, vv)
    extent = (w * ps, h * ps)
    angle = 2 * np.pi * _hash_uniform(seed, 7, 0)[0]
    prim = _line_network(u, v, spacing=p.primary_spacing_mm, width=p.primary_width_mm,
                         depth=p.primary_depth_mm, jitter=p.jitter, anisotropy=p.anisotropy, angle=angle,
                         seed=seed, layer=1)
    sec = _line_network(u, v, spacing=p.secondary_spacing_mm, width=p.secondary_width_mm,
                        depth=p.secondary_depth_mm, jitter=p.jitter, anisotropy=1.0, angle=angle + 0.7,
                        seed=seed, layer=2)
    micro = np.minimum(prim, sec)
    wr, labels, depths, widths = _wrinkles(uu, vv, extent, p, seed)
    form = _form(u, v, extent, p, seed)
    height = (form + micro + wr).astype(np.float32)
    return SkinSurface(height_mm=height, wrinkle_mask=labels > 0, wrinkle_labels=labels,
                       wrinkle_depth_mm=depths, wrinkle_width_mm=widths,
                       microrelief_mm=micro.astype(np.float32), wrinkles_mm=wr.astype(np.float32),
                       form_mm=form.astype(np.float32), pixel_size_mm=ps, seed=seed, params=p)
