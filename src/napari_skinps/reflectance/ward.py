"""Ward's isotropic and anisotropic reflectance (thesis §3.1.5, eqs. 3.26–3.27, [War92]_).

Registered as ``"ward"`` and ``"ward_anisotropic"``. Conventions and the image term are those of :mod:`.registry`.
Reciprocal. [War92]_ normalisation (the thesis's), evaluated with the half-vector form of [Wal05]_ (identical
values); not [Dür06]_'s variant. The lobe's albedo is ≈ ρs cos θi for small σ.

Public objects
--------------
ward, ward_brdf                          isotropic model, thesis eq. 3.27.
ward_anisotropic, ward_anisotropic_brdf  anisotropic model, thesis eq. 3.26.
WardParams, WardAnisotropicParams        frozen parameter records.
tangent_frame                            per-pixel anisotropy axes (x̂, ŷ) from a tangent direction.

References
----------
.. [War92] G. J. Ward, "Measuring and modeling anisotropic reflection", SIGGRAPH '92, Computer Graphics 26(2),
   265–272 (1992), doi:10.1145/142920.134078.
.. [Wal05] B. Walter, "Notes on the Ward BRDF", Technical report PCG-05-06, Cornell University (2005).
.. [Dür06] A. Dür, "An improved normalization for the Ward reflectance model", J. Graphics Tools 11(1), 51–59
   (2006) (not used here; drops the square root for a bounded albedo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import (_EPS, VIEW_DIR, ReflectanceError, ReflectanceModel, _brdf_from_image, _check, _check_map,
                       _dots, _Geometry, _register)

__all__ = ["WardAnisotropicParams", "WardParams", "tangent_frame", "ward", "ward_anisotropic",
           "ward_anisotropic_brdf", "ward_brdf"]


def tangent_frame(normals, tangent=(1.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel anisotropy axes :math:`\\hat{x}`, :math:`\\hat{y} = \\mathbf{n}\\times\\hat{x}` from a tangent direction.

    Parameters
    ----------
    normals : (..., 3) array_like
        Unit normals.
    tangent : (3,) or (..., 3) array_like
        Direction of the σx axis (camera frame), e.g. ``(1, 0, 0)`` for the image rows or a per-pixel map of
        wrinkle directions; projected onto each tangent plane. Where it is (nearly) parallel to the normal, the
        projection of the camera axis least aligned with the normal is used instead.

    Returns
    -------
    x_hat, y_hat : (..., 3) ndarray
        Orthonormal tangents; :math:`(\\hat{x}, \\hat{y}, \\mathbf{n})` is right-handed.
    """
    n = np.asarray(normals, dtype=np.float64)
    t = np.asarray(tangent, dtype=np.float64)
    if t.shape[-1:] != (3,) or not np.all(np.isfinite(t)):
        raise ReflectanceError(f"tangent must be finite (3,) or (..., 3) broadcastable to normals, got shape {t.shape}")
    t = np.broadcast_to(t, np.broadcast_shapes(t.shape, n.shape))
    x = t - np.sum(t * n, axis=-1, keepdims=True) * n
    xn = np.linalg.norm(x, axis=-1, keepdims=True)
    bad = xn[..., 0] < 1e-6 * np.maximum(np.linalg.norm(t, axis=-1), _EPS)
    if np.any(bad):
        axis = np.eye(3)[np.argmin(np.abs(n), axis=-1)]
        alt = axis - np.sum(axis * n, axis=-1, keepdims=True) * n
        x = np.where(bad[..., None], alt, x)
        xn = np.linalg.norm(x, axis=-1, keepdims=True)
    x = x / np.maximum(xn, _EPS)
    return x, np.cross(n, x)


