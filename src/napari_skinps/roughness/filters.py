"""Gaussian profile/areal filters (ISO 16610-21/-61) and least-squares form removal, cut-offs in mm.

Public objects
--------------
ALPHA                   ``sqrt(ln 2 / pi)`` ~= 0.4697, the Gaussian weighting constant (50 % transmission at λc).
gaussian_weights        sampled, normalised weighting function ``s(x)`` (1-D kernel, unit sum).
profile_filter          ISO 16610-21 profile Gaussian along the last axis; ``kind`` = lowpass/highpass/bandpass.
areal_filter            ISO 16610-61 areal Gaussian (separable) on an (H, W) map; same kinds.
FILTER_KINDS            registry ``kind -> f(z, w, cutoffs, pixel_size_mm, ...)`` used by both dispatchers.
correlate_along         1-D correlation with a symmetric kernel; by FFT beyond ``FFT_TAPS`` taps (zero-padded ends).
fit_polynomial_form     masked least-squares polynomial (total degree ``degree``) of a profile or height map.
remove_form             subtract a fitted form; ``method`` = "plane" (degree 1) or "polynomial".
FORM_METHODS            registry ``method -> degree policy`` used by :func:`remove_form`.
FilterError             raised for invalid inputs (a ``ValueError``).

Weighting function (ISO 16610-21 weighting function; ISO 16610-61 is its rotationally symmetric, separable product;
thesis eq. 4.2)::

    s(x) = 1 / (alpha * lc) * exp(-pi * (x / (alpha * lc))**2),   alpha = sqrt(ln 2 / pi)

so the low-pass transmission of a sinusoid of wavelength λ is ``exp(-pi * (alpha * lc / λ)**2)`` = 50 % at
``λ = lc``; the high-pass (roughness) is ``z - lowpass(z)`` and also transmits 50 % at λc. The band-pass
(λs, λc) is ``lowpass_λs(z) - lowpass_λc(z)`` (ISO 3274 / ISO 25178-3 S-L surface).

End effects and invalid data: masked normalised convolution. With ``w`` = 1 on valid, finite samples and 0
elsewhere, ``lowpass = (s * (w z)) / (s * w)``. Outside the array the data are zero-weighted
(``end_effect="normalised"``, default): this renormalises the kernel over the samples that exist -- the
zero-order end correction of ISO 16610-28 -- so no padding values are invented, and NaN/masked samples neither
contribute nor propagate. ``end_effect="reflect"`` instead mirrors the data at the array border (the weights
``w`` are mirrored with them). Either way, output samples with less than ``min_weight`` (default 1 %) of the
kernel's weight on valid data are NaN, and samples outside the mask are NaN. The kernel is truncated at
``±truncate * lc`` (default 1.0, where ``s`` has fallen to 6e-7 of its peak) and renormalised to unit sum.
Within about 0.5 λc of an end (or of a mask edge) both modes are approximations: the renormalised mean line is
exact for data locally even about the end but biased where the profile slopes there (e.g. a sine starting at
its zero crossing: mean line 0.61 instead of ~0.01 at the first sample); "reflect" is exact for data mirror-
symmetric about the end. ISO 4288 therefore evaluates the central part (see ``roughness_profile``).

References
----------
ISO 16610-21:2011 Geometrical product specifications (GPS) -- Filtration -- Part 21: Linear profile filters:
Gaussian filters. ISO 16610-61:2015 Part 61: Linear areal filters: Gaussian filters. ISO 16610-28:2016 Part 28:
Profile filters: End effects. ISO 25178-3:2012 Specification operators (S-L surfaces, nesting index).
Thesis eq. 4.2 (Gaussian weighting with alpha = sqrt(ln 2 / pi)).
"""

from __future__ import annotations

import math
import numbers
from itertools import combinations_with_replacement

import numpy as np
from scipy import fft, ndimage

from ..errors import SkinpsError

__all__ = ["ALPHA", "FILTER_KINDS", "FORM_METHODS", "FilterError", "areal_filter", "fit_polynomial_form",
           "gaussian_weights", "profile_filter", "remove_form"]

#: Gaussian weighting constant ``sqrt(ln 2 / pi)`` (ISO 16610-21 weighting function).
ALPHA = math.sqrt(math.log(2.0) / math.pi)

