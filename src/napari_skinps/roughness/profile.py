"""Profile roughness parameters (ISO 4287) evaluated over ISO 4288 sampling lengths, and the ISO 4288 cut-off table.

Public objects
--------------
profile_parameters    Ra, Rq, Rsk, Rku, Rp, Rv, Rz, Rt, Rdq, Rsm of a roughness profile -> RoughnessResult.
mean_element_width    Rsm of one sampling length (ISO 4287 profile elements with height / spacing discrimination).
PROFILE_PARAMETERS    registry ``name -> unit`` of the parameters :func:`profile_parameters` returns.
iso4288_cutoff        λc (mm) from Ra or Rz of a non-periodic profile (ISO 4288:1996 Tables 1 and 2).
select_cutoff_iso4288 iterate filter -> measure -> table until λc is consistent (ISO 4288 clause 7 procedure).
ISO4288_RA_TABLE      ((Ra_low_mm, Ra_high_mm, cutoff_mm), ...) -- ISO 4288 Table 1.
ISO4288_RZ_TABLE      ((Rz_low_mm, Rz_high_mm, cutoff_mm), ...) -- ISO 4288 Table 2.

Evaluation (ISO 4288 clause 4): the evaluation length is ``n_sampling`` (default 5) sampling lengths
``lr = λc``; the central ``n_sampling * lr`` of the profile is used. Ra, Rq, Rsk, Rku, Rp, Rv, Rz and Rdq are
defined by ISO 4287 over one sampling length and reported as the mean over the sampling lengths; Rt is over the
evaluation length. Heights are taken relative to the mean line: by default (``reference="mean"``) the mean over
the evaluation length is removed (for a Gaussian-filtered roughness profile this is ~0 anyway); pass
``reference="none"`` to use the heights as given. Rdq uses the 7-point (6th-order central) local-slope formula,
a common choice in profile software:
``dz/dx_i = (z[i+3] - 9 z[i+2] + 45 z[i+1] - 45 z[i-1] + 9 z[i-2] - z[i-3]) / (60 dx)``.

Rsm (ISO 4287 §4.3.1, mean width of the profile elements; §3.2.7 element = a peak and the adjacent valley,
§3.1.1 / its note: the default discrimination ignores peaks and valleys lower than 10 % of Rz and parts
shorter than 1 % of the sampling length). Here an element runs from one upward mean-line crossing to the next;
a crossing counts only once the profile has been at least ``0.1 Rz`` below and then ``0.1 Rz`` above the mean
line (a hysteresis band: smaller excursions belong to the element they sit in), crossings are located by linear
interpolation, and an element narrower than ``0.01 lr`` is merged with the next. Rsm is the mean width of the
complete elements in each sampling length, averaged over the sampling lengths that hold one (NaN if none).

References
----------
ISO 4287:1997 Geometrical Product Specifications (GPS) -- Surface texture: Profile method -- Terms,
definitions and surface texture parameters. ISO 4288:1996 -- Rules and procedures for the assessment of surface
texture (Tables 1, 2: cut-off and evaluation lengths). ISO 16610-21:2011 (the Gaussian mean line).
"""

from __future__ import annotations

import numpy as np

from .filters import profile_filter
from .result import RoughnessError, RoughnessResult, positive, valid_data

__all__ = ["ISO4288_RA_TABLE", "ISO4288_RZ_TABLE", "PROFILE_PARAMETERS", "iso4288_cutoff", "mean_element_width",
           "profile_parameters", "select_cutoff_iso4288"]

#: ISO 4288:1996 Table 1 (non-periodic profiles): (Ra lower, Ra upper] in mm -> λc in mm.
ISO4288_RA_TABLE = ((0.006e-3, 0.02e-3, 0.08), (0.02e-3, 0.1e-3, 0.25), (0.1e-3, 2e-3, 0.8),
                    (2e-3, 10e-3, 2.5), (10e-3, 80e-3, 8.0))
#: ISO 4288:1996 Table 2 (non-periodic profiles): (Rz lower, Rz upper] in mm -> λc in mm.
ISO4288_RZ_TABLE = ((0.025e-3, 0.1e-3, 0.08), (0.1e-3, 0.5e-3, 0.25), (0.5e-3, 10e-3, 0.8),
                    (10e-3, 50e-3, 2.5), (50e-3, 200e-3, 8.0))

#: name -> unit of the parameters returned by :func:`profile_parameters` (in this order).
PROFILE_PARAMETERS = {"Ra": "mm", "Rq": "mm", "Rsk": "1", "Rku": "1", "Rp": "mm", "Rv": "mm", "Rz": "mm",
                      "Rt": "mm", "Rdq": "1", "Rsm": "mm"}
