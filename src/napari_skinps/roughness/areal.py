"""Areal surface texture parameters (ISO 25178-2) of a scale-limited height map, masks respected.

Public objects
--------------
areal_parameters     all (or selected families of) parameters below -> RoughnessResult (values + units).
AREAL_PARAMETERS     registry ``name -> unit``; AREAL_FAMILIES registry ``family -> (function, names)``.
Smr, Smc             areal material ratio Smr(c) (%) and inverse areal material ratio Smc(mr) (mm).
Vm, Vv               material / void volume at a material ratio (mm³/mm² = mm).
autocorrelation      masked, normalised autocorrelation function (lags in mm) used by Sal and Str.
angular_spectrum     angular power spectrum (deg) used by Std.

Families (computed once each, one pass):

===========  =====================================================================================
height       Sa, Sq, Ssk, Sku, Sp, Sv, Sz (mm, Ssk/Sku dimensionless)
hybrid       Sdq (dimensionless), Sdr (%) -- 7-point (6th-order central) slopes
spatial      Sal (mm), Str (1) -- autocorrelation, threshold s = 0.2; Std (deg) -- angular spectrum
functional   Sk, Spk, Svk (mm), Smr1, Smr2 (%) -- ISO 13565-2 construction on the areal material ratio
             curve; Vmp, Vmc, Vvc, Vvv (mm³/mm²) at p = 10 %, q = 80 %
===========  =====================================================================================

Conventions. ``height_mm`` is the S-L (or S-F) surface, e.g. :func:`napari_skinps.roughness.filters.areal_filter` output;
by default (``reference="mean"``) its mean over the valid pixels is removed (the reference plane of
ISO 25178-2 for a levelled surface); ``reference="none"`` keeps the heights. Invalid pixels (NaN or outside
``mask``) are excluded everywhere: height/functional statistics use only valid pixels; slopes use the 7-point
(6th-order central) difference of the profile Rdq along x and y where the 3 neighbours on each side are valid,
else the 5-point (4th-order), else the 3-point central, else the one-sided difference (array border and mask
edges), so every valid pixel with a valid neighbour along x and along y has a slope; the ACF is the masked
normalised autocorrelation ``IFFT|FFT(w z)|² / IFFT|FFT(w)|²`` (zero padded, so it is not circular); the angular
spectrum zero-fills invalid pixels after a Hann window. Angles are degrees counter-clockwise from +x (x right, y up).

Std is reported as the *lay* (texture) direction in [0, 180): the direction of the maximum of the angular power
spectrum (refined by the power-weighted principal axis of the frequencies within ±10° of it) plus 90° (the
spectrum of grooves peaks perpendicular to them). ``settings["Std_spectrum_peak_deg"]`` holds the raw spectral
peak direction of ISO 25178-2's definition.

Sdq is the root mean square gradient and Sdr the developed interfacial area ratio of ISO 25178-2:2012,
``100 · mean(sqrt(1 + |∇z|²) - 1)`` over those pixels (the midpoint rule of the standard's integral over the
same valid area as the height parameters, with the same gradient as Sdq). On a sinusoid the 7-point slope is
low by ``1 - (45 sin w - 9 sin 2w + sin 3w) / (30 w)`` (``w = 2π Δx / λ``): 0.15 % at 8 pixels per period.

A surface without relief is refused (:class:`RoughnessError`): Sq ≤ 1e-9 × (``height_scale_mm`` + pixel
size), where ``height_scale_mm`` is the largest |height| before form removal (default: of ``height_mm``).
Rounding in a plane / polynomial fit of heights of magnitude M leaves ~1e-16..1e-13 M; 1e-9 is well above that
and far below any measurable relief, so a constant map (or a plane the F-operator flattened) is never reported
as numbers.

Sk family: the material ratio curve is sampled at 0.01 % steps and the 40 % secant of least gradient is found
among those 6001 positions; ties (gradients equal to 1e-9 of the height range, i.e. rounding) go to the first
(lowest material ratio), as ISO 13565-2 says. For a sinusoid the curve ``A cos(π mr)`` is steepest at 50 %,
so the least-gradient windows are 0-40 % and 60-100 % (a tie): the first one is used (Spk = 0, Smr1 = 0).

Str: the ratio of the shortest to the longest decay length of the ACF to s. Directions that do not decay within
the largest reliable lag (half the shorter side of the ROI's bounding box) use that lag, so Str is then an upper
bound; ``settings["Str_upper_bound"]`` says so (typical for grooves, where Str -> 0).

References
----------
ISO 25178-2:2012 Geometrical product specifications (GPS) -- Surface texture: Areal -- Part 2: Terms,
definitions and surface texture parameters. ISO 13565-2:1996 (Rk construction: the 40 % central region is
where the secant has the least gradient; the equivalent straight line is the least-squares line over it).
ISO 25178-3:2012 (S-L surfaces). L. Blunt, X. Jiang (eds.), *Advanced Techniques for Assessment Surface
Topography*, Kogan Page 2003 (ACF, angular spectrum).
"""

