"""Fractal dimension of a height map: cube counting (thesis Fig. 4.8) and the power-spectrum method.

Public objects
--------------
fractal_dimension    dispatcher ``fractal_dimension(height_mm, *, pixel_size_mm, method=...)`` -> FractalResult.
FRACTAL_METHODS      registry ``name -> function``: ``"power_spectrum"``, ``"cube_counting"``.
power_spectrum_dimension   D = (8 - β) / 2 from the radially averaged PSD ``P(f) ∝ f^-β``.
cube_counting_dimension    D = -slope of log N(ε) vs log ε (cubes of side ε covering the surface).
FractalResult        frozen record: D, fitted scale range (mm), R², slope, the fitted points, and ``warning``: why
                     D is not meaningful for this map ("" when it is).
MIN_RELIEF_RATIO     cube counting needs the surface to span >= 1 box height per box at the smallest box.
MIN_R_SQUARED        the power-spectrum fit must be a power law (R² >= 0.9).

Choosing a method. The power-spectrum method is the accurate one for self-affine (fBm-like) surfaces: on
spectrally synthesised 512 x 512 fBm of D = 2.2, 2.5 and 2.8 (Sq 0.05 mm, 0.01 mm pixels) it recovers D within
-0.026..+0.035, SD 0.013 over seeds (``tests/test_fractal.py`` asserts ±0.06). Cube counting is the thesis' method,
kept for comparability; it is biased low and depends on the height/lateral scaling (heights and pixel size both in
mm) and on the box range. Measured on the same surfaces (seeds 0-9) with the default boxes (2-32 px):
D = 2.2 -> 2.09-2.14, D = 2.5 -> 2.19-2.26, D = 2.8 -> 2.33-2.42 (the tests: below the truth, ordered);
rescaling the heights to a range of 4x the lateral extent moves these to 2.21-2.23, 2.37-2.39, 2.52-2.53.
Compare cube-counting values only between surfaces of similar amplitude measured with the same pixel size and
box sizes.

When a dimension is meaningless (``FractalResult.warning`` says why; the measurement report then gives NaN and
the reason, never the number). Cube counting: when the surface spans less than one cube per box at the smallest
box (``relief_ratio`` = mean height range of a box / its side < 1), ``N(ε)`` counts the boxes, not the surface,
and D → 2 whatever the truth: at Sq 10 µm and 65 µm pixels (skin as this rig sees it) it returns 2.04 for fBm of
D = 2.2, 2.5 and 2.8 alike (ρ = 0.01-0.07); at ρ ≈ 1 it is still 0.2-0.3 low, at ρ = 8-48 0.1-0.3 low. Power
spectrum: when the spectrum is no power law over the fit range (R² < :data:`MIN_R_SQUARED`) or its slope gives
a D outside 2..3 (e.g. a sinusoid, a few wrinkles on smooth skin).

Both assume a full rectangle: for the power spectrum, invalid pixels are filled with the mean (0 after removal)
before a Hann window; for cube counting, a box counts if it contains at least one valid pixel.

References
----------
Thesis §4.6.4 and Fig. 4.8 (cube counting). B. B. Mandelbrot, *The Fractal Geometry of Nature*, 1982.
H.-O. Peitgen, D. Saupe (eds.), *The Science of Fractal Images*, Springer 1988, ch. 2 (spectral synthesis,
``P(f) ∝ f^-(2H+2)`` for a surface with Hurst exponent H, D = 3 - H). B. Dubuc et al., "Evaluating the fractal
dimension of surfaces", Proc. R. Soc. Lond. A 425:113-127, 1989, doi:10.1098/rspa.1989.0090.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft

from .result import RoughnessError, positive, valid_data

__all__ = ["FRACTAL_METHODS", "MIN_RELIEF_RATIO", "MIN_R_SQUARED", "FractalResult", "cube_counting_dimension",
           "fractal_dimension", "power_spectrum_dimension"]

#: cube counting: least mean height range of a box (in box sides) at the smallest box for a meaningful D
MIN_RELIEF_RATIO = 1.0
#: power spectrum: least R² of the log-log fit for the spectrum to be a power law (a fractal)
MIN_R_SQUARED = 0.9


@dataclass(frozen=True)
class FractalResult:
    """Fractal dimension estimate.

    Attributes
    ----------
    D : float
        Fractal dimension of the surface (2 <= D <= 3 for a surface; dimensionless).
    method : str
        Registry name of the method.
    scale_range_mm : tuple of float
        (smallest, largest) length scale of the fit in mm (wavelengths ``1/f`` for the power spectrum, cube
        sides for cube counting).
    r_squared : float
        Coefficient of determination of the log-log line fit.
    slope : float
        Fitted log-log slope (``-β`` for the spectrum, ``-D`` for cube counting).
    log_x, log_y : tuple of float
        The fitted points (natural logs), for plotting.
    warning : str
        Why D is not meaningful for this map and sampling ("" when it is; module docstring).
    relief_ratio : float or None
        Cube counting: mean height range of the smallest boxes divided by their side.
    """

    D: float
    method: str
    scale_range_mm: tuple[float, float]
    r_squared: float
    slope: float
    log_x: tuple[float, ...]
    log_y: tuple[float, ...]
    warning: str = ""
    relief_ratio: float | None = None


def _linfit(x: np.ndarray, y: np.ndarray, weight: np.ndarray | None = None) -> tuple[float, float, float]:
    """Weighted least-squares line; returns (slope, intercept, weighted R²)."""
    wt = np.ones_like(x) if weight is None else weight
    slope, icpt = np.polyfit(x, y, 1, w=np.sqrt(wt))
    res = y - (slope * x + icpt)
    ym = np.sum(wt * y) / np.sum(wt)
    ss = float(np.sum(wt * (y - ym) ** 2))
    return float(slope), float(icpt), 1.0 - float(np.sum(wt * res ** 2)) / ss if ss > 0 else 1.0


def power_spectrum_dimension(height_mm, *, pixel_size_mm: float, mask=None,
                             wavelength_range_mm: tuple[float, float] | None = None,
                             n_bins: int = 30) -> FractalResult:
    """Fractal dimension from the radially averaged power spectral density.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map in mm (NaN = invalid, filled with the mean). Form should be removed first.
    pixel_size_mm : float
        Pixel pitch in mm.
    mask : (H, W) array_like of bool, optional
        Valid pixels.
    wavelength_range_mm : (float, float), optional
        (shortest, longest) wavelength of the fit in mm. Default: from 4 pixels to 1/4 of the shorter side
        (avoids the lowest, poorly sampled frequencies and the aliased / interpolation-damped highest ones).
    n_bins : int
        Number of logarithmic radial frequency bins in the fit range.

    Returns
    -------
    FractalResult
        ``D = (8 - β) / 2`` where ``P(f) ∝ f^-β`` (``β = 2H + 2``, ``D = 3 - H``); ``r_squared`` of the fit.

    Raises
    ------
    RoughnessError
        Bad arguments, a map smaller than 16 x 16, an empty wavelength range.
    """
    dx = positive("pixel_size_mm", pixel_size_mm)
    z, valid = valid_data("height_mm", height_mm, 2, mask, min_valid=16)
    h, w = z.shape
    if min(h, w) < 16:
        raise RoughnessError(f"height_mm must be at least 16 x 16 for a spectrum, got {z.shape}")
    z = np.where(valid, z - z[valid].mean(), 0.0)
    win = np.hanning(h)[:, None] * np.hanning(w)[None, :]
    p = np.abs(fft.rfft2(z * win)) ** 2
    fr = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.rfftfreq(w)[None, :]) / dx  # cycles per mm
    lo_mm, hi_mm = wavelength_range_mm if wavelength_range_mm is not None else (4 * dx, min(h, w) * dx / 4)
    lo_mm, hi_mm = positive("wavelength_range_mm[0]", lo_mm), positive("wavelength_range_mm[1]", hi_mm)
    if not lo_mm < hi_mm:
        raise RoughnessError(f"wavelength_range_mm must be (shortest, longest), got {(lo_mm, hi_mm)}")
    edges = np.geomspace(1.0 / hi_mm, 1.0 / lo_mm, int(n_bins) + 1)
    idx = np.digitize(fr.ravel(), edges) - 1
    ok = (idx >= 0) & (idx < n_bins)
    counts = np.bincount(idx[ok], minlength=n_bins)
    sums = np.bincount(idx[ok], weights=p.ravel()[ok], minlength=n_bins)
    fsum = np.bincount(idx[ok], weights=fr.ravel()[ok], minlength=n_bins)
    good = (counts > 0) & (sums > 0)
    if np.count_nonzero(good) < 3:
        raise RoughnessError(f"wavelength_range_mm={(lo_mm, hi_mm)} holds fewer than 3 frequency bins for a "
                             f"{h} x {w} map at {dx} mm/pixel")
    lx, ly = np.log(fsum[good] / counts[good]), np.log(sums[good] / counts[good])
    # the log of a bin mean of k chi-square(2) periodogram values has variance ~1/k: weight by k
    slope, _, r2 = _linfit(lx, ly, counts[good].astype(np.float64))
    d = (8.0 + slope) / 2.0
    warning = ("" if r2 >= MIN_R_SQUARED and 2.0 <= d <= 3.0 else
               f"the spectrum is no power law of a surface over {lo_mm:.3g}-{hi_mm:.3g} mm (R² = {r2:.2f}, "
               f"need >= {MIN_R_SQUARED}; D = {d:.2f}, a surface's lies in 2..3): the surface is not self-affine")
    return FractalResult(D=float(d), method="power_spectrum", scale_range_mm=(lo_mm, hi_mm),
                         r_squared=r2, slope=slope, log_x=tuple(lx.tolist()), log_y=tuple(ly.tolist()),
                         warning=warning)


def _box_extreme(z: np.ndarray, s: int, op) -> np.ndarray:
    """``op`` (np.fmax / np.fmin: NaN ignored, NaN for all-NaN boxes) over every box of ``s`` cells, i.e. the
    ``(s + 1)²`` grid points ``[i s, i s + s] x [j s, j s + s]``, separable (rows, then columns)."""
    nr, nc = (z.shape[0] - 1) // s, (z.shape[1] - 1) // s
    rows = op.reduce([z[o:o + s * nr:s] for o in range(s + 1)])              # (nr, W): over each box's rows
    return op.reduce([rows[:, o:o + s * nc:s] for o in range(s + 1)])        # (nr, nc)


def _merge2(m: np.ndarray, op) -> np.ndarray:
    """Box extremes of twice the side from those of ``m`` (2 x 2 neighbours; a trailing odd box is dropped)."""
    r, c = m.shape[0] // 2 * 2, m.shape[1] // 2 * 2
    m = op(m[0:r:2], m[1:r:2])
    return op(m[:, 0:c:2], m[:, 1:c:2])


def cube_counting_dimension(height_mm, *, pixel_size_mm: float, mask=None,
                            box_sizes_px: tuple[int, ...] | None = None) -> FractalResult:
    """Fractal dimension by cube counting (thesis Fig. 4.8).

    The map's cells (between grid points) are tiled with square boxes of ``s`` cells (side
    ``ε = s * pixel_size_mm``, ``(s + 1)²`` grid points, edges shared with the neighbouring boxes); over each box
    the surface spans ``floor(max/ε) - floor(min/ε) + 1`` cubes of side ε, heights measured from the lowest
    point (heights and lateral sizes both in mm).
    ``N(ε)`` is the total; ``D = -slope`` of ``log N`` against ``log ε``.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map in mm (NaN = invalid).
    pixel_size_mm : float
        Pixel pitch in mm (the height/lateral scaling matters for this method).
    mask : (H, W) array_like of bool, optional
        Valid pixels; a box counts if it holds at least one.
    box_sizes_px : tuple of int, optional
        Box sides in pixels (>= 1). Default: powers of two from 2 to 1/8 of the shorter side (in cells).

    Returns
    -------
    FractalResult
        ``scale_range_mm`` = (smallest, largest) ε; ``r_squared`` of the fit.

    Raises
    ------
    RoughnessError
        Bad arguments, fewer than 3 box sizes.
    """
    dx = positive("pixel_size_mm", pixel_size_mm)
    z, valid = valid_data("height_mm", height_mm, 2, mask, min_valid=4)
    z = np.where(valid, z - z[valid].min(), np.nan)  # cube layers start at the lowest point, not at z = 0
    h, w = z.shape
    n_cells = min(h, w) - 1
    if box_sizes_px is None:
        box_sizes_px = tuple(2 ** k for k in range(1, 32) if 2 ** k <= n_cells // 8)
    sizes = np.asarray(box_sizes_px)
    if sizes.size < 3 or np.any(sizes < 1) or np.any(sizes > n_cells):
        raise RoughnessError(f"box_sizes_px needs >= 3 sizes in [1, {n_cells}] pixels, got {box_sizes_px!r}")
    counts, relief = [], []
    prev = None
    for s in sizes.tolist():
        eps = s * dx
        if prev is not None and s == 2 * prev[0]:
            # a box of 2k cells is the union of 2 x 2 boxes of k cells (shared edges): its extremes are theirs
            zmax, zmin = _merge2(prev[1], np.fmax), _merge2(prev[2], np.fmin)
        else:
            zmax, zmin = _box_extreme(z, s, np.fmax), _box_extreme(z, s, np.fmin)
        prev = (s, zmax, zmin)
        ok = np.isfinite(zmax)
        counts.append(float(np.sum(np.floor(zmax[ok] / eps) - np.floor(zmin[ok] / eps) + 1)))
        relief.append(float(np.mean(zmax[ok] - zmin[ok])) / eps)
    lx, ly = np.log(sizes * dx), np.log(np.asarray(counts))
    slope, _, r2 = _linfit(lx, ly)
    rho = relief[int(np.argmin(sizes))]
    warning = "" if rho >= MIN_RELIEF_RATIO else (
        f"the heights span {rho:.2g} box sides per {sizes.min() * dx:.3g} mm box (need >= {MIN_RELIEF_RATIO:g}): "
        f"so little relief against the pixel size makes cube counting count boxes, D -> 2 whatever the surface; "
        f"use the power-spectrum D")
    return FractalResult(D=float(-slope), method="cube_counting",
                         scale_range_mm=(float(sizes.min() * dx), float(sizes.max() * dx)), r_squared=r2,
                         slope=slope, log_x=tuple(lx.tolist()), log_y=tuple(ly.tolist()), warning=warning,
                         relief_ratio=rho)


#: name -> estimator ``f(height_mm, *, pixel_size_mm, mask=None, **options) -> FractalResult``.
FRACTAL_METHODS = {"power_spectrum": power_spectrum_dimension, "cube_counting": cube_counting_dimension}


def fractal_dimension(height_mm, *, pixel_size_mm: float, method: str = "power_spectrum", mask=None,
                      **options) -> FractalResult:
    """Fractal dimension of a height map by a method of :data:`FRACTAL_METHODS`.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map in mm (NaN = invalid).
    pixel_size_mm : float
        Pixel pitch in mm.
    method : {"power_spectrum", "cube_counting"}
        See the module docstring for when to choose which.
    mask : (H, W) array_like of bool, optional
        Valid pixels.
    **options
        Passed to the estimator (``wavelength_range_mm``, ``n_bins`` / ``box_sizes_px``).

    Returns
    -------
    FractalResult

    Raises
    ------
    RoughnessError
        Unknown method (lists the valid ones) or the estimator's errors.
    """
    if method not in FRACTAL_METHODS:
        raise RoughnessError(f"unknown fractal method {method!r}; valid methods: {', '.join(FRACTAL_METHODS)}")
    return FRACTAL_METHODS[method](height_mm, pixel_size_mm=pixel_size_mm, mask=mask, **options)
