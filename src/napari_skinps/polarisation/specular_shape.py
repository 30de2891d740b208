"""Shape from specular reflection with a slant/tilt search space (thesis §5.4–5.7), vectorised.

The algorithm of thesis §5.6:

1. pseudo-normals ``n_ds`` by Lambertian PS from the diffuse+specular images ``I_ds = I_par + I_per`` (slants
   over-estimated by the highlights: the upper bound);
2. pseudo-normals ``n_d`` from the diffuse-only images ``I_d = 2 I_per`` (slants under-estimated by
   interreflection and subsurface blur: the lower bound);
3. per pixel a slant × tilt search space spanning the two (widened by ``margin_deg``);
4. per pixel the light with the maximum specular intensity;
5. the model's specular intensity over the search space: with a distant camera and distant lights it depends on
   the normal only, so it is tabulated once per call over normal space (stereographic coordinates, ``table_size``
   samples per axis) and looked up per pixel;
6. the candidate minimising ``(I_s − I_model)²`` (eq. 5.4).

``lights="max"`` is that algorithm. ``lights="all"`` (default) sums the squared residuals over every light,
which fixes both degrees of freedom of the normal where two or more lights show a highlight; ``refine``
Levenberg–Marquardt iterations on the stereographic coordinates, with the bilinearly interpolated table and its
gradient, then leave the discrete grid. The diffuse-only normal is always one more candidate. ``target=
"diffuse+specular"`` fits ``I_ds`` with albedo·max(0, n·l) + the specular model (the thesis's "diffuse+specular
Ward" variant, §5.7). Pixels without specular evidence (maximum specular at or below ``min_specular``, default
5 % of its 99th percentile) are not fitted and keep the diffuse-only normal. Chunks of pixels run on a thread
pool; 1000 × 1000 px with 4 lights takes about 0.85 s of CPU time, 0.86 s wall on 2 shared cores
(``benchmarks/bench_specular_shape.py``).

Models come from :data:`napari_skinps.reflectance.REFLECTANCE_MODELS` (``"phong"``, ``"blinn_phong"``,
``"ward"``, ``"ward_anisotropic"``, ``"torrance_sparrow"``); their diffuse coefficient (``k_d``, ``rho_d``) is set to 0
for the specular term.

Public objects
--------------
shape_from_specular     normals from specular (+ diffuse) images; SpecularShape record
specular_height         integrate a SpecularShape with :func:`napari_skinps.reconstruction.integration.integrate`
search_space            per-pixel candidate normals between two pseudo-normal maps
SPECULAR_MODELS         model names accepted (from the reflectance registry); LIGHT_MODES
SpecularShape           result record
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..reconstruction.gradients import normals_to_gradients
from ..reconstruction.integration import integrate
from ..reconstruction.photometric_stereo import NormalMap, photometric_stereo
from . import _lookup as _lut
from ..reflectance import REFLECTANCE_MODELS, reflectance_model
from .separation import PolarisationError

__all__ = ["LIGHT_MODES", "SPECULAR_MODELS", "SpecularShape", "search_space", "shape_from_specular", "specular_height"]

#: Registry models with a specular lobe (every model of the reflectance registry that is not diffuse only).
SPECULAR_MODELS = tuple(sorted(name for name, m in REFLECTANCE_MODELS.items() if m.kind != "diffuse"))
#: ``lights=``: the residual over every light, or over the brightest specular light only (thesis step 4).
LIGHT_MODES = ("all", "max")
_TARGETS = ("specular", "diffuse+specular")
_DIFFUSE_FIELDS = ("k_d", "rho_d", "ambient")
# (n_slant, n_tilt, refine) when not given: the fast setting for all lights on the specular images (3 × 3 grid
# plus the diffuse normal, 3 LM steps), else the finer 9 × 9 / 10 that the single-light and diffuse+specular fits
# need (V-groove Ward: 7.6° RMS with the fast setting vs 4.0°; its cost has many local minima along the lobe)
_FAST, _FINE = (3, 3, 3), (9, 9, 10)


@dataclass(frozen=True, eq=False)
class SpecularShape:
    """Result of :func:`shape_from_specular`.

    Parameters
    ----------
    normals : (H, W, 3) float32 ndarray
        Recovered unit normals (camera frame); (0, 0, 1) outside ``mask``.
    mask : (H, W) bool ndarray
        Valid pixels (both pseudo-normal maps valid).
    evidence : (H, W) bool ndarray
        Pixels whose normal came from the specular fit (elsewhere the diffuse-only normal is kept).
    best_light : (H, W) int16 ndarray
        Index of the light with the maximum specular intensity (thesis step 4), −1 outside the mask.
    residual : (H, W) float32 ndarray
        RMS residual ``I − I_model`` at the chosen normal over the lights used (image units), NaN without
        evidence.
    upper, lower : NormalMap
        Lambertian PS of the diffuse+specular and of the diffuse-only images.
    model : str
    scale : float
        Factor applied to the model (1 unless ``fit_scale``).
    """

    normals: np.ndarray
    mask: np.ndarray
    evidence: np.ndarray
    best_light: np.ndarray
    residual: np.ndarray
    upper: NormalMap
    lower: NormalMap
    model: str
    scale: float = 1.0


def search_space(n_upper, n_lower, *, n_slant: int = 7, n_tilt: int = 7, margin_deg: float = 5.0) -> np.ndarray:
    """Candidate normals between two pseudo-normals per pixel (thesis Fig. 5.6).

    Slants run evenly from ``min(θ_u, θ_l) − margin`` to ``max(θ_u, θ_l) + margin`` (clipped to [0°, 85°]); tilts
    evenly over the shorter arc between the two tilts, widened by ``margin / sin θ`` (at most ±180°: near the
    pole the tilt is undetermined).

    Parameters
    ----------
    n_upper, n_lower : (N, 3) array_like
        Unit normals (upper / lower bound of the slant).
    n_slant, n_tilt : int
        Grid size (≥ 1 each).
    margin_deg : float
        Widening of the range (degrees, ≥ 0).

    Returns
    -------
    (N, n_slant · n_tilt, 3) float32 ndarray
        Unit candidate normals.
    """
    if int(n_slant) < 1 or int(n_tilt) < 1:
        raise PolarisationError(f"n_slant and n_tilt must be >= 1, got {n_slant}, {n_tilt}")
    if not (np.isfinite(margin_deg) and margin_deg >= 0):
        raise PolarisationError(f"margin_deg must be finite and >= 0, got {margin_deg}")
    nu = np.asarray(n_upper, np.float64).reshape(-1, 3)
    nl = np.asarray(n_lower, np.float64).reshape(-1, 3)
    s0, s1, tc, half = _lut.ranges(nu, nl, np.deg2rad(margin_deg))
    slant = s0[:, None, None] + (s1 - s0)[:, None, None] * _lut.unit_grid(n_slant, 0)[None, :, None]
    tilt = tc[:, None, None] + half[:, None, None] * _lut.unit_grid(n_tilt, -1)[None, None, :]
    slant, tilt = np.broadcast_arrays(slant, tilt)
    cand = np.stack([np.sin(slant) * np.cos(tilt), np.sin(slant) * np.sin(tilt), np.cos(slant)], axis=-1)
    return cand.reshape(len(nu), -1, 3).astype(np.float32)


def _specular_params(model: str, params):
    if model not in REFLECTANCE_MODELS:
        raise PolarisationError(f"unknown reflectance model {model!r}; valid: {list(SPECULAR_MODELS)}")
    if model not in SPECULAR_MODELS:
        raise PolarisationError(f"model {model!r} has no specular lobe; valid: {list(SPECULAR_MODELS)}")
    rm = reflectance_model(model)
    p = rm.params_type() if params is None else params
    if not isinstance(p, rm.params_type):
        raise PolarisationError(f"model {model!r} takes {rm.params_type.__name__} params, got {type(p).__name__}")
    zero = {f.name: 0.0 for f in dataclasses.fields(p) if f.name in _DIFFUSE_FIELDS}
    return rm, dataclasses.replace(p, **zero)


def shape_from_specular(specular, diffuse, light_dirs, *, model: str = "torrance_sparrow", params=None,
                        mask=None, lights: str = "all", target: str = "specular", n_slant: int | None = None,
                        n_tilt: int | None = None, margin_deg: float = 5.0, refine: int | None = None,
                        prior: float = 0.05, light_gain=None, fit_scale: bool = False,
                        min_specular: float | None = None, bounded: bool = False, table_size: int = 512,
                        chunk_size: int = 1 << 19) -> SpecularShape:
    """Normals from separated specular and diffuse images (thesis §5.6 algorithm, vectorised).

    Parameters
    ----------
    specular : (K, H, W) array_like, float
        Specular images ``S = I_par − I_per`` (linear, in the units the model predicts: for the registry models,
        radiance relative to a white Lambertian surface facing the light).
    diffuse : (K, H, W) array_like, float
        Diffuse images ``D = 2 I_per``, same units.
    light_dirs : (K, 3) array_like
        Toward the lights, camera frame.
    model : str
        One of :data:`SPECULAR_MODELS`.
    params : dataclass, optional
        The model's parameters (its ``params_type``); default the registry defaults. Diffuse coefficients are
        set to 0.
    mask : (H, W) bool array_like, optional
    lights : {"all", "max"}
        Residual over every light, or only over the light of maximum specular intensity (thesis step 4).
    target : {"specular", "diffuse+specular"}
        Fit ``S`` with the specular model (eq. 5.4), or ``S + D`` with albedo·max(0, n·l) + the specular model
        (albedo from the PS of ``D``).
    n_slant, n_tilt : int, optional
        Search-space grid (as :func:`search_space`, slants evenly in tan(θ/2)); the diffuse-only normal is always
        added as one more candidate. Default 3 × 3 with ``lights="all", target="specular"``, else 9 × 9.
    margin_deg : float
        Search-space widening (degrees).
    refine : int, optional
        Levenberg–Marquardt iterations after the grid search (0: the grid optimum, as the thesis). Default 3
        with ``lights="all", target="specular"``, else 10.
    prior : float
        Weight of a weak pull toward the diffuse-only normal, relative to the pixel's maximum specular
        intensity (≥ 0). It decides the direction a single highlight leaves undetermined (an isotropic lobe
        fixes only the angle to the half vector). 0 disables it.
    light_gain : (K,) array_like, optional
        Factor on the specular model per light (default 1). With polarisers the separated specular is the
        unpolarised model times ``f_par − f_cr`` of
        :func:`napari_skinps.synthetic.rendering_polarised.specular_polarisation` (Fresnel s/p split); pass that here.
    fit_scale : bool
        Multiply the specular model by a global scale estimated jointly with the normals, for images in camera
        units or parameters from another rig; reported in :attr:`SpecularShape.scale`. Each candidate scale on
        a log grid (0.25–4 × a start value in steps of 2^(1/4), then steps of 2^(1/32) around the best, then the
        vertex of a parabola in log scale) is scored by the total squared residual of the per-pixel normal fit
        *at that scale*, on an even stride of at most 10 000 evidence pixels; then one full fit at the chosen
        scale. Reasoning: the scale is one unknown shared by all pixels, so minimising the joint residual over
        (scale, normals) is the least-squares estimate; with two or more highlights per pixel a wrong scale
        leaves a residual no normal can remove. The start value (least squares at the diffuse-only normals) only
        centres the grid: the earlier alternation of a least-squares scale with the normals started from those
        too-flat normals and stopped short on concave surfaces (60° V-groove: 0.92 of the true scale, 4.5° RMS
        plane-angle error; now 0.997, 1.57°, as with the true scale). About 2.7 × the cost of a fit with a
        known scale at 1000² (1.6 s vs 0.61 s, synthetic skin, ``benchmarks/bench_specular_shape.py``; the
        alternation took 3.7 s).
    min_specular : float, optional
        Specular evidence threshold on the per-pixel maximum of ``specular``; default 5 % of its 99th
        percentile inside the mask. Pixels at or below it are not fitted and keep the diffuse-only normal.
    bounded : bool
        Keep the refinement's slant inside the search space's slant range (default: only the grid is; the
        refinement may leave it, which keeps more fine relief on noisy skin: high-pass amplitude 0.89 vs 0.72
        of the truth, with a higher mean angular error, 3.8° vs 3.2°, at 256² — scripts/evaluate_polarisation.py
        setting).
    table_size : int
        Samples per axis of the model's look-up table over normal space (≥ 64; 512: 0.4° spacing; the
        interpolation error of a sharp lobe scales with the spacing squared).
    chunk_size : int
        Model look-ups (lights × pixels × candidates) per chunk (bounds memory; chunks run on a thread pool).

    Returns
    -------
    SpecularShape

    Raises
    ------
    PolarisationError
        Unknown model / lights / target (the message lists the valid names), shape mismatch, NaN/inf.

    Notes
    -----
    Which options: ``lights="all"`` whenever several lights show highlights (skin, 4-light rigs);
    ``lights="max", refine=0`` reproduces the thesis. Measured (``scripts/evaluate_polarisation.py``,
    ``docs/polarisation-evidence.md``): 60° V-groove with interreflection, RMS plane-angle error 1.58° (specular
    only, Torrance–Sparrow; thesis 2.89°), 3.95° (diffuse+specular Ward; thesis 4.28°), 8.4° in the thesis mode,
    Lambertian PS 10.6°; Phong sphere mean error 0.07° vs 2.05° for Lambertian PS of ``I_ds``. 1000 × 1000 px
    with 4 lights: about 0.85 s of CPU time (both threads together; ``benchmarks/bench_specular_shape.py``); the
    earlier per-pixel evaluation of the exact model took about 40 µs per pixel (57 s at 1000²).

    References
    ----------
    .. [1] A. Sohaib, thesis §5.4–5.7 (search space, eq. 5.4), eq. 5.5–5.12 (Ward, Torrance–Sparrow).
    .. [2] K. Levenberg (1944), D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear
       parameters", J. SIAM 11(2), 431–441 (1963) (the refinement; a per-pixel 2×2 solve, vectorised by hand
       because ``scipy.optimize.least_squares`` solves one problem at a time).
    """
    if lights not in LIGHT_MODES:
        raise PolarisationError(f"unknown lights mode {lights!r}; valid: {list(LIGHT_MODES)}")
    if target not in _TARGETS:
        raise PolarisationError(f"unknown target {target!r}; valid: {list(_TARGETS)}")
    rm, sparams = _specular_params(model, params)
    if not (np.isfinite(prior) and prior >= 0):
        raise PolarisationError(f"prior must be finite and >= 0, got {prior}")
    if int(table_size) < 64:
        raise PolarisationError(f"table_size must be >= 64, got {table_size}")
    defaults = _FAST if (lights, target) == ("all", "specular") else _FINE
    n_slant, n_tilt, refine = (d if x is None else int(x) for x, d in zip((n_slant, n_tilt, refine), defaults))
    if n_slant < 1 or n_tilt < 1 or refine < 0:
        raise PolarisationError(f"n_slant, n_tilt must be >= 1 and refine >= 0, got {n_slant}, {n_tilt}, {refine}")
    S = np.asarray(specular, np.float32)
    D = np.asarray(diffuse, np.float32)
    if S.ndim != 3 or S.shape != D.shape:
        raise PolarisationError(f"specular {S.shape} and diffuse {D.shape} must be the same (K, H, W) shape")
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(D))):
        raise PolarisationError("specular/diffuse images contain NaN or inf")
    K, H, W = S.shape
    L = np.asarray(light_dirs, np.float64)
    if L.shape != (K, 3):
        raise PolarisationError(f"light_dirs must be ({K}, 3) for {K} images, got {L.shape}")
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    gain = np.ones(K) if light_gain is None else np.asarray(light_gain, np.float64).reshape(-1)
    if gain.shape != (K,) or not np.all(np.isfinite(gain)) or np.any(gain < 0):
        raise PolarisationError(f"light_gain must be {K} finite values >= 0, got {np.shape(light_gain)}")
    upper = photometric_stereo(S + D, L, mask=mask, dark_fraction=0.05)
    lower = photometric_stereo(D, L, mask=mask, dark_fraction=0.05)
    valid = upper.mask & lower.mask
    smax = S.max(axis=0)
    if min_specular is None:
        min_specular = 0.05 * float(np.percentile(smax[valid], 99)) if valid.any() else 0.0
    evidence = valid & (smax > min_specular)
    normals = lower.normals.astype(np.float32)            # a copy; pixels with evidence are overwritten
    normals[~valid] = (0, 0, 1)
    best_light = _lut.argmax_light(S)
    best_light[~valid] = -1
    residual = np.full((H, W), np.nan, np.float32)
    scale = 1.0
    idx = np.flatnonzero(evidence)
    if idx.size:
        px = _lut.Pixels(S.reshape(K, -1), D.reshape(K, -1), upper.normals.reshape(-1, 3),
                         lower.normals.reshape(-1, 3),
                         lower.albedo.reshape(-1).astype(np.float32) if target == "diffuse+specular" else None,
                         (2 * float(prior) * smax.reshape(-1)) ** 2,   # prior on (u, v) ≈ (p, q) / 2 near the pole
                         idx, lights)
        margin = float(np.deg2rad(margin_deg))
        opts = (n_slant, n_tilt, margin, refine, bool(bounded))
        chunk = max(1, int(chunk_size) // (K * (n_slant * n_tilt + 1)))
        # the table spans the steepest pseudo-normal + margin + 10° of headroom for the refinement
        nz = min(float(px.upper[idx, 2].min()), float(px.lower[idx, 2].min()))
        max_slant = math.acos(min(1.0, max(-1.0, nz))) + margin + _lut.HEADROOM
        table = _lut.Table(rm, sparams, L, gain, lambert=target == "diffuse+specular", size=table_size,
                           max_slant=max_slant)
        flat_n, flat_r = normals.reshape(-1, 3), residual.reshape(-1)
        if fit_scale:  # start: least squares at the diffuse-only normals (biased low; only centres the search)
            start = _lut.model_scale(table.scaled(1.0), flat_n[idx], px.S[:, idx])
            scale = _lut.search_scale(table, px, opts, chunk, start)
        _lut.solve(table.scaled(scale), px, opts, chunk, flat_n, flat_r)
    return SpecularShape(normals=normals, mask=valid, evidence=evidence, best_light=best_light,
                         residual=residual, upper=upper, lower=lower, model=model, scale=scale)


def specular_height(result: SpecularShape, *, pixel_size_mm: float | None = None, method: str = "dct",
                    max_slope: float = 10.0) -> np.ndarray:
    """Height of a :class:`SpecularShape` by :func:`napari_skinps.reconstruction.integration.integrate`.

    Returns
    -------
    (H, W) float32 ndarray
        mm with ``pixel_size_mm``, else pixels; NaN outside the mask, zero mean.
    """
    p, q = normals_to_gradients(result.normals, mask=result.mask, max_slope=max_slope)
    return integrate(p, q, method=method, mask=result.mask, pixel_size_mm=pixel_size_mm)