from __future__ import annotations

import numpy as np
from scipy import fft, ndimage

from .profile import _slope7
from .result import RoughnessError, RoughnessResult, positive, valid_data

__all__ = ["AREAL_FAMILIES", "AREAL_PARAMETERS", "Smc", "Smr", "Vm", "Vv", "angular_spectrum",
           "areal_parameters", "autocorrelation"]


def _heights(height_mm, mask, reference: str, min_valid: int = 1) -> tuple[np.ndarray, np.ndarray]:
    if reference not in ("mean", "none"):
        raise RoughnessError(f"reference must be 'mean' or 'none', got {reference!r}")
    z, valid = valid_data("height_mm", height_mm, 2, mask, min_valid=min_valid)
    if reference == "mean":
        z = z - z[valid].mean()
    return np.where(valid, z, np.nan), valid


# --- material ratio -----------------------------------------------------------------------------------------
def _smr(h_sorted: np.ndarray, c: np.ndarray | float) -> np.ndarray:
    """% of samples with height >= c (``h_sorted`` ascending)."""
    n = h_sorted.size
    return 100.0 * (n - np.searchsorted(h_sorted, c, side="left")) / n


def _smc(h_sorted: np.ndarray, mr: np.ndarray | float) -> np.ndarray:
    mr = np.asarray(mr, dtype=np.float64)
    if np.any((mr < 0) | (mr > 100)):
        raise RoughnessError(f"mr_percent must be in [0, 100], got {mr!r}")
    # np.quantile's default (linear) rule, on the already sorted heights (no re-partition per quantile)
    n = h_sorted.size
    return np.interp((1.0 - mr / 100.0) * (n - 1), np.arange(n), h_sorted)


def _sorted_heights(height_mm, mask, reference) -> np.ndarray:
    z, valid = _heights(height_mm, mask, reference)
    return np.sort(z[valid])


def Smr(height_mm, c_mm, *, mask=None, reference: str = "mean"):
    """Areal material ratio Smr(c): percentage of the (valid) area with height >= c.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Scale-limited surface in mm (NaN = invalid).
    c_mm : float or array_like
        Height level(s) c in mm relative to the reference (the mean plane for ``reference="mean"``).
    mask : (H, W) array_like of bool, optional
        ROI / valid pixels.
    reference : {"mean", "none"}
        Whether the mean height is removed first.

    Returns
    -------
    float or ndarray
        Smr in % (shape of ``c_mm``).

    References
    ----------
    ISO 25178-2:2012 (areal material ratio function).
    """
    return _smr(_sorted_heights(height_mm, mask, reference), np.asarray(c_mm, dtype=np.float64))[()]


def Smc(height_mm, mr_percent, *, mask=None, reference: str = "mean"):
    """Inverse areal material ratio Smc(mr): the height c (mm) at which Smr(c) = mr.

    Parameters
    ----------
    height_mm, mask, reference
        As in :func:`Smr`.
    mr_percent : float or array_like
        Material ratio(s) in % (0..100).

    Returns
    -------
    float or ndarray
        Height c in mm (linear interpolation between order statistics).

    References
    ----------
    ISO 25178-2:2012 (inverse areal material ratio function).
    """
    return _smc(_sorted_heights(height_mm, mask, reference), mr_percent)[()]