def _ward_image(geom: _Geometry, rho_d, rho_s, sigma_x, sigma_y, tangent):
    """π f cos θi for the Ward BRDF (thesis eq. 3.26) in [Wal05]_'s half-vector form (unmasked)."""
    nh = _dots(geom.n, geom.half, geom.dtype)                        # cos θh
    nh_safe = np.maximum(nh, _EPS)
    if tangent is None:                                              # isotropic: tan²θh / σ²  (eq. 3.27)
        exponent = (1.0 - nh_safe * nh_safe) / (nh_safe * nh_safe * sigma_x * sigma_x)
    else:  # tan²θh (cos²φh/σx² + sin²φh/σy²) = ((h·x/σx)² + (h·y/σy)²) / (h·n)²
        x_hat, y_hat = tangent_frame(geom.n, tangent)
        hx, hy = (np.tensordot(geom.half, a, axes=([1], [a.ndim - 1])).astype(geom.dtype) for a in (x_hat, y_hat))
        exponent = ((hx / sigma_x) ** 2 + (hy / sigma_y) ** 2) / (nh_safe * nh_safe)
    cos_i = np.maximum(geom.nl, _EPS)
    cos_o = np.maximum(geom.nv, _EPS)
    # π·ρs·exp(−E)/(4π σx σy √(cosθi cosθo))·cosθi = ρs·exp(−E)·√(cosθi/cosθo)/(4 σx σy)
    lobe = rho_s * np.exp(-exponent) * np.sqrt(cos_i / cos_o) / (4.0 * sigma_x * sigma_y)
    lobe = np.where(nh > 0, lobe, 0.0)
    return np.asarray(rho_d, dtype=geom.dtype) * geom.nl + lobe


def _ward_checked(normals, light_dirs, view_dir, rho_d, rho_s, sigma_x, sigma_y, tangent):
    _check("rho_s", rho_s)
    _check("sigma_x" if tangent is not None else "sigma", sigma_x, positive=True)
    _check("sigma_y", sigma_y, positive=True)
    _check_map("rho_d", rho_d)
    geom = _Geometry(normals, light_dirs, view_dir)
    return geom, _ward_image(geom, rho_d, rho_s, sigma_x, sigma_y, tangent)


def ward(normals, light_dirs, view_dir=VIEW_DIR, *, rho_d=0.0, rho_s: float, sigma: float) -> np.ndarray:
    """Isotropic Ward model (thesis eq. 3.27, [War92]_), image term π f cos θi.

    :math:`f_r = \\frac{\\rho_d}{\\pi} + \\frac{\\rho_s}{\\sqrt{\\cos\\theta_i\\cos\\theta_o}}
    \\frac{\\exp(-\\tan^2\\theta_h/\\sigma^2)}{4\\pi\\sigma^2}`, θh the angle between n and h.

    Parameters
    ----------
    normals, light_dirs, view_dir
        As :func:`phong`.
    rho_d : float or array_like broadcastable to ``normals.shape[:-1]``
        Diffuse reflectance in [0, 1]; 0 (default) gives the specular lobe alone (thesis eq. 5.4's
        :math:`I_{Ward_S}`).
    rho_s : float
        Specular reflectance (≥ 0); ≈ the lobe's albedo at normal incidence for small σ.
    sigma : float
        RMS slope of the surface (Ward's α, > 0, dimensionless tan); ≈ 0.05–0.3 for glossy to rough.

    Returns
    -------
    (K, ...) or (...) ndarray
        Image term (dimensionless, ≥ 0), 0 where ``n·l <= 0`` or ``n·v <= 0``.

    Notes
    -----
    Normalisation of [War92]_ (the thesis's); [Wal05]_ evaluates the same function through h. With it the lobe's
    directional albedo is ≈ ρs cos θi for small σ (0.97, 0.84, 0.49 of ρs at θi = 0°, 30°, 60° for σ = 0.1): it
    loses energy at oblique incidence, never gains it. [Dür06]_'s variant (cos θi cos θo without the root, not
    used) keeps ≈ ρs.
    """
    geom, image = _ward_checked(normals, light_dirs, view_dir, rho_d, rho_s, sigma, sigma, None)
    return geom.finish(image)


def ward_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, rho_d=0.0, rho_s: float, sigma: float) -> np.ndarray:
    """Isotropic Ward BRDF in sr⁻¹ (:func:`ward` / (π cos θi)); reciprocal. Parameters as :func:`ward`."""
    geom, image = _ward_checked(normals, light_dirs, view_dir, rho_d, rho_s, sigma, sigma, None)
    return _brdf_from_image(geom, image)