#: ISO 4287 default discrimination of profile elements: height (fraction of Rz), spacing (fraction of lr)
RSM_HEIGHT_FRACTION, RSM_SPACING_FRACTION = 0.10, 0.01


def iso4288_cutoff(*, Ra_mm: float | None = None, Rz_mm: float | None = None) -> float:
    """Cut-off wavelength λc for a non-periodic profile from ISO 4288:1996 Table 1 (Ra) or Table 2 (Rz).

    Parameters
    ----------
    Ra_mm, Rz_mm : float
        Exactly one of them: the (estimated) Ra or Rz in mm.

    Returns
    -------
    float
        λc in mm (0.08, 0.25, 0.8, 2.5 or 8); the sampling length ``lr = λc`` and evaluation length ``5 λc``.

    Raises
    ------
    RoughnessError
        Neither or both given, or the value outside the table's range (Ra 0.006-80 µm, Rz 0.025-200 µm).

    Notes
    -----
    ISO 4288 clause 7 estimates Ra/Rz (e.g. visually or with a provisional cut-off), reads λc from the table,
    measures with it and repeats if the result falls in another row. Skin microrelief (Ra ~ 10-40 µm) falls in
    the 2.5 mm / 8 mm rows.
    """
    if (Ra_mm is None) == (Rz_mm is None):
        raise RoughnessError(f"pass exactly one of Ra_mm and Rz_mm, got Ra_mm={Ra_mm!r}, Rz_mm={Rz_mm!r}")
    name, value, table = ("Ra_mm", Ra_mm, ISO4288_RA_TABLE) if Ra_mm is not None else ("Rz_mm", Rz_mm,
                                                                                       ISO4288_RZ_TABLE)
    value = positive(name, value)
    for low, high, lc in table:
        if low < value <= high:
            return lc
    raise RoughnessError(f"{name}={value!r} mm is outside the ISO 4288 table range "
                         f"({table[0][0]!r} mm, {table[-1][1]!r} mm]")


def _slope7(z: np.ndarray, dx: float) -> np.ndarray:
    """7-point local slope along the last axis (ISO 4287); NaN at the 3 samples of each end."""
    d = np.full(z.shape, np.nan)
    d[..., 3:-3] = (z[..., 6:] - 9 * z[..., 5:-1] + 45 * z[..., 4:-2] - 45 * z[..., 2:-4] + 9 * z[..., 1:-5]
                    - z[..., :-6]) / (60.0 * dx)
    return d


def mean_element_width(z_mm, *, pixel_size_mm: float, rz_mm: float | None = None,
                       height_fraction: float = RSM_HEIGHT_FRACTION,
                       spacing_fraction: float = RSM_SPACING_FRACTION) -> float:
    """Rsm of one sampling length: mean width (mm) of its complete profile elements (module docstring).

    Parameters
    ----------
    z_mm : (N,) array_like
        One sampling length of the roughness profile, heights relative to its mean line (mm); NaN = invalid.
    pixel_size_mm : float
        Sampling interval (mm).
    rz_mm : float, optional
        Rz of the sampling length for the height discrimination; default ``max Z - min Z`` of ``z_mm``.
    height_fraction, spacing_fraction : float
        Discrimination: peaks / valleys below ``height_fraction · Rz`` and elements narrower than
        ``spacing_fraction · N · pixel_size_mm`` are not elements of their own (ISO 4287 defaults 10 %, 1 %).

    Returns
    -------
    float
        Rsm in mm; NaN when the sampling length holds no complete element.
    """
    z = np.asarray(z_mm, dtype=np.float64)
    ok = np.isfinite(z)
    if ok.sum() < 3:
        return float("nan")
    idx = np.flatnonzero(ok)
    z = np.interp(np.arange(z.size), idx, z[idx])  # NaN gaps bridged linearly (no crossing invented)
    rz = float(z.max() - z.min()) if rz_mm is None else float(rz_mm)
    band = height_fraction * rz
    state = np.where(z >= band, 1, np.where(z <= -band, -1, 0))
    # hysteresis: carry the last decided state forward; the profile crosses the mean line where it turns
    last = np.maximum.accumulate(np.where(state != 0, np.arange(z.size), -1))
    held = np.where(last >= 0, state[np.maximum(last, 0)], 0)
    turns = np.flatnonzero((held[1:] != held[:-1]) & (held[:-1] != 0)) + 1
    if turns.size < 3:
        return float("nan")
    up = held[turns] == 1
    sign = np.sign(z)
    # the mean-line crossing of each turn: the last sign change (in the turn's direction) before it
    cross = np.flatnonzero(np.diff(np.where(sign == 0, 1, sign)) != 0)
    j = cross[np.searchsorted(cross, turns - 1, side="right") - 1]
    x = list(j + z[j] / (z[j] - z[j + 1]))
    up = list(up)
    min_width = spacing_fraction * z.size
    while len(x) > 1:  # a few crossings per sampling length: drop the narrowest peak / valley until none is
        widths = np.diff(x)
        k = int(np.argmin(widths))
        if widths[k] >= min_width:
            break
        drop = [k, k + 1] if 0 < k < len(x) - 2 else [0 if k == 0 else len(x) - 1]  # ends: the cut-off part
        x = [v for i, v in enumerate(x) if i not in drop]
        up = [v for i, v in enumerate(up) if i not in drop]
    starts = np.array([v for v, u in zip(x, up) if u])
    return float(np.mean(np.diff(starts)) * pixel_size_mm) if starts.size > 1 else float("nan")