def _vm(h: np.ndarray, mr) -> float:
    return float(np.mean(np.maximum(h - _smc(h, mr), 0.0)))


def _vv(h: np.ndarray, mr) -> float:
    return float(np.mean(np.maximum(_smc(h, mr) - h, 0.0)))


def Vm(height_mm, mr_percent: float, *, mask=None, reference: str = "mean") -> float:
    """Material volume Vm(mr) per unit area (mm³/mm²): mean of ``max(z - Smc(mr), 0)`` (ISO 25178-2)."""
    return _vm(_sorted_heights(height_mm, mask, reference), mr_percent)


def Vv(height_mm, mr_percent: float, *, mask=None, reference: str = "mean") -> float:
    """Void volume Vv(mr) per unit area (mm³/mm²): mean of ``max(Smc(mr) - z, 0)`` (ISO 25178-2)."""
    return _vv(_sorted_heights(height_mm, mask, reference), mr_percent)


# --- ACF and angular spectrum -------------------------------------------------------------------------------
def autocorrelation(height_mm, *, pixel_size_mm: float, mask=None, reference: str = "mean",
                    max_lag_mm: float | None = None):
    """Masked, normalised areal autocorrelation function f_ACF(tx, ty) (ISO 25178-2).

    Parameters
    ----------
    height_mm : (H, W) array_like
        Heights in mm (NaN = invalid).
    pixel_size_mm : float
        Pixel pitch in mm.
    mask, reference
        As in :func:`Smr`.
    max_lag_mm : float, optional
        Only lags up to this length in each direction (rounded up to whole pixels, ``L``; default: all, H - 1
        and W - 1 pixels). Fewer lags need less zero padding: the FFTs are of size H + L instead of 2H - 1
        (no wrap-around for |lag| ≤ L).

    Returns
    -------
    acf : (2Ly+1, 2Lx+1) float64 ndarray
        ACF normalised to 1 at zero lag, centred at ``[Ly, Lx]`` (``Ly = H - 1``, ``Lx = W - 1`` unless
        ``max_lag_mm``); row offset ``+k`` is lag ``ty = -k dx`` (y up). NaN where fewer than 1/8 of the valid
        pixels overlap.
    lag_mm : float
        Lag step in mm (``pixel_size_mm``).
    """
    dx = positive("pixel_size_mm", pixel_size_mm)
    z, valid = _heights(height_mm, mask, reference, min_valid=2)
    h, w = z.shape
    ly, lx = h - 1, w - 1
    if max_lag_mm is not None:
        lag = int(np.ceil(positive("max_lag_mm", max_lag_mm) / dx - 1e-9))
        ly, lx = min(ly, max(lag, 1)), min(lx, max(lag, 1))
    shape = (fft.next_fast_len(h + ly, real=True), fft.next_fast_len(w + lx, real=True))
    zf = fft.rfft2(np.where(valid, z, 0.0), shape)
    # circular correlation of length N ≥ n + L: lags -L..L are free of wrap-around
    iy, ix = np.arange(-ly, ly + 1) % shape[0], np.arange(-lx, lx + 1) % shape[1]
    num = fft.irfft2(zf * zf.conj(), shape)[np.ix_(iy, ix)]
    if valid.all():  # every pixel valid: the overlap at lag (ty, tx) is (H - |ty|)(W - |tx|) pixels, exactly
        den = np.outer(h - np.abs(np.arange(-ly, ly + 1)), w - np.abs(np.arange(-lx, lx + 1))).astype(np.float64)
    else:
        wf = fft.rfft2(valid.astype(np.float64), shape)
        den = fft.irfft2(wf * wf.conj(), shape)[np.ix_(iy, ix)]
    h, w = ly + 1, lx + 1  # centre index below: [ly, lx]
    n0 = den[h - 1, w - 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        acf = num / den
    acf[den < n0 / 8.0] = np.nan
    c0 = acf[h - 1, w - 1]
    if not c0 > 0:
        raise RoughnessError("height_mm is constant inside the mask: the autocorrelation is undefined")
    return acf / c0, dx


def angular_spectrum(height_mm, *, mask=None, reference: str = "mean", step_deg: float = 0.5):
    """Angular power spectrum f_APS(θ) (ISO 25178-2) of a Hann-windowed height map.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Heights in mm (NaN = invalid, zero-filled).
    mask, reference
        As in :func:`Smr`.
    step_deg : float
        Angular step in degrees.

    Returns
    -------
    theta_deg : (n,) ndarray
        Directions of the spatial frequency vector in [0, 180), degrees CCW from +x (y up).
    aps : (n,) ndarray
        ``sum_r P(r, θ) r Δr`` on the polar-resampled (bilinear) power spectrum, arbitrary units.
    """
    step = positive("step_deg", step_deg)
    z, valid = _heights(height_mm, mask, reference, min_valid=2)
    return _aps(_hann_power(z, valid), step)


def _hann_power(z: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """fftshifted power spectrum of the Hann-windowed, zero-filled heights."""
    h, w = z.shape
    win = np.hanning(h)[:, None] * np.hanning(w)[None, :]
    return np.abs(np.fft.fftshift(fft.fft2(np.where(valid, z, 0.0) * win))) ** 2


def _aps(p: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    h, w = p.shape
    n = min(h, w)
    theta = np.arange(0.0, 180.0, step)
    rho = np.arange(1.0, max(n / 2.0 - 1.0, 1.5), 0.5)[None, :] / n  # radial frequency, cycles per pixel
    t = np.deg2rad(theta)[:, None]
    cols = w // 2 + rho * np.cos(t) * w  # fftshifted index of fx = rho cos(t)
    rows = h // 2 - rho * np.sin(t) * h  # fy is up: toward lower row index
    vals = ndimage.map_coordinates(p, [rows.ravel(), cols.ravel()], order=1, mode="constant").reshape(cols.shape)
    return theta, (vals * rho).sum(axis=1)


def _spectral_direction(z: np.ndarray, valid: np.ndarray, window_deg: float = 10.0) -> float:
    """Direction (deg in [0, 180)) of the maximum of the angular spectrum, refined to sub-bin accuracy by the
    principal axis of ``sum P f f^T`` over the frequencies within ``±window_deg`` of the APS maximum."""
    p = _hann_power(z, valid)
    theta_d, aps = _aps(p, 0.5)
    t0 = theta_d[int(np.argmax(aps))]
    h, w = z.shape
    fy = -np.fft.fftshift(np.fft.fftfreq(h))[:, None]
    fx = np.fft.fftshift(np.fft.fftfreq(w))[None, :]
    # candidates by a cheap cone test with 0.01° to spare, then the exact angular test on them only
    t = np.deg2rad(t0)
    cand = (fx * np.cos(t) + fy * np.sin(t)) ** 2 >= (fx * fx + fy * fy) * np.cos(np.deg2rad(window_deg + 0.01)) ** 2
    r, c = np.nonzero(cand)
    x, y = fx[0, c], fy[r, 0]
    d = np.abs((np.rad2deg(np.arctan2(y, x)) % 180.0 - t0 + 90.0) % 180.0 - 90.0)
    sel = (d <= window_deg) & ((x != 0) | (y != 0))
    pw, x, y = p[r[sel], c[sel]], x[sel], y[sel]
    txx, tyy, txy = np.sum(pw * x * x), np.sum(pw * y * y), np.sum(pw * x * y)
    # the second modulo maps -0.0 / -1e-15 (which `% 180` rounds to 180.0) into [0, 180)
    return float(np.rad2deg(0.5 * np.arctan2(2 * txy, txx - tyy)) % 180.0 % 180.0)


# --- families -----------------------------------------------------------------------------------------------
def _family_height(z, valid, dx, opts):
    v = z[valid]
    v2 = v * v
    sq = float(np.sqrt(np.mean(v2)))
    sp, sv = float(v.max()), float(-v.min())
    with np.errstate(invalid="ignore", divide="ignore"):
        ssk, sku = float(np.mean(v2 * v) / sq ** 3), float(np.mean(v2 * v2) / sq ** 4)
    return {"Sa": float(np.mean(np.abs(v))), "Sq": sq, "Ssk": ssk, "Sku": sku, "Sp": sp, "Sv": sv,
            "Sz": sp + sv}, {}


def _slope(z: np.ndarray, dx: float) -> np.ndarray:
    """Slope along the last axis: 7-point where its stencil is valid (z NaN = invalid), else 5-point, else
    3-point central, else one-sided; NaN where no neighbour along the axis is valid."""
    d = _slope7(z, dx) if z.shape[-1] >= 7 else np.full(z.shape, np.nan)
    r, c = np.nonzero(np.isnan(d))  # the lower orders only where the 7-point one is undefined (ends, mask edges)
    if r.size:
        zp = np.pad(z, ((0, 0), (2, 2)), constant_values=np.nan)  # NaN beyond the ends: stencils there fail
        c = c + 2
        lower = ((zp[r, c - 2] - 8 * zp[r, c - 1] + 8 * zp[r, c + 1] - zp[r, c + 2]) / (12.0 * dx),
                 (zp[r, c + 1] - zp[r, c - 1]) / (2.0 * dx), (zp[r, c + 1] - zp[r, c]) / dx,
                 (zp[r, c] - zp[r, c - 1]) / dx)   # 5-point, 3-point central, forward, backward
        v = lower[0]
        for low in lower[1:]:
            v = np.where(np.isnan(v), low, v)
        d[r, c - 2] = v
    return d


def _family_hybrid(z, valid, dx, opts):
    if min(z.shape) < 2:
        raise RoughnessError(f"height_mm must be at least 2 x 2 for slopes, got {z.shape}")
    g2 = _slope(z, dx) ** 2 + _slope(z.T, dx).T ** 2
    ok = valid & np.isfinite(g2)
    if not ok.any():
        raise RoughnessError("no pixel with valid neighbours for the slopes (Sdq, Sdr); the mask is too thin")
    g2 = g2[ok]
    return {"Sdq": float(np.sqrt(np.mean(g2))), "Sdr": float(100.0 * np.mean(np.sqrt(1.0 + g2) - 1.0))}, {}


def _family_spatial(z, valid, dx, opts):
    s = opts["acf_threshold"]
    rows, cols = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))  # ROI bounding box
    z, valid = z[box], valid[box]
    h, w = z.shape
    rmax = (min(h, w) - 1) / 2.0
    lag = int(np.ceil(rmax)) + 2  # the polar sampling below reaches rmax (+1 px for interpolation)
    acf, _ = autocorrelation(z, pixel_size_mm=dx, mask=valid, reference="none", max_lag_mm=lag * dx)
    h, w = (acf.shape[0] + 1) // 2, (acf.shape[1] + 1) // 2  # centre at [h - 1, w - 1]
    theta = np.deg2rad(np.arange(0.0, 180.0, 0.5))[:, None]
    r = np.arange(0.0, rmax, 0.5)[None, :]
    # lags without enough overlap (NaN) count as "not decayed" (2 > any threshold)
    vals = ndimage.map_coordinates(np.nan_to_num(acf, nan=2.0), [(h - 1 - r * np.sin(theta)).ravel(),
                                   (w - 1 + r * np.cos(theta)).ravel()], order=1).reshape(theta.size, r.size)
    below = vals <= s
    first = np.argmax(below, axis=1)
    decays = below.any(axis=1)
    i = np.maximum(first, 1)
    rr = r[0]
    v0, v1 = vals[np.arange(i.size), i - 1], vals[np.arange(i.size), i]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.isfinite(v1) & (v0 != v1), (v0 - s) / (v0 - v1), 0.0)
    length = np.where(decays, rr[i - 1] + np.clip(frac, 0, 1) * 0.5, rmax)
    peak = _spectral_direction(z, valid)
    values = {"Sal": float(length.min() * dx) if decays.any() else float("nan"),
              "Str": float(length.min() / length.max()) if decays.any() else float("nan"),
              "Std": float((peak + 90.0) % 180.0)}
    return values, {"Str_upper_bound": bool(not decays.all()), "Std_spectrum_peak_deg": float(peak),
                    "acf_threshold": s}