def ward_anisotropic(normals, light_dirs, view_dir=VIEW_DIR, *, rho_d=0.0, rho_s: float, sigma_x: float,
                     sigma_y: float, tangent=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Anisotropic Ward model (thesis eq. 3.26, [War92]_), image term π f cos θi.

    :math:`f_r = \\frac{\\rho_d}{\\pi} + \\frac{\\rho_s}{\\sqrt{\\cos\\theta_i\\cos\\theta_o}}
    \\frac{\\exp(-\\tan^2\\theta_h(\\cos^2\\phi_h/\\sigma_x^2 + \\sin^2\\phi_h/\\sigma_y^2))}{4\\pi\\sigma_x\\sigma_y}`,
    φh the azimuth of h from :math:`\\hat{x}` (the thesis's σT σB are σx σy). Evaluated as
    :math:`\\exp(-((\\mathbf{h}\\cdot\\hat{x}/\\sigma_x)^2 + (\\mathbf{h}\\cdot\\hat{y}/\\sigma_y)^2)/(\\mathbf{h}\\cdot
    \\mathbf{n})^2)` ([Wal05]_ eq. 2).

    Parameters
    ----------
    normals, light_dirs, view_dir
        As :func:`phong`.
    rho_d, rho_s
        As :func:`ward`.
    sigma_x, sigma_y : float
        RMS slopes along :math:`\\hat{x}` and :math:`\\hat{y}` (> 0); equal values give :func:`ward`.
    tangent : (3,) or (..., 3) array_like
        Direction of the σx axis, see :func:`tangent_frame`; default the image x axis.

    Returns
    -------
    (K, ...) or (...) ndarray
        Image term (dimensionless, ≥ 0), 0 where ``n·l <= 0`` or ``n·v <= 0``.
    """
    geom, image = _ward_checked(normals, light_dirs, view_dir, rho_d, rho_s, sigma_x, sigma_y, tangent)
    return geom.finish(image)


def ward_anisotropic_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, rho_d=0.0, rho_s: float, sigma_x: float,
                          sigma_y: float, tangent=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Anisotropic Ward BRDF in sr⁻¹; reciprocal. Parameters as :func:`ward_anisotropic`."""
    geom, image = _ward_checked(normals, light_dirs, view_dir, rho_d, rho_s, sigma_x, sigma_y, tangent)
    return _brdf_from_image(geom, image)


@dataclass(frozen=True)
class WardParams:
    """Isotropic Ward parameters (thesis eq. 3.27); illustrative defaults (specular lobe only).

    Parameters
    ----------
    rho_d : float
        Diffuse reflectance in [0, 1].
    rho_s : float
        Specular reflectance (≥ 0).
    sigma : float
        RMS slope (> 0).
    """

    rho_d: float = 0.0
    rho_s: float = 0.1
    sigma: float = 0.2

    def __post_init__(self):
        _check("rho_d", self.rho_d, upper=1.0)
        _check("rho_s", self.rho_s)
        _check("sigma", self.sigma, positive=True)


@dataclass(frozen=True)
class WardAnisotropicParams:
    """Anisotropic Ward parameters (thesis eq. 3.26).

    Parameters
    ----------
    rho_d, rho_s : float
        As :class:`WardParams`.
    sigma_x, sigma_y : float
        RMS slopes along the tangent and across it (> 0).
    tangent : tuple of 3 floats
        Direction of the σx axis in the camera frame (see :func:`tangent_frame`); for a per-pixel direction map
        call :func:`ward_anisotropic` directly.
    """

    rho_d: float = 0.0
    rho_s: float = 0.1
    sigma_x: float = 0.1
    sigma_y: float = 0.3
    tangent: tuple = (1.0, 0.0, 0.0)

    def __post_init__(self):
        _check("rho_d", self.rho_d, upper=1.0)
        _check("rho_s", self.rho_s)
        _check("sigma_x", self.sigma_x, positive=True)
        _check("sigma_y", self.sigma_y, positive=True)
        t = tuple(float(c) for c in self.tangent)
        if len(t) != 3 or not np.all(np.isfinite(t)) or not any(t):
            raise ReflectanceError(f"tangent must be 3 finite numbers, not all 0, got {self.tangent!r}")
        object.__setattr__(self, "tangent", t)


_register(ReflectanceModel("ward", "diffuse+specular", WardParams, ward,
                           "thesis eq. 3.27; Ward 1992, doi:10.1145/142920.134078"),
          ReflectanceModel("ward_anisotropic", "diffuse+specular", WardAnisotropicParams, ward_anisotropic,
                           "thesis eq. 3.26; Ward 1992; Walter 2005"))