_END_EFFECTS = {"normalised": "constant", "reflect": "reflect"}


class FilterError(SkinpsError, ValueError):
    """Invalid input to a filter or form removal; the message names the argument and the problem."""


# --- validators ---------------------------------------------------------------------------------------------
def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise FilterError(f"{name} must be a positive finite number (mm), got {value!r}")
    return float(value)


def _as_data(name: str, z, ndim: int | tuple[int, ...]) -> np.ndarray:
    z = np.asarray(z)
    ndims = (ndim,) if isinstance(ndim, int) else ndim
    if z.ndim not in ndims or z.size == 0:
        raise FilterError(f"{name} must be a non-empty array with ndim in {ndims}, got shape {z.shape}")
    if not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
        raise FilterError(f"{name} must be a real numeric array, got dtype {z.dtype}")
    return z


def _weights(z: np.ndarray, mask, name: str = "mask") -> np.ndarray:
    """Float64 weights: 1 on finite samples inside ``mask``, else 0."""
    w = np.isfinite(z)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != z.shape:
            raise FilterError(f"{name} must have the data's shape {z.shape}, got {mask.shape}")
        w &= mask.astype(bool, copy=False)
    if not w.any():
        raise FilterError(f"no valid sample: the data are all NaN or {name} is empty; "
                          f"pass mask=None or a mask with valid samples")
    return w.astype(np.float64)


def _out_dtype(z: np.ndarray):
    return z.dtype if np.issubdtype(z.dtype, np.floating) else np.float64


# --- kernel -------------------------------------------------------------------------------------------------
def gaussian_weights(cutoff_mm: float, pixel_size_mm: float, *, truncate: float = 1.0) -> np.ndarray:
    """Sampled Gaussian weighting function of ISO 16610-21 (thesis eq. 4.2), normalised to unit sum.

    Parameters
    ----------
    cutoff_mm : float
        Cut-off wavelength λc in mm (> 0).
    pixel_size_mm : float
        Sampling interval Δx in mm (> 0).
    truncate : float, optional
        Half-width of the kernel in units of λc (default 1.0; ISO 16610-21 requires at least 0.5).

    Returns
    -------
    (2 m + 1,) float64 ndarray
        ``s(k Δx) Δx`` for ``k = -m..m``, ``m = ceil(truncate λc / Δx)``, rescaled to sum 1 (dimensionless).

    References
    ----------
    ISO 16610-21:2011 weighting function: ``s(x) = exp(-pi (x / (alpha lc))^2) / (alpha lc)``, ``alpha = sqrt(ln2/pi)``.
    """
    lc = _positive("cutoff_mm", cutoff_mm)
    dx = _positive("pixel_size_mm", pixel_size_mm)
    if not (isinstance(truncate, numbers.Real) and truncate >= 0.5):
        raise FilterError(f"truncate must be a number >= 0.5 (in units of cutoff_mm), got {truncate!r}")
    m = max(1, math.ceil(truncate * lc / dx))
    x = np.arange(-m, m + 1) * dx
    s = np.exp(-np.pi * (x / (ALPHA * lc)) ** 2) / (ALPHA * lc) * dx
    return s / s.sum()


#: kernels longer than this (taps) are applied by FFT when the ends are zero-padded: the direct sum costs
#: O(taps) per pixel (λc = 8 mm at 65 µm is 249 taps: 0.41 s per axis at 1000², by FFT 0.09 s)
FFT_TAPS = 100


def correlate_along(x: np.ndarray, k: np.ndarray, axis: int, mode: str) -> np.ndarray:
    """``ndimage.correlate1d(x, k, axis, mode, cval=0)`` for a symmetric odd kernel ``k``; long kernels with
    ``mode="constant"`` as a zero-padded FFT product along ``axis`` (correlation = convolution for a symmetric
    kernel; scipy.fft, not scipy.signal.oaconvolve, whose import alone costs ~0.5 s per process)."""
    if mode == "constant" and k.size > FFT_TAPS:
        n, m = x.shape[axis], k.size // 2
        size = fft.next_fast_len(n + k.size - 1, real=True)
        kf = fft.rfft(k, size)
        kf = kf.reshape([-1 if a == axis else 1 for a in range(x.ndim)])
        full = fft.irfft(fft.rfft(x, size, axis=axis) * kf, size, axis=axis)
        return np.take(full, np.arange(m, m + n), axis=axis)
    return ndimage.correlate1d(x, k, axis=axis, mode=mode, cval=0.0)