def _family_functional(z, valid, dx, opts):
    hs = np.sort(z[valid])
    p, q = opts["p_percent"], opts["q_percent"]
    mr = np.linspace(0.0, 100.0, 10001)
    c = _smc(hs, mr)
    win = 4000  # 40 % of the material ratio at 0.01 % steps (ISO 13565-2)
    drop = c[:-win] - c[win:]  # >= 0: the curve decreases
    # least gradient; drops equal to rounding (1e-9 of the height range) are ties -> the first (ISO 13565-2)
    j = int(np.flatnonzero(drop <= drop.min() + 1e-9 * (c[0] - c[-1]))[0])
    # the least-gradient secant only locates the central region; the equivalent straight line is the
    # least-squares line of the curve over that region (ISO 25178-2:2012 Annex B / ISO 13565-2 §4.3)
    slope, upper = np.polyfit(mr[j:j + win + 1], c[j:j + win + 1], 1)
    lower = upper + slope * 100.0
    smr1, smr2 = float(_smr(hs, upper)), float(_smr(hs, lower))
    a1 = 100.0 * np.mean(np.maximum(hs - upper, 0.0))
    a2 = 100.0 * np.mean(np.maximum(lower - hs, 0.0))
    vmp, vmq = _vm(hs, p), _vm(hs, q)
    vvp, vvq = _vv(hs, p), _vv(hs, q)
    values = {"Sk": float(upper - lower), "Spk": float(2 * a1 / smr1) if smr1 > 0 else 0.0,
              "Svk": float(2 * a2 / (100.0 - smr2)) if smr2 < 100 else 0.0, "Smr1": smr1, "Smr2": smr2,
              "Vmp": vmp, "Vmc": vmq - vmp, "Vvc": vvp - vvq, "Vvv": vvq}
    if opts["Smr_c_mm"] is not None:
        values["Smr"] = float(_smr(hs, float(opts["Smr_c_mm"])))
    if opts["Smc_mr_percent"] is not None:
        values["Smc"] = float(_smc(hs, float(opts["Smc_mr_percent"])))
    return values, {"p_percent": p, "q_percent": q, "Smr_c_mm": opts["Smr_c_mm"],
                    "Smc_mr_percent": opts["Smc_mr_percent"]}


