"""Height profiles along polylines drawn on a height map, and their ISO 4287 roughness parameters (Qt-free).

Public objects
--------------
HeightProfile       frozen record: distance along the line (mm), height per channel (mm), sample points (px).
sample_profile      sample one or more (H, W) height maps along a polyline given in (row, col) pixels, step in mm.
profile_roughness   form removal + ISO 16610-21 Gaussian high-pass + ISO 4287 parameters, cut-off per ISO 4288.
profile_components  primary (form removed), waviness (Gaussian mean line) and roughness profiles at λc.
ISO_CUTOFFS_MM      the ISO 4288 cut-off series (0.08, 0.25, 0.8, 2.5, 8 mm).
ProfileError        raised for invalid inputs (a ``ValueError``).

Sampling: the polyline is resampled at a constant step ``spacing_mm`` (default one pixel) along its arc length, the
rest shorter than one step at the far end is dropped (the roughness parameters need a uniform sampling
interval); heights are read with :func:`scipy.ndimage.map_coordinates` (bilinear by default). A sample is NaN
when any grid pixel its interpolation touches is NaN or lies outside the map, so no invented values enter the
profile.

Cut-off choice (:func:`profile_roughness`, ``cutoff_mm=None``): (1) the ISO 4288 clause 7 procedure
(:func:`~napari_skinps.roughness.profile.select_cutoff_iso4288`, table of Ra), started from the smallest ISO
cut-off that has at least 7 samples per sampling length; (2) when that is impossible -- the line is shorter than
the cut-off the table asks for, or the cut-off it asks for is finer than 7 pixels -- the largest ISO cut-off
that fits at least one sampling length of 7 or more samples into the line. The rule used is recorded in the
result's ``settings["cutoff_rule"]``. The number of sampling lengths is ``n_sampling`` (ISO 4288: 5) or as
many as fit, leaving λc/2 at both ends for the filter's run-in (see :func:`profile_roughness`). Skin
microrelief (Ra 10-40 µm) falls in the 8 mm row of ISO 4288 Table 1 (2.5 mm for Ra 2-10 µm): a line needs
16 mm for one 8 mm sampling length with its run-in, 48 mm for the standard five.

References
----------
ISO 4287:1997 (parameters), ISO 4288:1996 (cut-off table, evaluation length), ISO 16610-21:2011 (Gaussian
profile filter); see :mod:`napari_skinps.roughness.profile` and :mod:`napari_skinps.roughness.filters`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np
from scipy import ndimage

from ..errors import SkinpsError
from .filters import profile_filter, remove_form
from .result import RoughnessError, RoughnessResult
from .profile import profile_parameters, select_cutoff_iso4288

__all__ = ["ISO_CUTOFFS_MM", "HeightProfile", "ProfileError", "profile_components", "profile_roughness",
           "sample_profile"]

#: ISO 4288:1996 cut-off series λc in mm.
ISO_CUTOFFS_MM = (0.08, 0.25, 0.8, 2.5, 8.0)
#: fewest samples per sampling length accepted by :func:`~napari_skinps.roughness.profile.profile_parameters`.
MIN_SAMPLES_PER_CUTOFF = 7


class ProfileError(SkinpsError, ValueError):
    """Invalid input to a height profile; the message names the argument and the problem."""


@dataclass(frozen=True)
class HeightProfile:
    """Heights sampled along a polyline.

    Attributes
    ----------
    distance_mm : (N,) float64 ndarray
        Arc length from the first vertex, ``arange(N) * spacing_mm``.
    heights_mm : Mapping[str, (N,) float64 ndarray]
        Channel name -> height at the samples in the unit of the map (mm); NaN where the map is unknown.
    points_px : (N, 2) float64 ndarray
        Sample positions ``(row, col)`` in pixels of the height map.
    pixel_size_mm : float
        Pixel side of the map in mm.
    spacing_mm : float
        Sampling interval along the line in mm.
    """

    distance_mm: np.ndarray
    heights_mm: Mapping[str, np.ndarray]
    points_px: np.ndarray
    pixel_size_mm: float
    spacing_mm: float
    settings: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "heights_mm", MappingProxyType(dict(self.heights_mm)))
        object.__setattr__(self, "settings", MappingProxyType(dict(self.settings)))

    @property
    def length_mm(self) -> float:
        """Length covered by the samples, ``(N - 1) * spacing_mm``."""
        return float(self.distance_mm[-1]) if self.distance_mm.size else 0.0


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise ProfileError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _maps(height_mm) -> dict[str, np.ndarray]:
    maps = dict(height_mm) if isinstance(height_mm, Mapping) else {"height": height_mm}
    if not maps:
        raise ProfileError("height_mm is an empty mapping; pass an (H, W) array or {channel: (H, W) array}")
    shape = None
    out = {}
    for name, z in maps.items():
        z = np.asarray(z)
        if z.ndim != 2 or z.size == 0 or not (np.issubdtype(z.dtype, np.floating)
                                              or np.issubdtype(z.dtype, np.integer)):
            raise ProfileError(f"height_mm[{name!r}] must be a non-empty real (H, W) array, "
                               f"got shape {z.shape} dtype {z.dtype}")
        if shape is not None and z.shape != shape:
            raise ProfileError(f"height_mm[{name!r}] has shape {z.shape}, the other maps {shape}; "
                               f"all channels must share one pixel grid")
        shape = z.shape
        out[str(name)] = z
    return out


def _resample_polyline(vertices: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` px along the arc length of ``vertices`` (K, 2), first vertex included."""
    seg = np.diff(vertices, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    n = int(np.floor(cum[-1] / spacing + 1e-9)) + 1
    s = np.arange(n) * spacing
    # np.interp per coordinate over the cumulative length: a piecewise-linear walk along the polyline
    keep = np.concatenate([[True], seg_len > 0])  # repeated vertices would make cum non-increasing
    return np.column_stack([np.interp(s, cum[keep], vertices[keep, 0]),
                            np.interp(s, cum[keep], vertices[keep, 1])])


def sample_profile(height_mm, vertices_px, *, pixel_size_mm: float, spacing_mm: float | None = None,
                   order: int = 1) -> HeightProfile:
    """Sample height maps along a polyline.

    Parameters
    ----------
    height_mm : (H, W) array_like or Mapping[str, (H, W) array_like]
        Height map(s) in mm, NaN where unknown; a mapping holds one map per channel (same shape).
    vertices_px : (K, 2) array_like, K >= 2
        Polyline vertices ``(row, col)`` in pixel (data) coordinates of the map, not in mm: pixel ``(i, j)``'s
        centre is at ``(i, j)``, as in the data of a napari Shapes layer that has the map's ``scale`` and
        ``translate`` (map other layers with ``_widgets._coords.to_pixels``; from mm divide by
        ``pixel_size_mm``). A napari ``line`` shape is K = 2, a ``path`` K >= 2.
    pixel_size_mm : float
        Pixel side in mm.
    spacing_mm : float, optional
        Sampling step along the line in mm (default: one pixel, ``pixel_size_mm``).
    order : int
        Interpolation order of :func:`scipy.ndimage.map_coordinates`: 0 nearest, 1 bilinear (default).
        Higher spline orders are refused: their prefilter would spread NaN over the whole map.

    Returns
    -------
    HeightProfile
        ``distance_mm`` from the first vertex, heights per channel (one key ``"height"`` for a single array),
        the sample points; NaN samples where the interpolation touches an unknown or outside pixel.

    Raises
    ------
    ProfileError
        Bad map shapes, fewer than 2 vertices, non-finite vertices, a line shorter than one step, bad options.
    """
    px = _positive("pixel_size_mm", pixel_size_mm)
    step_mm = px if spacing_mm is None else _positive("spacing_mm", spacing_mm)
    step = step_mm / px  # in pixels
    if order not in (0, 1):
        raise ProfileError(f"order must be 0 (nearest) or 1 (bilinear), got {order!r}")
    maps = _maps(height_mm)
    v = np.asarray(vertices_px, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
        raise ProfileError(f"vertices_px must be (K, 2) (row, col) with K >= 2, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ProfileError("vertices_px contains NaN or inf")
    pts = _resample_polyline(v, step)
    if len(pts) < 2:
        length = np.hypot(*np.diff(v, axis=0).T).sum()
        raise ProfileError(f"the line is {length * px:.3g} mm ({length:.3g} px) long, shorter than "
                           f"spacing_mm={step_mm:g} mm; draw a longer line")
    shape = next(iter(maps.values())).shape
    # only the pixels around the line are read: crop to its bounding box (+1 px for the interpolation), so the
    # cost grows with the line, not with the map
    lo = np.maximum(np.floor(pts.min(axis=0)).astype(int) - 1, 0)
    hi = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + 2, shape)
    coords = (pts - lo).T
    heights = {}
    for name, z in maps.items():
        if (hi <= lo).any():  # the line lies entirely outside the map
            heights[name] = np.full(len(pts), np.nan)
            continue
        z = z[lo[0]:hi[0], lo[1]:hi[1]].astype(np.float64)
        valid = np.isfinite(z)
        # a sample is valid only if every grid pixel the interpolation reads is: the valid-indicator sampled
        # with the same kernel (cval 0 outside) must be 1
        known = ndimage.map_coordinates(valid.astype(np.float64), coords, order=order, mode="constant", cval=0.0)
        h = ndimage.map_coordinates(np.where(valid, z, 0.0), coords, order=order, mode="constant", cval=0.0)
        h[known < 1.0 - 1e-9] = np.nan
        heights[name] = h
    inside = (pts >= 0).all(axis=1) & (pts[:, 0] <= shape[0] - 1) & (pts[:, 1] <= shape[1] - 1)
    return HeightProfile(np.arange(len(pts)) * step_mm, heights, pts, px, step_mm,
                         {"order": int(order), "vertices_px": v.tolist(), "inside_fraction": float(inside.mean())})


def _fitting_cutoffs(n: int, dx: float) -> list[float]:
    """ISO cut-offs with >= 7 samples per sampling length and at least one sampling length in n samples."""
    return [lc for lc in ISO_CUTOFFS_MM
            if int(round(lc / dx)) >= MIN_SAMPLES_PER_CUTOFF and int(round(lc / dx)) <= n]


def profile_roughness(profile_mm, *, spacing_mm: float, cutoff_mm: float | None = None, n_sampling: int = 5,
                      form: str = "plane") -> RoughnessResult:
    """ISO 4287 roughness parameters of one height profile, with the cut-off chosen as the module says.

    Parameters
    ----------
    profile_mm : (N,) array_like
        Heights in mm every ``spacing_mm`` (e.g. ``HeightProfile.heights_mm[ch]``); NaN = unknown sample.
    spacing_mm : float
        Sampling interval in mm.
    cutoff_mm : float, optional
        λc in mm (= sampling length). ``None`` (default): chosen per ISO 4288, see the module docstring.
    n_sampling : int
        Sampling lengths per evaluation length (ISO 4288: 5); fewer are used when the line is too short.
    form : {"plane", "none"}
        ``"plane"`` removes the least-squares line first (the ISO 4287 primary profile), ``"none"`` keeps it.

    Returns
    -------
    RoughnessResult
        :func:`~napari_skinps.roughness.profile.profile_parameters` of the Gaussian high-pass (ISO 16610-21)
        profile; ``settings`` adds ``cutoff_mm``, ``cutoff_rule``, ``form`` and ``n_valid``.

    Raises
    ------
    ProfileError
        Too few valid samples, no ISO cut-off fitting the line, a given cut-off longer than the line, bad
        options.
    """
    dx = _positive("spacing_mm", spacing_mm)
    if form not in ("plane", "none"):
        raise ProfileError(f"form must be 'plane' or 'none', got {form!r}")
    if isinstance(n_sampling, bool) or not isinstance(n_sampling, (int, np.integer)) or n_sampling < 1:
        raise ProfileError(f"n_sampling must be a positive integer, got {n_sampling!r}")
    z = np.asarray(profile_mm, dtype=np.float64)
    if z.ndim != 1:
        raise ProfileError(f"profile_mm must be 1-D, got shape {z.shape}")
    n_valid = int(np.isfinite(z).sum())
    if n_valid < 2 * MIN_SAMPLES_PER_CUTOFF:
        raise ProfileError(f"profile_mm has {n_valid} valid sample(s); need at least {2 * MIN_SAMPLES_PER_CUTOFF} "
                           f"(draw the line over the height map, away from NaN pixels)")
    if form == "plane":
        z = remove_form(z, method="plane")
    try:
        if cutoff_mm is not None:
            lc = _positive("cutoff_mm", cutoff_mm)
            if z.size * dx < lc - 1e-9:
                raise ProfileError(f"cutoff_mm={lc} is longer than the profile ({z.size * dx:.4g} mm); "
                                   f"use a shorter cut-off or a longer line")
            rule = "given"
            res = _parameters_at(z, dx, lc, int(n_sampling))
        else:
            lc, res, rule = _auto_cutoff(z, dx, int(n_sampling))
    except RoughnessError as exc:
        raise ProfileError(str(exc)) from exc
    settings = {**res.settings, "cutoff_mm": lc, "cutoff_rule": rule, "form": form, "n_valid": n_valid,
                "filter": "ISO 16610-21 Gaussian high-pass"}
    return RoughnessResult(res.values, res.units, settings)


def _auto_cutoff(z: np.ndarray, dx: float, n_sampling: int) -> tuple[float, RoughnessResult, str]:
    fitting = _fitting_cutoffs(z.size, dx)
    if not fitting:
        raise ProfileError(f"the profile ({z.size} samples x {dx:.4g} mm) fits no ISO 4288 cut-off "
                           f"{ISO_CUTOFFS_MM} with >= {MIN_SAMPLES_PER_CUTOFF} samples per sampling length; "
                           f"draw a longer line or pass cutoff_mm")
    try:
        start = max(fitting[0], 0.8)
        start = start if start in fitting else fitting[0]
        lc, _ = select_cutoff_iso4288(z, pixel_size_mm=dx, parameter="Ra", start_cutoff_mm=start,
                                      n_sampling=n_sampling)
        # evaluated like a given cut-off, with the λc/2 run-in at both ends when the line has room for it
        return lc, _parameters_at(z, dx, lc, n_sampling), "ISO 4288 table (Ra)"
    except RoughnessError:  # the table asks for a cut-off the line or the pixel size cannot hold
        lc = fitting[-1]
        return lc, _parameters_at(z, dx, lc, n_sampling), "largest ISO 4288 cut-off fitting the line"


def _parameters_at(z: np.ndarray, dx: float, lc: float, n_sampling: int) -> RoughnessResult:
    """High-pass at ``lc`` and the parameters over the central sampling lengths.

    ISO 4288 keeps a run-up and an over-travel of λc/2 at the ends of the traversing length, where the Gaussian
    mean line is biased (see :mod:`napari_skinps.roughness.filters`): at most ``floor(L / λc) - 1`` sampling lengths are
    evaluated, and one when the line is shorter than 2 λc.
    """
    n = min(n_sampling, max(1, int(z.size * dx / lc + 1e-9) - 1))
    return profile_parameters(profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx), pixel_size_mm=dx,
                              sampling_length_mm=lc, n_sampling=n)


def profile_components(profile_mm, *, spacing_mm: float, cutoff_mm: float, form: str = "plane"
                       ) -> dict[str, np.ndarray]:
    """Split a height profile into its primary, waviness and roughness profiles (ISO 4287 / ISO 16610-21).

    Parameters
    ----------
    profile_mm : (N,) array_like
        Heights in mm every ``spacing_mm``; NaN = unknown sample.
    spacing_mm : float
        Sampling interval in mm.
    cutoff_mm : float
        λc in mm (e.g. ``profile_roughness(...).settings["cutoff_mm"]``).
    form : {"plane", "none"}
        Least-squares line removed to form the primary profile, or not.

    Returns
    -------
    dict of (N,) float64 ndarray
        ``"primary"`` (form removed), ``"waviness"`` (its Gaussian low-pass at λc, the mean line) and
        ``"roughness"`` (``primary - waviness``, what :func:`profile_roughness` evaluates), in mm; NaN where the
        input is NaN.
    """
    dx = _positive("spacing_mm", spacing_mm)
    lc = _positive("cutoff_mm", cutoff_mm)
    if form not in ("plane", "none"):
        raise ProfileError(f"form must be 'plane' or 'none', got {form!r}")
    z = np.asarray(profile_mm, dtype=np.float64)
    if z.ndim != 1 or np.isfinite(z).sum() < 2:
        raise ProfileError(f"profile_mm must be 1-D with >= 2 valid samples, got shape {z.shape}")
    primary = remove_form(z, method="plane") if form == "plane" else z
    waviness = profile_filter(primary, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    return {"primary": primary, "waviness": waviness, "roughness": primary - waviness}