def _lowpass(z: np.ndarray, w: np.ndarray, cutoff_mm: float, pixel_size_mm: float, axes: tuple[int, ...],
             end_effect: str, truncate: float, min_weight: float) -> np.ndarray:
    """Masked normalised Gaussian convolution along ``axes`` (float64 in, float64 out, NaN where unsupported)."""
    k = gaussian_weights(cutoff_mm, pixel_size_mm, truncate=truncate)
    mode = _END_EFFECTS[end_effect]
    num = np.where(w > 0, z, 0.0)
    uniform = bool(w.size) and w.min() == w.max()  # every weight equal: the denominator is separable
    den = w.copy()
    for ax in axes:
        num = correlate_along(num, k, ax, mode)
        if uniform:  # the filtered weight of a constant is the product of 1-D filtered ones
            shape = [1] * w.ndim
            shape[ax] = w.shape[ax]
            den = den * correlate_along(np.ones(w.shape[ax]), k, 0, mode).reshape(shape)
        else:
            den = correlate_along(den, k, ax, mode)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[den < min_weight] = np.nan
    return out


# --- kinds (registry) ---------------------------------------------------------------------------------------
def _kind_lowpass(z, w, cutoffs, dx, **kw):
    (lc,) = cutoffs
    return _lowpass(z, w, lc, dx, **kw)


def _kind_highpass(z, w, cutoffs, dx, **kw):
    (lc,) = cutoffs
    return z - _lowpass(z, w, lc, dx, **kw)


def _kind_bandpass(z, w, cutoffs, dx, **kw):
    ls, lc = cutoffs
    return _lowpass(z, w, ls, dx, **kw) - _lowpass(z, w, lc, dx, **kw)


#: kind -> ``(f, n_cutoffs)``; ``f(z, w, cutoffs_mm, pixel_size_mm, axes=, end_effect=, truncate=, min_weight=)``.
FILTER_KINDS = {"lowpass": (_kind_lowpass, 1), "highpass": (_kind_highpass, 1), "bandpass": (_kind_bandpass, 2)}


def _cutoffs(kind: str, cutoff_mm, short_cutoff_mm) -> tuple[float, ...]:
    if kind not in FILTER_KINDS:
        valid = ", ".join(repr(k) for k in FILTER_KINDS)
        raise FilterError(f"unknown filter kind {kind!r}; valid kinds: {valid}")
    lc = _positive("cutoff_mm", cutoff_mm)
    if kind != "bandpass":
        if short_cutoff_mm is not None:
            raise FilterError(f"short_cutoff_mm is only used by kind='bandpass', got kind={kind!r}")
        return (lc,)
    if short_cutoff_mm is None:
        raise FilterError("kind='bandpass' needs short_cutoff_mm (λs, mm) as well as cutoff_mm (λc)")
    ls = _positive("short_cutoff_mm", short_cutoff_mm)
    if not ls < lc:
        raise FilterError(f"short_cutoff_mm (λs) must be smaller than cutoff_mm (λc), got {ls} >= {lc}")
    return (ls, lc)


def _filter(z, axes, *, cutoff_mm, pixel_size_mm, kind, short_cutoff_mm, mask, end_effect, truncate,
            min_weight):
    cutoffs = _cutoffs(kind, cutoff_mm, short_cutoff_mm)
    dx = _positive("pixel_size_mm", pixel_size_mm)
    if end_effect not in _END_EFFECTS:
        raise FilterError(f"unknown end_effect {end_effect!r}; valid: {', '.join(map(repr, _END_EFFECTS))}")
    if not (isinstance(min_weight, numbers.Real) and 0 < min_weight <= 1):
        raise FilterError(f"min_weight must be in (0, 1], got {min_weight!r}")
    dtype = _out_dtype(z)
    z64 = z.astype(np.float64)
    w = _weights(z64, mask)
    f, _ = FILTER_KINDS[kind]
    out = f(z64, w, cutoffs, dx, axes=axes, end_effect=end_effect, truncate=truncate, min_weight=min_weight)
    out[w == 0] = np.nan
    return out.astype(dtype, copy=False)