#: name -> unit of every areal parameter.
AREAL_PARAMETERS = {"Sa": "mm", "Sq": "mm", "Ssk": "1", "Sku": "1", "Sp": "mm", "Sv": "mm", "Sz": "mm",
                    "Sdq": "1", "Sdr": "%", "Sal": "mm", "Str": "1", "Std": "deg", "Sk": "mm", "Spk": "mm",
                    "Svk": "mm", "Smr1": "%", "Smr2": "%", "Vmp": "mm3/mm2", "Vmc": "mm3/mm2",
                    "Vvc": "mm3/mm2", "Vvv": "mm3/mm2", "Smr": "%", "Smc": "mm"}

#: family -> (function ``f(z_nan, valid, pixel_size_mm, options) -> (values, settings)``, parameter names).
AREAL_FAMILIES = {
    "height": (_family_height, ("Sa", "Sq", "Ssk", "Sku", "Sp", "Sv", "Sz")),
    "hybrid": (_family_hybrid, ("Sdq", "Sdr")),
    "spatial": (_family_spatial, ("Sal", "Str", "Std")),
    "functional": (_family_functional, ("Sk", "Spk", "Svk", "Smr1", "Smr2", "Vmp", "Vmc", "Vvc", "Vvv")),
}


def _check_relief(z, valid, dx, scale_mm):
    """Refuse a surface whose Sq is rounding error relative to its heights (see the module docstring)."""
    v = z[valid]
    sq = float(np.sqrt(np.mean((v - v.mean()) ** 2)))
    limit = 1e-9 * (scale_mm + dx)
    if not sq > limit:
        raise RoughnessError(f"height_mm has no relief: Sq = {sq:.3g} mm <= 1e-9 x (max |height| {scale_mm:.3g} mm "
                             f"+ pixel {dx:g} mm) = {limit:.3g} mm; the surface is constant (or a plane / "
                             f"polynomial that form removal flattened) and its texture parameters are undefined")


