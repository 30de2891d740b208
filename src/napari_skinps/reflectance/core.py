"""Reflectance models used by the renderer (and, later, by model-based photometric stereo).

Every model is vectorised over pixels and lights: ``normals`` is any ``(..., 3)`` array of unit normals,
``light_dirs`` is ``(K, 3)`` (or a single ``(3,)`` vector) pointing from the surface toward each distant
light and ``view_dir`` is a single ``(3,)`` vector toward the (orthographic, distant) camera. Results are
``(K, ...)`` (or ``(...)`` for a single light). The frame is the project's camera frame (x right, y up,
z toward the camera), so the default view direction is ``(0, 0, 1)``.

What the models return
----------------------
The image-forming quantity :math:`\\pi f_r(\\mathbf{l}, \\mathbf{v}) \\max(0, \\mathbf{n}\\cdot\\mathbf{l})`:
the reflected radiance relative to that of a white Lambertian surface turned toward the light (the
*radiance factor* of the BRDF times the incidence cosine). For the Lambert model it is
:math:`\\rho \\max(0, \\mathbf{n}\\cdot\\mathbf{l})` (thesis eq. 3.10 times :math:`\\pi / E`), so diffuse and
specular terms add directly. ``*_brdf`` functions return :math:`f_r` itself in sr⁻¹ (reciprocal in
:math:`\\mathbf{l} \\leftrightarrow \\mathbf{v}`).

Public objects
--------------
lambert, torrance_sparrow, torrance_sparrow_brdf           models
beckmann_distribution, fresnel_dielectric, fresnel_schlick,
fresnel_normal_incidence, geometric_attenuation             Torrance–Sparrow terms (thesis eqs. 3.19–3.25)
LambertParams, TorranceSparrowParams                        frozen parameter records
ReflectanceModel, REFLECTANCE_MODELS, reflectance_model     registry; also holds Phong, Blinn–Phong, Oren–Nayar
                                                            and Ward from :mod:`.reflectance_models`
SKIN_REFRACTIVE_INDEX                                       1.38

References
----------
.. [TS67] K. E. Torrance, E. M. Sparrow, "Theory for off-specular reflection from roughened surfaces",
   J. Opt. Soc. Am. 57(9), 1105–1114 (1967).
.. [CT82] R. L. Cook, K. E. Torrance, "A reflectance model for computer graphics", ACM TOG 1(1), 7–24 (1982)
   (the exact unpolarised Fresnel form of thesis eq. 3.21 and the masking term eq. 3.23).
.. [Sch94] C. Schlick, "An inexpensive BRDF model for physically-based rendering", Computer Graphics Forum
   13(3), 233–246 (1994).
.. [Wey06] T. Weyrich et al., "Analysis of human faces using a measurement-based skin reflectance model",
   ACM TOG 25(3), 1013–1024 (2006), doi:10.1145/1141911.1141987 (Torrance–Sparrow with Beckmann D for skin,
   the form of thesis eq. 3.19; refractive index 1.38 for skin after Tuchin).
.. [Tuc07] V. V. Tuchin, *Tissue Optics: Light Scattering Methods and Instruments for Medical Diagnosis*,
   2nd ed., SPIE Press (2007) (refractive indices of skin layers ≈ 1.34–1.55; 1.38 is a common bulk value).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "REFLECTANCE_MODELS",
    "SKIN_REFRACTIVE_INDEX",
    "VIEW_DIR",
    "LambertParams",
    "ReflectanceModel",
    "TorranceSparrowParams",
    "beckmann_distribution",
    "fresnel_dielectric",
    "fresnel_normal_incidence",
    "fresnel_schlick",
    "geometric_attenuation",
    "lambert",
    "reflectance_model",
    "torrance_sparrow",
    "torrance_sparrow_brdf",
]

#: Bulk refractive index of skin used for the Fresnel term ([Wey06]_ after [Tuc07]_).
SKIN_REFRACTIVE_INDEX = 1.38
#: Direction toward the orthographic camera (camera frame).
VIEW_DIR = (0.0, 0.0, 1.0)

_EPS = 1e-12


# ---------------------------------------------------------------------------------------------- helpers
def _float_dtype(*arrays) -> np.dtype:
    """float32 if every array is float32 (keeps large renders light), else float64."""
    return np.float32 if all(np.asarray(a).dtype == np.float32 for a in arrays) else np.float64


def _unit_rows(v, name: str) -> tuple[np.ndarray, bool]:
    """``(K, 3)`` float64 unit vectors and whether the input was a single ``(3,)`` vector."""
    a = np.asarray(v, dtype=np.float64)
    single = a.ndim == 1
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be (3,) or (K, 3), got shape {np.shape(v)}")
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    if np.any(norm < _EPS) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, non-zero vectors")
    return a / norm, single


def _dots(normals: np.ndarray, dirs: np.ndarray, dtype) -> np.ndarray:
    """``(K, ...)`` dot products of ``(..., 3)`` normals with ``(K, 3)`` directions."""
    n = np.asarray(normals)
    if n.shape[-1] != 3:
        raise ValueError(f"normals must be (..., 3), got shape {n.shape}")
    return np.tensordot(dirs.astype(dtype), n.astype(dtype, copy=False), axes=([1], [n.ndim - 1]))


def _expand(per_light: np.ndarray, ndim: int) -> np.ndarray:
    """Reshape a ``(K,)`` per-light value to broadcast against ``(K, ...)`` with ``ndim`` trailing axes."""
    return per_light.reshape(per_light.shape + (1,) * ndim)


# ------------------------------------------------------------------------------------- model terms
def lambert(normals, light_dirs, view_dir=None, *, albedo=1.0) -> np.ndarray:
    """Lambertian shading :math:`\\rho \\max(0, \\mathbf{n}\\cdot\\mathbf{l})` (thesis eq. 3.10, times π/E).

    Parameters
    ----------
    normals : (..., 3) array_like
        Unit surface normals, camera frame.
    light_dirs : (K, 3) or (3,) array_like
        Directions toward the distant lights (normalised here).
    view_dir : ignored
        Present so every registered model has the same signature.
    albedo : float or array_like broadcastable to ``normals.shape[:-1]``
        Diffuse albedo ρ (dimensionless, 0–1).

    Returns
    -------
    (K, ...) or (...) ndarray
        Radiance relative to a white Lambertian surface facing the light (dimensionless).
    """
    dtype = _float_dtype(normals)
    dirs, single = _unit_rows(light_dirs, "light_dirs")
    out = np.maximum(_dots(normals, dirs, dtype), 0)
    out *= np.asarray(albedo, dtype=dtype)
    return out[0] if single else out


def fresnel_normal_incidence(eta: float) -> float:
    """Fresnel reflectance at normal incidence, :math:`F_0 = ((\\eta - 1)/(\\eta + 1))^2`."""
    return float(((eta - 1.0) / (eta + 1.0)) ** 2)


def fresnel_dielectric(cos_theta, eta: float = SKIN_REFRACTIVE_INDEX) -> np.ndarray:
    """Exact unpolarised Fresnel reflectance of a dielectric interface (thesis eq. 3.21, [CT82]_).

    :math:`F = \\tfrac12 \\frac{(g-c)^2}{(g+c)^2}\\Bigl(1 + \\frac{[c(g+c)-1]^2}{[c(g-c)+1]^2}\\Bigr)`,
    :math:`c = \\cos\\theta = \\mathbf{l}\\cdot\\mathbf{h}`, :math:`g^2 = \\eta^2 + c^2 - 1`.

    The thesis prints ``c(g−c)−1`` in the last denominator; that typo would give
    :math:`F(0°) \\neq ((\\eta-1)/(\\eta+1))^2`, so the Cook–Torrance ``+1`` is used. (Eq. 3.20 similarly
    needs :math:`\\tan^2(\\phi+\\theta)` in its last denominator, with φ, θ the incidence and refraction angles.)
    The result equals the mean of the s- and p-polarised reflectances.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the incidence angle on the (micro)facet; clipped to [0, 1].
    eta : float
        Relative refractive index (transmitted / incident medium); skin ≈ 1.38.

    Returns
    -------
    ndarray
        Reflectance in [0, 1], same shape as ``cos_theta`` (1 under total internal reflection, η < 1).
    """
    c = np.clip(np.asarray(cos_theta, dtype=_float_dtype(cos_theta)), 0.0, 1.0)
    g2 = eta * eta + c * c - 1.0
    tir = g2 < 0
    g = np.sqrt(np.maximum(g2, 0.0))
    a = (g - c) / np.maximum(g + c, _EPS)
    b = (c * (g + c) - 1.0) / np.where(np.abs(c * (g - c) + 1.0) < _EPS, _EPS, c * (g - c) + 1.0)
    f = 0.5 * a * a * (1.0 + b * b)
    return np.where(tir, 1.0, np.clip(f, 0.0, 1.0)).astype(c.dtype, copy=False)


def fresnel_schlick(cos_theta, eta: float = SKIN_REFRACTIVE_INDEX) -> np.ndarray:
    """Schlick's approximation :math:`F_0 + (1 - F_0)(1 - \\cos\\theta)^5` ([Sch94]_, thesis §3.1.4).

    Parameters and return as :func:`fresnel_dielectric`; :math:`F_0` from :func:`fresnel_normal_incidence`.
    """
    c = np.clip(np.asarray(cos_theta, dtype=_float_dtype(cos_theta)), 0.0, 1.0)
    f0 = fresnel_normal_incidence(eta)
    return (f0 + (1.0 - f0) * (1.0 - c) ** 5).astype(c.dtype, copy=False)


def beckmann_distribution(cos_alpha, m: float) -> np.ndarray:
    """Beckmann microfacet distribution, normalised so that :math:`\\int D \\cos\\alpha\\, d\\omega = 1`.

    :math:`D(\\alpha) = \\exp(-\\tan^2\\alpha / m^2) / (\\pi m^2 \\cos^4\\alpha)`. Thesis eq. 3.22 omits the
    :math:`1/\\pi`; there it is supplied by the :math:`1/\\pi` of eq. 3.19, so
    :math:`D_{thesis} = \\pi D` and eq. 3.19 is unchanged (see :func:`torrance_sparrow_brdf`).

    Parameters
    ----------
    cos_alpha : array_like
        :math:`\\cos\\alpha = \\mathbf{n}\\cdot\\mathbf{h}` (α: angle between the normal and the half vector).
    m : float
        RMS microfacet slope (> 0); skin roughly 0.3–0.45 ([Wey06]_, not re-checked).

    Returns
    -------
    ndarray
        D in sr⁻¹, 0 where ``cos_alpha <= 0``.
    """
    if not m > 0:
        raise ValueError(f"Beckmann roughness m must be > 0, got {m}")
    c = np.asarray(cos_alpha, dtype=_float_dtype(cos_alpha))
    pos = c > _EPS
    c2 = np.where(pos, c * c, 1.0)
    tan2 = (1.0 - c2) / c2
    d = np.exp(-tan2 / (m * m)) / (np.pi * m * m * c2 * c2)
    return np.where(pos, d, 0.0).astype(c.dtype, copy=False)


def geometric_attenuation(n_dot_h, n_dot_v, n_dot_l, v_dot_h) -> np.ndarray:
    """Torrance–Sparrow masking/shadowing factor (thesis eqs. 3.23–3.25, [CT82]_).

    ``G = min{1, 2(n·h)(n·v)/(v·h), 2(n·h)(n·l)/(v·h)}`` (masking toward
    the viewer, eq. 3.24, and shadowing of the light, eq. 3.25). Symmetric in l ↔ v because
    :math:`\\mathbf{v}\\cdot\\mathbf{h} = \\mathbf{l}\\cdot\\mathbf{h}`.

    Parameters
    ----------
    n_dot_h, n_dot_v, n_dot_l, v_dot_h : array_like, broadcastable
        Cosines between normal, half vector, view and light directions.

    Returns
    -------
    ndarray
        G in [0, 1] (0 for back-facing configurations).
    """
    nh, nv, nl, vh = (np.asarray(a) for a in (n_dot_h, n_dot_v, n_dot_l, v_dot_h))
    vh = np.maximum(vh, _EPS)
    g = np.minimum(1.0, np.minimum(2.0 * nh * nv / vh, 2.0 * nh * nl / vh))
    return np.clip(g, 0.0, 1.0)


def _ts_terms(normals, light_dirs, view_dir, rho_s, m, eta, fresnel):
    """Shared Torrance–Sparrow evaluation: returns (F·D·G·ρs, n·l, n·v, single) with zeros where invalid."""
    if rho_s < 0:
        raise ValueError(f"rho_s must be >= 0, got {rho_s}")
    fres = _FRESNEL.get(fresnel)
    if fres is None:
        raise ValueError(f"unknown fresnel {fresnel!r}; valid: {sorted(_FRESNEL)}")
    dtype = _float_dtype(normals)
    lights, single = _unit_rows(light_dirs, "light_dirs")
    view, _ = _unit_rows(view_dir, "view_dir")
    if view.shape[0] != 1:
        raise ValueError("view_dir must be a single (3,) vector (distant camera)")
    v = view[0]
    half = lights + v
    hnorm = np.linalg.norm(half, axis=1, keepdims=True)
    valid_h = hnorm[:, 0] > 1e-9  # l = -v has no half vector
    half = half / np.maximum(hnorm, 1e-9)
    n = np.asarray(normals)
    extra = n.ndim - 1
    nl = _dots(n, lights, dtype)                       # (K, ...)
    nh = _dots(n, half, dtype)                         # (K, ...)
    nv = _dots(n, view, dtype)[0]                      # (...)
    vh = _expand((half @ v).astype(dtype), extra)      # (K, 1...)
    f = fres(vh, eta)
    d = beckmann_distribution(nh, m)
    g = geometric_attenuation(nh, nv, nl, vh)
    fdg = (rho_s * f * d * g).astype(dtype, copy=False)
    ok = (nl > 0) & (nv > 0) & _expand(valid_h, extra)
    return np.where(ok, fdg, 0.0).astype(dtype, copy=False), nl, nv, single


def torrance_sparrow_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, rho_s: float, m: float,
                          eta: float = SKIN_REFRACTIVE_INDEX, fresnel: str = "exact") -> np.ndarray:
    """Torrance–Sparrow specular BRDF, thesis eq. 3.19 / [Wey06]_.

    ``f_s = (ρs/π)·F·D_thesis·G / ((n·v)(n·l)) = ρs·F·D·G / ((n·v)(n·l))``, with the normalised
    Beckmann ``D`` (:func:`beckmann_distribution`), ``F`` at :math:`\\mathbf{l}\\cdot\\mathbf{h}` and ``G`` of
    eq. 3.23. Compared with Cook–Torrance's ``F·D·G / (4 (n·v)(n·l))`` the factor 1/4 is absorbed in ρs
    (so ρs = 1/4 is the energy-conserving Cook–Torrance lobe).

    Parameters
    ----------
    normals : (..., 3) array_like
        Unit normals.
    light_dirs : (K, 3) or (3,) array_like
        Toward the lights.
    view_dir : (3,) array_like
        Toward the camera; default ``(0, 0, 1)``.
    rho_s : float
        Specular coefficient (≥ 0); skin roughly 0.1–0.2 ([Wey06]_, not re-checked; illustrative).
    m : float
        Beckmann RMS slope (> 0). Skin ≈ 0.3–0.45.
    eta : float
        Refractive index (skin 1.38).
    fresnel : {"exact", "schlick"}
        Fresnel evaluation.

    Returns
    -------
    (K, ...) or (...) ndarray
        BRDF in sr⁻¹; 0 where the light or the viewer is below the facet's horizon.
    """
    fdg, nl, nv, single = _ts_terms(normals, light_dirs, view_dir, rho_s, m, eta, fresnel)
    denom = np.maximum(nl, _EPS) * np.maximum(nv, _EPS)
    out = fdg / denom
    return out[0] if single else out


def torrance_sparrow(normals, light_dirs, view_dir=VIEW_DIR, *, rho_s: float, m: float,
                     eta: float = SKIN_REFRACTIVE_INDEX, fresnel: str = "exact") -> np.ndarray:
    """Specular term of the image: ``π f_s max(0, n·l) = π ρs F·D·G / (n·v)``.

    Same parameters as :func:`torrance_sparrow_brdf`; not albedo-weighted (the specular reflection of a
    dielectric has the colour of the light).

    Returns
    -------
    (K, ...) or (...) ndarray
        Radiance relative to a white Lambertian surface facing the light (dimensionless, ≥ 0).
    """
    fdg, nl, nv, single = _ts_terms(normals, light_dirs, view_dir, rho_s, m, eta, fresnel)
    out = (np.pi * fdg / np.maximum(nv, _EPS)).astype(fdg.dtype, copy=False)
    return out[0] if single else out


_FRESNEL: dict[str, Callable] = {"exact": fresnel_dielectric, "schlick": fresnel_schlick}


# ------------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class LambertParams:
    """Lambert model parameters.

    Parameters
    ----------
    albedo : float
        Diffuse albedo ρ in [0, 1].
    """

    albedo: float = 1.0

    def __post_init__(self):
        if not 0 <= self.albedo <= 1:
            raise ValueError(f"albedo must be in [0, 1], got {self.albedo}")


@dataclass(frozen=True)
class TorranceSparrowParams:
    """Torrance–Sparrow specular lobe parameters (thesis eq. 3.19).

    Defaults (ρs 0.15, m 0.35, η = 1.38 after [Tuc07]_) are illustrative values for the renderer, chosen in the
    range reported for facial skin ([Wey06]_; not re-checked against the paper's tables), not a fit to any
    subject: fit a subject's lobe with :func:`napari_skinps.polarisation.skin_specular.fit_torrance_sparrow`.

    Parameters
    ----------
    rho_s : float
        Specular coefficient (≥ 0).
    m : float
        Beckmann RMS microfacet slope (> 0).
    eta : float
        Refractive index (> 0).
    fresnel : {"exact", "schlick"}
        Fresnel evaluation.
    """

    rho_s: float = 0.15
    m: float = 0.35
    eta: float = SKIN_REFRACTIVE_INDEX
    fresnel: str = "exact"

    def __post_init__(self):
        if not self.rho_s >= 0:
            raise ValueError(f"rho_s must be >= 0, got {self.rho_s}")
        if not self.m > 0:
            raise ValueError(f"m must be > 0, got {self.m}")
        if not self.eta > 0:
            raise ValueError(f"eta must be > 0, got {self.eta}")
        if self.fresnel not in _FRESNEL:
            raise ValueError(f"fresnel must be one of {sorted(_FRESNEL)}, got {self.fresnel!r}")


# ------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ReflectanceModel:
    """A registered reflectance model.

    Parameters
    ----------
    name : str
        Registry key.
    kind : {"diffuse", "specular", "diffuse+specular"}
        Diffuse models are albedo-weighted and scattered subsurface by the renderer; specular ones are not;
        "diffuse+specular" models (Phong, Blinn–Phong, Ward) return both terms in one image (zero one coefficient
        to use a single term).
    params_type : type
        Frozen dataclass of the model's parameters; its fields are the keyword arguments of ``function``.
    function : callable
        ``function(normals (..., 3), light_dirs (K, 3), view_dir (3,), **params) -> (K, ...)`` image term.
    reference : str
        Where the formula comes from.
    """

    name: str
    kind: str
    params_type: type
    function: Callable
    reference: str = ""

    def __call__(self, normals, light_dirs, view_dir=VIEW_DIR, params=None) -> np.ndarray:
        """Evaluate with a ``params_type`` instance (default parameters if None)."""
        params = self.params_type() if params is None else params
        if not isinstance(params, self.params_type):
            raise TypeError(f"model {self.name!r} takes {self.params_type.__name__}, got {type(params).__name__}")
        return self.function(normals, light_dirs, view_dir, **dataclasses.asdict(params))


REFLECTANCE_MODELS: dict[str, ReflectanceModel] = {
    "lambert": ReflectanceModel("lambert", "diffuse", LambertParams, lambert, "thesis eq. 3.10"),
    "torrance_sparrow": ReflectanceModel(
        "torrance_sparrow", "specular", TorranceSparrowParams, torrance_sparrow,
        "thesis eqs. 3.19-3.25; Torrance & Sparrow 1967; Weyrich et al. 2006"),
}


def reflectance_model(name: str) -> ReflectanceModel:
    """Look a model up by name; unknown names raise ``ValueError`` listing the valid ones."""
    try:
        return REFLECTANCE_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown reflectance model {name!r}; valid: {sorted(REFLECTANCE_MODELS)}") from None


# Phong, Blinn–Phong, Oren–Nayar and Ward live in their own module and register themselves here; imported last
# so that module can import this one's names (either import order works).
from . import models as _reflectance_models  # noqa: E402,F401