def profile_filter(profile_mm, *, cutoff_mm: float, pixel_size_mm: float, kind: str = "highpass",
                   short_cutoff_mm: float | None = None, mask=None, end_effect: str = "normalised",
                   truncate: float = 1.0, min_weight: float = 0.01) -> np.ndarray:
    """ISO 16610-21 Gaussian profile filter along the last axis.

    Parameters
    ----------
    profile_mm : (..., N) array_like
        Profile heights in mm sampled every ``pixel_size_mm`` along the last axis (leading axes: independent
        profiles). NaN marks invalid samples.
    cutoff_mm : float
        Long-wavelength cut-off λc in mm.
    pixel_size_mm : float
        Sampling interval in mm.
    kind : {"highpass", "lowpass", "bandpass"}
        ``"lowpass"``: the mean line (waviness); ``"highpass"`` (default): ``z - mean line`` (roughness);
        ``"bandpass"``: ``lowpass_λs - lowpass_λc`` (needs ``short_cutoff_mm``).
    short_cutoff_mm : float, optional
        Short-wavelength cut-off λs in mm, ``λs < λc``; only for ``kind="bandpass"``.
    mask : (..., N) array_like of bool, optional
        Valid samples; ``None`` means all finite samples.
    end_effect : {"normalised", "reflect"}
        End-effect handling (module docstring): kernel renormalised over existing valid samples (default) or
        mirrored data.
    truncate : float
        Kernel half-width in units of the cut-off.
    min_weight : float
        Output samples whose valid kernel weight is below this fraction are NaN.

    Returns
    -------
    (..., N) ndarray
        Filtered profile in mm (input float dtype kept, integers become float64); NaN outside the mask.

    Raises
    ------
    FilterError
        Unknown ``kind`` or ``end_effect`` (lists the valid ones), non-positive cut-off or pixel size,
        ``short_cutoff_mm`` missing or not below ``cutoff_mm``, mask shape mismatch, no valid sample.

    References
    ----------
    ISO 16610-21:2011; ISO 16610-28:2016 (end effects); thesis eq. 4.2.

    Examples
    --------
    >>> x = np.arange(2000) * 0.001
    >>> r = profile_filter(np.sin(2 * np.pi * x / 0.8), cutoff_mm=0.8, pixel_size_mm=0.001)
    >>> round(float(np.abs(r[800:1200]).max()), 2)   # 50 % transmission at λc
    0.5
    """
    z = _as_data("profile_mm", profile_mm, (1, 2))
    return _filter(z, (z.ndim - 1,), cutoff_mm=cutoff_mm, pixel_size_mm=pixel_size_mm, kind=kind,
                   short_cutoff_mm=short_cutoff_mm, mask=mask, end_effect=end_effect, truncate=truncate,
                   min_weight=min_weight)


def areal_filter(height_mm, *, cutoff_mm: float, pixel_size_mm: float, kind: str = "highpass",
                 short_cutoff_mm: float | None = None, mask=None, end_effect: str = "normalised",
                 truncate: float = 1.0, min_weight: float = 0.01) -> np.ndarray:
    """ISO 16610-61 areal Gaussian filter (separable product of two ISO 16610-21 kernels).

    Parameters
    ----------
    height_mm : (H, W) array_like
        Height map in mm on a square grid of pitch ``pixel_size_mm``; NaN marks invalid pixels.
    cutoff_mm, pixel_size_mm, kind, short_cutoff_mm, end_effect, truncate, min_weight
        As in :func:`profile_filter` (the nesting index of ISO 25178-3 is the cut-off λc / λs in mm).
    mask : (H, W) array_like of bool, optional
        Valid pixels (ROI and/or skin mask); ``None`` means all finite pixels.

    Returns
    -------
    (H, W) ndarray
        Filtered height in mm: L-filtered form/waviness (``"lowpass"``), S-L roughness surface (``"highpass"``
        or ``"bandpass"``); NaN outside the mask.

    Raises
    ------
    FilterError
        As :func:`profile_filter`.

    References
    ----------
    ISO 16610-61:2015; ISO 25178-3:2012; thesis eq. 4.2.
    """
    z = _as_data("height_mm", height_mm, 2)
    return _filter(z, (0, 1), cutoff_mm=cutoff_mm, pixel_size_mm=pixel_size_mm, kind=kind,
                   short_cutoff_mm=short_cutoff_mm, mask=mask, end_effect=end_effect, truncate=truncate,
                   min_weight=min_weight)