def areal_parameters(height_mm, *, pixel_size_mm: float, mask=None, families=None, reference: str = "mean",
                     acf_threshold: float = 0.2, p_percent: float = 10.0, q_percent: float = 80.0,
                     Smr_c_mm: float | None = None, Smc_mr_percent: float | None = None,
                     height_scale_mm: float | None = None) -> RoughnessResult:
    """ISO 25178-2 areal parameters of a scale-limited surface.

    Parameters
    ----------
    height_mm : (H, W) array_like
        S-L (or S-F) surface in mm on a square grid (e.g. :func:`napari_skinps.roughness.filters.areal_filter`
        high-pass); NaN = invalid pixel.
    pixel_size_mm : float
        Pixel pitch in mm (square pixels).
    mask : (H, W) array_like of bool, optional
        ROI and/or valid pixels; ``None`` = all finite pixels.
    families : sequence of str, optional
        Subset of :data:`AREAL_FAMILIES` (``"height"``, ``"hybrid"``, ``"spatial"``, ``"functional"``);
        ``None`` = all.
    reference : {"mean", "none"}
        Remove the mean height over the valid pixels first (default) or not.
    acf_threshold : float
        ACF threshold s for Sal and Str (ISO default 0.2), in (0, 1).
    p_percent, q_percent : float
        Material ratios for the volume parameters (ISO defaults p = 10 %, q = 80 %).
    Smr_c_mm, Smc_mr_percent : float, optional
        If given, also report ``Smr`` at height ``c`` (mm) and ``Smc`` at material ratio ``mr`` (%).
    height_scale_mm : float, optional
        Largest |height| (mm) of the map before form removal / filtering, for the no-relief check; default the
        largest |height_mm| over the valid pixels. Pass it when ``height_mm`` is already levelled.

    Returns
    -------
    RoughnessResult
        ``values`` by the standard's names, ``units`` from :data:`AREAL_PARAMETERS`, ``settings`` with the
        options, ``n_valid`` and the per-family notes (``Str_upper_bound``, ``Std_spectrum_peak_deg``).

    Raises
    ------
    RoughnessError
        Unknown family (lists the valid ones), bad arguments, mask shape mismatch, empty or all-invalid ROI,
        surface without relief (constant within rounding, see the module docstring).

    Notes
    -----
    See the module docstring for the definitions, the mask handling and the Std/Str conventions.
    """
    dx = positive("pixel_size_mm", pixel_size_mm)
    fams = tuple(AREAL_FAMILIES) if families is None else tuple(families)
    unknown = [f for f in fams if f not in AREAL_FAMILIES]
    if unknown:
        raise RoughnessError(f"unknown parameter famil(ies) {unknown}; valid: {', '.join(AREAL_FAMILIES)}")
    if not 0 < acf_threshold < 1:
        raise RoughnessError(f"acf_threshold must be in (0, 1), got {acf_threshold!r}")
    if not 0 <= p_percent < q_percent <= 100:
        raise RoughnessError(f"need 0 <= p_percent < q_percent <= 100, got {p_percent!r}, {q_percent!r}")
    z, valid = _heights(height_mm, mask, reference)
    if height_scale_mm is None:
        height_scale_mm = float(np.max(np.abs(np.asarray(height_mm, dtype=np.float64)[valid])))
    elif not (np.isfinite(height_scale_mm) and height_scale_mm >= 0):
        raise RoughnessError(f"height_scale_mm must be a finite number >= 0, got {height_scale_mm!r}")
    _check_relief(z, valid, dx, float(height_scale_mm))
    opts = {"acf_threshold": float(acf_threshold), "p_percent": float(p_percent), "q_percent": float(q_percent),
            "Smr_c_mm": Smr_c_mm, "Smc_mr_percent": Smc_mr_percent}
    values, settings = {}, {"pixel_size_mm": dx, "reference": reference, "families": fams,
                            "n_valid": int(np.count_nonzero(valid)), "standard": "ISO 25178-2:2012"}
    for fam in fams:
        v, s = AREAL_FAMILIES[fam][0](z, valid, dx, opts)
        values.update(v)
        settings.update(s)
    return RoughnessResult(values, {k: AREAL_PARAMETERS[k] for k in values}, settings)