def profile_parameters(profile_mm, *, pixel_size_mm: float, sampling_length_mm: float, n_sampling: int = 5,
                       mask=None, reference: str = "mean") -> RoughnessResult:
    """ISO 4287 amplitude parameters and Rdq of a roughness profile, mean over ISO 4288 sampling lengths.

    Parameters
    ----------
    profile_mm : (N,) array_like
        Roughness profile (e.g. :func:`napari_skinps.roughness.filters.profile_filter` high-pass), heights in mm,
        sampled every ``pixel_size_mm``. NaN = invalid sample.
    pixel_size_mm : float
        Sampling interval in mm.
    sampling_length_mm : float
        Sampling length ``lr`` in mm; per ISO 4288 equal to the cut-off λc (see :func:`iso4288_cutoff`).
    n_sampling : int
        Number of sampling lengths in the evaluation length (ISO 4288 default 5). The central
        ``n_sampling * lr`` of the profile is evaluated.
    mask : (N,) array_like of bool, optional
        Valid samples; masked / NaN samples are excluded from every statistic.
    reference : {"mean", "none"}
        ``"mean"`` removes the mean over the evaluation length (the mean line of a filtered profile);
        ``"none"`` uses the heights as given.

    Returns
    -------
    RoughnessResult
        ``Ra, Rq, Rp, Rv, Rz, Rt`` in mm, ``Rsk, Rku`` dimensionless, ``Rdq`` dimensionless (rad ~ slope),
        ``Rsm`` in mm (NaN when no sampling length holds a complete profile element);
        ``settings`` holds the sampling length, n_sampling and samples per sampling length.

    Raises
    ------
    RoughnessError
        Profile shorter than the evaluation length, a sampling length with < 2 valid samples, bad arguments.

    Notes
    -----
    Definitions (ISO 4287 clause 4.2 / 4.3 / 4.4, per sampling length, Z relative to the mean line):
    ``Ra = mean|Z|``, ``Rq = sqrt(mean Z²)``, ``Rsk = mean Z³ / Rq³``, ``Rku = mean Z⁴ / Rq⁴``,
    ``Rp = max Z``, ``Rv = |min Z|``, ``Rz = Rp + Rv``; ``Rt = max Z - min Z`` over the evaluation length;
    ``Rdq = sqrt(mean (dZ/dX)²)``. Rdq's 7-point slope needs 3 valid neighbours on each side.
    """
    dx = positive("pixel_size_mm", pixel_size_mm)
    lr = positive("sampling_length_mm", sampling_length_mm)
    if isinstance(n_sampling, bool) or not isinstance(n_sampling, (int, np.integer)) or n_sampling < 1:
        raise RoughnessError(f"n_sampling must be a positive integer, got {n_sampling!r}")
    if reference not in ("mean", "none"):
        raise RoughnessError(f"reference must be 'mean' or 'none', got {reference!r}")
    z, valid = valid_data("profile_mm", profile_mm, 1, mask)
    m = int(round(lr / dx))
    if m < 7:
        raise RoughnessError(f"sampling_length_mm={lr} is only {m} sample(s) at pixel_size_mm={dx}; need >= 7")
    n_eval = n_sampling * m
    if z.size < n_eval:
        raise RoughnessError(f"profile_mm has {z.size} samples ({z.size * dx:.4g} mm) but the evaluation length "
                             f"is {n_sampling} x {lr} mm = {n_eval} samples; use a shorter cut-off "
                             f"(sampling_length_mm) or fewer n_sampling")
    start = (z.size - n_eval) // 2
    sl = slice(start, start + n_eval)
    z = np.where(valid, z, np.nan)
    slope = _slope7(z, dx)[sl].reshape(n_sampling, m)
    ze = z[sl]
    if reference == "mean":
        if not np.isfinite(ze).any():
            raise RoughnessError("profile_mm has no valid sample in the evaluation length")
        ze = ze - np.nanmean(ze)
    zs = ze.reshape(n_sampling, m)
    nv = np.count_nonzero(np.isfinite(zs), axis=1)
    if (nv < 2).any():
        raise RoughnessError(f"sampling length(s) {np.flatnonzero(nv < 2).tolist()} have < 2 valid samples; "
                             f"check the mask / NaN heights")
    ra = np.nanmean(np.abs(zs), axis=1)
    rq = np.sqrt(np.nanmean(zs ** 2, axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        rsk = np.nanmean(zs ** 3, axis=1) / rq ** 3
        rku = np.nanmean(zs ** 4, axis=1) / rq ** 4
    rp = np.nanmax(zs, axis=1)
    rv = -np.nanmin(zs, axis=1)
    rdq = np.sqrt(np.nanmean(slope ** 2, axis=1)) if np.isfinite(slope).any() else np.full(n_sampling, np.nan)
    rsm = np.array([mean_element_width(zs[k], pixel_size_mm=dx, rz_mm=rp[k] + rv[k]) for k in range(n_sampling)])
    values = {"Ra": ra.mean(), "Rq": rq.mean(), "Rsk": rsk.mean(), "Rku": rku.mean(), "Rp": rp.mean(),
              "Rv": rv.mean(), "Rz": (rp + rv).mean(), "Rt": float(np.nanmax(ze) - np.nanmin(ze)),
              "Rdq": float(np.nanmean(rdq)),
              "Rsm": float(np.nanmean(rsm)) if np.isfinite(rsm).any() else float("nan")}
    return RoughnessResult({k: float(v) for k, v in values.items()}, PROFILE_PARAMETERS,
                           {"pixel_size_mm": dx, "sampling_length_mm": lr, "n_sampling": int(n_sampling),
                            "samples_per_sampling_length": m, "evaluation_start_index": start,
                            "reference": reference, "standard": "ISO 4287:1997, ISO 4288:1996"})


def select_cutoff_iso4288(profile_mm, *, pixel_size_mm: float, parameter: str = "Ra", start_cutoff_mm: float = 0.8,
                          n_sampling: int = 5, mask=None, max_iter: int = 6) -> tuple[float, RoughnessResult]:
    """Choose λc for a non-periodic primary profile by the ISO 4288 procedure (clause 7.2, simplified).

    Starting from ``start_cutoff_mm``, the profile is Gaussian high-pass filtered
    (:func:`napari_skinps.roughness.filters.profile_filter`), ``parameter`` is measured with ``lr = λc`` and λc is read
    from the ISO 4288 table; this repeats until the table returns the cut-off that was used.

    Parameters
    ----------
    profile_mm : (N,) array_like
        Primary profile (form removed) in mm; NaN = invalid.
    pixel_size_mm : float
        Sampling interval in mm.
    parameter : {"Ra", "Rz"}
        Which table drives the choice (Table 1 or Table 2).
    start_cutoff_mm : float
        Provisional cut-off (one of 0.08, 0.25, 0.8, 2.5, 8 mm).
    n_sampling : int
        Sampling lengths per evaluation length; if the profile is too short for ``n_sampling * λc`` the
        largest number that fits (>= 1) is used and recorded in the result's settings.
    mask : (N,) array_like of bool, optional
        Valid samples.
    max_iter : int
        Iteration limit; if the choice oscillates between two rows the larger cut-off is returned.

    Returns
    -------
    cutoff_mm : float
        The consistent λc in mm.
    result : RoughnessResult
        :func:`profile_parameters` of the roughness profile at that cut-off.

    Raises
    ------
    RoughnessError
        Unknown ``parameter``, a profile shorter than one sampling length of the chosen cut-off, a measured value
        outside the table.
    """
    if parameter not in ("Ra", "Rz"):
        raise RoughnessError(f"parameter must be 'Ra' or 'Rz', got {parameter!r}")
    dx = positive("pixel_size_mm", pixel_size_mm)
    lc = positive("start_cutoff_mm", start_cutoff_mm)
    z = np.asarray(profile_mm, dtype=np.float64)
    seen = []
    for _ in range(int(max_iter)):
        n = min(int(n_sampling), int(z.size * dx // lc))
        if n < 1:
            raise RoughnessError(f"profile_mm is {z.size * dx:.4g} mm long, shorter than one sampling length "
                                 f"λc = {lc} mm; a longer profile is needed for ISO 4288")
        rough = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, mask=mask)
        res = profile_parameters(rough, pixel_size_mm=dx, sampling_length_mm=lc, n_sampling=n, mask=mask)
        new = iso4288_cutoff(**{f"{parameter}_mm": res[parameter]})
        if new == lc:
            return lc, res
        if new in seen:  # oscillation between two rows
            lc = max(lc, new)
            break
        seen.append(lc)
        lc = new
    rough = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, mask=mask)
    n = max(1, min(int(n_sampling), int(z.size * dx // lc)))
    return lc, profile_parameters(rough, pixel_size_mm=dx, sampling_length_mm=lc, n_sampling=n, mask=mask)