# --- form removal -------------------------------------------------------------------------------------------
def _monomials(coords: list[np.ndarray], degree: int) -> np.ndarray:
    """(n, n_terms) design matrix of all monomials of total degree <= ``degree`` in ``coords``."""
    cols = [np.ones_like(coords[0])]
    for d in range(1, degree + 1):
        for combo in combinations_with_replacement(range(len(coords)), d):
            term = np.ones_like(coords[0])
            for i in combo:
                term = term * coords[i]
            cols.append(term)
    return np.stack(cols, axis=1)


def fit_polynomial_form(z, *, degree: int = 1, mask=None, pixel_size_mm: float | None = None) -> np.ndarray:
    """Masked least-squares polynomial form of a profile or height map.

    Parameters
    ----------
    z : (N,) or (H, W) array_like
        Heights (mm, or any unit: the fit is linear so the form has the same unit). NaN samples are ignored.
    degree : int
        Total polynomial degree (1 = line / plane ``a + b x + c y``, 2 = quadric, ...), 0..6.
    mask : array_like of bool, optional
        Samples used for the fit (e.g. the ROI); the form is evaluated everywhere.
    pixel_size_mm : float, optional
        Only documents the lateral unit; the coordinates are normalised to [-1, 1] for conditioning, so the
        fitted form does not depend on it.

    Returns
    -------
    ndarray, shape of ``z``
        The fitted form (float64), defined on every sample.

    Raises
    ------
    FilterError
        Bad degree, bad shapes, fewer valid samples than polynomial terms.
    """
    z = _as_data("z", z, (1, 2))
    if isinstance(degree, bool) or not isinstance(degree, numbers.Integral) or not 0 <= degree <= 6:
        raise FilterError(f"degree must be an integer in 0..6, got {degree!r}")
    if pixel_size_mm is not None:
        _positive("pixel_size_mm", pixel_size_mm)
    z64 = z.astype(np.float64)
    w = _weights(z64, mask) > 0
    if z.ndim == 2 and degree <= 2 and min(z.shape) > 1:
        n_terms = (degree + 1) * (degree + 2) // 2
        if np.count_nonzero(w) < n_terms:
            raise FilterError(f"degree {degree} needs at least {n_terms} valid samples, got {int(np.count_nonzero(w))}")
        return _surface_form(z64, w, int(degree))
    # coordinates in the project frame (x right = column, y up = -row), scaled to [-1, 1]
    grids = np.meshgrid(*[np.linspace(-1.0, 1.0, n) if n > 1 else np.zeros(1) for n in z.shape], indexing="ij")
    coords = [grids[-1]] + ([-grids[0]] if z.ndim == 2 else [])
    coords = [c.ravel() for c in coords]
    a = _monomials(coords, int(degree))
    valid = w.ravel()
    if np.count_nonzero(valid) < a.shape[1]:
        raise FilterError(f"degree {degree} needs at least {a.shape[1]} valid samples, got "
                          f"{int(np.count_nonzero(valid))}")
    av, zv = (a, z64.ravel()) if valid.all() else (a[valid], z64.ravel()[valid])
    if degree <= 2:
        # normal equations: a few-term Gram matrix of [-1, 1] monomials is well conditioned (cond < 1e2), and
        # forming it costs a fraction of an SVD of the (n, terms) matrix (a plane on 1000² px: ~4x faster)
        coef, *_ = np.linalg.lstsq(av.T @ av, av.T @ zv, rcond=None)
    else:
        coef, *_ = np.linalg.lstsq(av, zv, rcond=None)
    return (a @ coef).reshape(z.shape)


