"""Oren–Nayar rough diffuse reflection (thesis §3.1.3, eqs. 3.15–3.18, [ON94]_), registered as ``"oren_nayar"``.

Conventions and the image term are those of :mod:`.registry`. Reciprocal. ``variant="full"``: [ON94]_'s direct
term (C1–C3) plus the interreflection term; ``"qualitative"``: [ON94]_'s simplified model = thesis eq. 3.15.
The full model at ρ = 1 exceeds albedo 1 by ≤ 5 % near grazing incidence.

Public objects
--------------
oren_nayar, oren_nayar_brdf  image term and BRDF.
OrenNayarParams              frozen parameter record (albedo, σ in radians, variant).

References
----------
.. [ON94] M. Oren, S. K. Nayar, "Generalization of Lambert's reflectance model", SIGGRAPH '94, 239–246 (1994),
   doi:10.1145/192161.192213.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import (VIEW_DIR, ReflectanceError, ReflectanceModel, _brdf_from_image, _check, _check_map,
                       _Geometry, _register)

__all__ = ["OrenNayarParams", "oren_nayar", "oren_nayar_brdf"]

_ON_VARIANTS = ("full", "qualitative")


def _oren_nayar_image(geom: _Geometry, albedo, sigma: float, variant: str):
    """:math:`\\pi f_r \\cos\\theta_i` of [ON94]_ (unmasked; caller zeroes back-facing configurations)."""
    cos_i = np.maximum(geom.nl, 0.0)                                  # as lambert (σ = 0 bit-identical)
    rho = np.asarray(albedo, dtype=geom.dtype)
    s2 = sigma * sigma
    c1 = 1.0 - 0.5 * s2 / (s2 + 0.33)                                 # eq. 3.16 (A)
    if s2 == 0.0:                                                     # σ = 0: exactly Lambert (eq. 3.10)
        return rho * cos_i * c1
    theta_i, theta_r = np.arccos(np.minimum(cos_i, 1.0)), np.arccos(np.clip(geom.nv, 0.0, 1.0))
    a, b = np.maximum(theta_i, theta_r), np.minimum(theta_i, theta_r)  # eq. 3.18 (α, β)
    # cos(φr − φi) between the tangent-plane projections of l and v: (l·v − (n·l)(n·v)) / (sinθi sinθr);
    # undefined (set to 0) when either is along n, where β = 0 makes every term that uses it vanish.
    sin_prod = np.sin(theta_i) * np.sin(theta_r)
    defined = sin_prod > 1e-9
    cos_phi = np.where(defined, (geom.lv - geom.nl * geom.nv) / np.where(defined, sin_prod, 1.0), 0.0)
    cos_phi = np.clip(cos_phi, -1.0, 1.0)
    b_coef = 0.45 * s2 / (s2 + 0.09)                                  # eq. 3.17 (B)
    tan_b = np.tan(b)
    if variant == "qualitative":                                      # eq. 3.15
        return rho * cos_i * (c1 + b_coef * np.maximum(0.0, cos_phi) * np.sin(a) * tan_b)
    two_b_pi = 2.0 * b / np.pi
    c2 = np.where(cos_phi >= 0, b_coef * np.sin(a), b_coef * (np.sin(a) - two_b_pi ** 3))
    c3 = 0.125 * s2 / (s2 + 0.09) * (4.0 * a * b / np.pi ** 2) ** 2
    direct = c1 + cos_phi * c2 * tan_b + (1.0 - np.abs(cos_phi)) * c3 * np.tan(0.5 * (a + b))
    inter = 0.17 * rho * s2 / (s2 + 0.13) * (1.0 - cos_phi * two_b_pi ** 2)
    return rho * cos_i * (direct + inter)


def _oren_nayar_checked(normals, light_dirs, view_dir, albedo, sigma, variant):
    if variant not in _ON_VARIANTS:
        raise ReflectanceError(f"variant must be one of {list(_ON_VARIANTS)}, got {variant!r}")
    _check("sigma", sigma)
    _check_map("albedo", albedo)
    geom = _Geometry(normals, light_dirs, view_dir)
    return geom, _oren_nayar_image(geom, albedo, float(sigma), variant)


def oren_nayar(normals, light_dirs, view_dir=VIEW_DIR, *, albedo=1.0, sigma: float,
               variant: str = "full") -> np.ndarray:
    """Oren–Nayar rough diffuse reflection (thesis eqs. 3.15–3.18, [ON94]_), image term π f cos θi.

    ``variant="full"`` is [ON94]_'s functional approximation, direct illumination plus the interreflection term:

    .. math::
        \\pi f_r\\cos\\theta_i = \\rho\\cos\\theta_i\\bigl[C_1 + \\cos\\Delta\\phi\\, C_2\\tan\\beta
        + (1-|\\cos\\Delta\\phi|)\\, C_3 \\tan\\tfrac{\\alpha+\\beta}{2}\\bigr]
        + 0.17\\,\\rho^2\\cos\\theta_i\\,\\frac{\\sigma^2}{\\sigma^2+0.13}
        \\bigl[1 - \\cos\\Delta\\phi\\,(2\\beta/\\pi)^2\\bigr]

    with :math:`C_1 = 1 - 0.5\\sigma^2/(\\sigma^2+0.33)` (= A, eq. 3.16),
    :math:`C_2 = B\\sin\\alpha` if :math:`\\cos\\Delta\\phi \\ge 0` else :math:`B(\\sin\\alpha - (2\\beta/\\pi)^3)`,
    :math:`B = 0.45\\sigma^2/(\\sigma^2+0.09)` (eq. 3.17), :math:`C_3 = 0.125\\,\\sigma^2/(\\sigma^2+0.09)\\,
    (4\\alpha\\beta/\\pi^2)^2`, :math:`\\alpha = \\max(\\theta_i,\\theta_r)`, :math:`\\beta = \\min(\\theta_i,\\theta_r)`
    (eq. 3.18), :math:`\\Delta\\phi = \\phi_r - \\phi_i`. ``variant="qualitative"`` is the simplified model, thesis
    eq. 3.15: :math:`\\rho\\cos\\theta_i [A + B\\max(0, \\cos\\Delta\\phi)\\sin\\alpha\\tan\\beta]` (the thesis
    prints ``cos φi − φo`` for :math:`\\cos(\\phi_i - \\phi_o)`).

    Parameters
    ----------
    normals, light_dirs, view_dir
        As :func:`phong`.
    albedo : float or array_like broadcastable to ``normals.shape[:-1]``
        Albedo ρ of the Lambertian facets, in [0, 1].
    sigma : float
        Standard deviation of the facet slope angle, **radians** (≥ 0); σ = 0 is Lambert exactly.
    variant : {"full", "qualitative"}
        See above.

    Returns
    -------
    (K, ...) or (...) ndarray
        Image term (dimensionless, ≥ 0), 0 where ``n·l <= 0`` or ``n·v <= 0``.

    Notes
    -----
    Reciprocal. Directional albedo ≤ 1.04 ρ for ρ ≤ 0.8 (numerical integration, σ ≤ 1 rad); at ρ = 1 the full
    model exceeds 1 by up to ≈ 4 % near grazing incidence (the interreflection term grows as ρ²), the qualitative
    one stays below 1.
    """
    geom, image = _oren_nayar_checked(normals, light_dirs, view_dir, albedo, sigma, variant)
    return geom.finish(image)


def oren_nayar_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, albedo=1.0, sigma: float,
                    variant: str = "full") -> np.ndarray:
    """Oren–Nayar BRDF in sr⁻¹ (:func:`oren_nayar` / (π cos θi)); reciprocal. Parameters as :func:`oren_nayar`."""
    geom, image = _oren_nayar_checked(normals, light_dirs, view_dir, albedo, sigma, variant)
    return _brdf_from_image(geom, image)


@dataclass(frozen=True)
class OrenNayarParams:
    """Oren–Nayar parameters ([ON94]_).

    Parameters
    ----------
    albedo : float
        Facet albedo ρ in [0, 1].
    sigma : float
        Facet-slope standard deviation in radians (≥ 0); default 0.3 rad ≈ 17°.
    variant : {"full", "qualitative"}
        Full model (with interreflection) or thesis eq. 3.15.
    """

    albedo: float = 1.0
    sigma: float = 0.3
    variant: str = "full"

    def __post_init__(self):
        _check("albedo", self.albedo, upper=1.0)
        _check("sigma", self.sigma)
        if self.variant not in _ON_VARIANTS:
            raise ReflectanceError(f"variant must be one of {list(_ON_VARIANTS)}, got {self.variant!r}")


_register(ReflectanceModel("oren_nayar", "diffuse", OrenNayarParams, oren_nayar,
                           "thesis eqs. 3.15-3.18; Oren & Nayar 1994, doi:10.1145/192161.192213"))
