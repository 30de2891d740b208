"""Torrance–Sparrow specular reflection with its terms: Beckmann distribution, Fresnel, masking (thesis §3.1.4).

Registered as ``"torrance_sparrow"`` (a specular model: not albedo-weighted). Conventions and the image term are
those of :mod:`.registry`; ``torrance_sparrow_brdf`` is reciprocal in :math:`\\mathbf{l} \\leftrightarrow \\mathbf{v}`.

Public objects
--------------
torrance_sparrow, torrance_sparrow_brdf  image term and BRDF (thesis eq. 3.19, [Wey06]_).
beckmann_distribution                    microfacet distribution D (thesis eq. 3.22).
fresnel_dielectric, fresnel_schlick,     Fresnel reflectance F, exact (eq. 3.21, [CT82]_) and Schlick's
fresnel_normal_incidence                 approximation ([Sch94]_); F0 = ((η − 1)/(η + 1))².
geometric_attenuation                    masking/shadowing G (thesis eqs. 3.23–3.25).
TorranceSparrowParams                    frozen parameter record (ρs, m, η, Fresnel form).
SKIN_REFRACTIVE_INDEX                    1.38.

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

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .registry import (_EPS, VIEW_DIR, ReflectanceError, ReflectanceModel, _check, _dots, _expand, _float_dtype,
                       _Geometry, _register)

__all__ = ["SKIN_REFRACTIVE_INDEX", "TorranceSparrowParams", "beckmann_distribution", "fresnel_dielectric",
           "fresnel_normal_incidence", "fresnel_schlick", "geometric_attenuation", "torrance_sparrow",
           "torrance_sparrow_brdf"]

#: Bulk refractive index of skin used for the Fresnel term ([Wey06]_ after [Tuc07]_).
SKIN_REFRACTIVE_INDEX = 1.38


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
        raise ReflectanceError(f"Beckmann roughness m must be > 0, got {m}")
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
    """Shared Torrance–Sparrow evaluation: the geometry and ρs·F·D·G (unmasked)."""
    _check("rho_s", rho_s)
    fres = _FRESNEL.get(fresnel)
    if fres is None:
        raise ReflectanceError(f"unknown fresnel {fresnel!r}; valid: {sorted(_FRESNEL)}")
    geom = _Geometry(normals, light_dirs, view_dir)
    nh = _dots(geom.n, geom.half, geom.dtype)                              # (K, ...)
    vh = _expand((geom.half @ geom.v).astype(geom.dtype), geom.extra)      # (K, 1...)
    f = fres(vh, eta)
    d = beckmann_distribution(nh, m)
    g = geometric_attenuation(nh, geom.nv, geom.nl, vh)
    return geom, (rho_s * f * d * g).astype(geom.dtype, copy=False)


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
    geom, fdg = _ts_terms(normals, light_dirs, view_dir, rho_s, m, eta, fresnel)
    return geom.finish(fdg / (np.maximum(geom.nl, _EPS) * np.maximum(geom.nv, _EPS)))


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
    geom, fdg = _ts_terms(normals, light_dirs, view_dir, rho_s, m, eta, fresnel)
    return geom.finish(np.pi * fdg / np.maximum(geom.nv, _EPS))


_FRESNEL: dict[str, Callable] = {"exact": fresnel_dielectric, "schlick": fresnel_schlick}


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
        _check("rho_s", self.rho_s)
        _check("m", self.m, positive=True)
        _check("eta", self.eta, positive=True)
        if self.fresnel not in _FRESNEL:
            raise ReflectanceError(f"fresnel must be one of {sorted(_FRESNEL)}, got {self.fresnel!r}")


_register(ReflectanceModel("torrance_sparrow", "specular", TorranceSparrowParams, torrance_sparrow,
                           "thesis eqs. 3.19-3.25; Torrance & Sparrow 1967; Weyrich et al. 2006"))