def _surface_form(z: np.ndarray, w: np.ndarray, degree: int, step: int = 1) -> np.ndarray:
    """Least-squares polynomial form (total degree <= 2) of the map ``z`` through its pixels ``w`` (bool),
    fitted on every ``step``-th row and column and evaluated on the whole grid, without an (N, terms) design
    matrix: the normal equations' entries are the moments ``Σ w x^i y^j = (Yᵀ W X)[j, i]`` (small matrix
    products over the grid's powers; x = column, y = -row, both scaled to [-1, 1]), the form ``Y C Xᵀ`` -- the
    solution of :func:`fit_polynomial_form`, summed in another order (also the wrinkle reference's quadric)."""
    h, wd = z.shape
    x = np.linspace(-1.0, 1.0, wd)[:, None] ** np.arange(2 * degree + 1)      # (W, 2d+1): x = column
    y = (-np.linspace(-1.0, 1.0, h))[:, None] ** np.arange(2 * degree + 1)    # (H, 2d+1): y up = -row
    terms = [(0, 0)] + [(i, d - i) for d in range(1, degree + 1) for i in range(d, -1, -1)]  # (x, y) powers
    ws, xs, ys = w[::step, ::step], x[::step], y[::step]
    # einsum, not matmul, for the products with a map: OpenBLAS' threads spin-wait and cost more CPU than
    # these few multiply-adds per pixel
    mw = ys.T @ np.einsum("rc,ci->ri", ws.astype(np.float64), xs)   # mw[j, i] = Σ w x^i y^j
    mz = ys[:, :degree + 1].T @ np.einsum("rc,ci->ri", np.where(ws, z[::step, ::step], 0.0), xs[:, :degree + 1])
    gram = np.array([[mw[b + q, a + p] for (p, q) in terms] for (a, b) in terms])
    coef, *_ = np.linalg.lstsq(gram, np.array([mz[b, a] for (a, b) in terms]), rcond=None)
    cm = np.zeros((degree + 1, degree + 1))
    for c, (a, b) in zip(coef, terms):
        cm[b, a] = c
    yc = y[:, :degree + 1] @ cm                              # (H, d+1): the coefficient of each power of x
    out = yc[:, :1] * x[None, :, 0]
    for i in range(1, degree + 1):
        out += yc[:, i:i + 1] * x[None, :, i]
    return out


#: method -> ``degree`` (None = use the caller's ``degree``) for :func:`remove_form`.
FORM_METHODS = {"plane": 1, "polynomial": None}


def remove_form(z, *, method: str = "plane", degree: int = 2, mask=None,
                pixel_size_mm: float | None = None) -> np.ndarray:
    """Subtract a masked least-squares form (F-operator of ISO 25178-3) from a profile or height map.

    Parameters
    ----------
    z : (N,) or (H, W) array_like
        Heights in mm (NaN = invalid).
    method : {"plane", "polynomial"}
        ``"plane"``: least-squares line/plane (degree 1); ``"polynomial"``: total degree ``degree``.
    degree : int
        Polynomial degree for ``method="polynomial"`` (default 2); ignored for ``"plane"``.
    mask : array_like of bool, optional
        Samples used for the fit; samples outside it are NaN in the result.
    pixel_size_mm : float, optional
        Lateral pitch in mm (validated; the residual does not depend on it).

    Returns
    -------
    ndarray, shape of ``z``
        Residual ``z - form`` in the unit of ``z``, NaN outside the mask / at NaN input; float dtype kept.

    Raises
    ------
    FilterError
        Unknown method (lists the valid ones) or the errors of :func:`fit_polynomial_form`.
    """
    if method not in FORM_METHODS:
        valid = ", ".join(repr(k) for k in FORM_METHODS)
        raise FilterError(f"unknown form-removal method {method!r}; valid methods: {valid}")
    deg = FORM_METHODS[method] if FORM_METHODS[method] is not None else degree
    z = _as_data("z", z, (1, 2))
    form = fit_polynomial_form(z, degree=deg, mask=mask, pixel_size_mm=pixel_size_mm)
    out = z.astype(np.float64) - form
    if mask is not None:
        out[~np.asarray(mask, dtype=bool)] = np.nan
    return out.astype(_out_dtype(z), copy=False)
