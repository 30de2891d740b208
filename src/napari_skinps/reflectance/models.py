"""Phong, Blinn–Phong, Oren–Nayar and Ward reflectance models (thesis §3.1.2, §3.1.3, §3.1.5).

Companion of :mod:`napari_skinps.reflectance.core` (same conventions, same registry): importing either module
registers these models in :data:`~napari_skinps.reflectance.core.REFLECTANCE_MODELS`.

Conventions
-----------
``normals`` is any ``(..., 3)`` array of unit normals, ``light_dirs`` ``(K, 3)`` (or ``(3,)``) toward the distant
lights, ``view_dir`` a single ``(3,)`` vector toward the orthographic camera (default ``(0, 0, 1)``); camera frame
x right, y up, z toward the camera. Results are ``(K, ...)`` (``(...)`` for a single light); float32 normals give
float32 results. Every value is 0 where the light or the viewer is at or below the local horizon
(``n·l <= 0`` or ``n·v <= 0``), except the Phong/Blinn–Phong ambient term, which needs only ``n·v > 0``.

What the functions return
-------------------------
Without suffix: the *image term* :math:`\\pi f_r \\max(0, \\mathbf{n}\\cdot\\mathbf{l})`, the radiance relative to a
white Lambertian surface facing the light (dimensionless; as :func:`~napari_skinps.reflectance.core.lambert` and
:func:`~napari_skinps.reflectance.core.torrance_sparrow`). For Phong and Blinn–Phong that is the thesis's intensity
(eqs. 3.11, 3.14, irradiance E = 1) plus the ambient term. ``*_brdf``: :math:`f_r` in sr⁻¹ (no ambient term).

======================  ==========  ==========================================================================
model                   reciprocal  note
======================  ==========  ==========================================================================
phong, blinn_phong      no          specular lobe is added to the *image*, so :math:`f_r \\propto 1/\\cos\\theta_i`:
                                    :math:`f(\\mathbf{l},\\mathbf{v})\\,\\mathbf{n}\\cdot\\mathbf{l} =
                                    f(\\mathbf{v},\\mathbf{l})\\,\\mathbf{n}\\cdot\\mathbf{v}` for the specular part.
                                    Not energy-bounded for small α at grazing incidence.
oren_nayar              yes         ``variant="full"``: [ON94]_ direct term (C1–C3) + interreflection term;
                                    ``"qualitative"``: [ON94]_'s simplified model = thesis eq. 3.15.
                                    Full model at ρ = 1 exceeds albedo 1 by ≤ 5 % near grazing incidence.
ward, ward_anisotropic  yes         [War92]_ normalisation (thesis eqs. 3.26–3.27), evaluated with the
                                    half-vector form of [Wal05]_ (identical values); not Dür's 2006 variant.
                                    Lobe albedo ≈ ρs cos θi for small σ.
======================  ==========  ==========================================================================

Public objects
--------------
phong, phong_brdf, PhongParams                                 thesis eq. 3.11
blinn_phong, blinn_phong_brdf, BlinnPhongParams                thesis eqs. 3.12–3.14
oren_nayar, oren_nayar_brdf, OrenNayarParams                   thesis eqs. 3.15–3.18, [ON94]_
ward, ward_brdf, WardParams                                    thesis eq. 3.27, [War92]_
ward_anisotropic, ward_anisotropic_brdf, WardAnisotropicParams thesis eq. 3.26, [War92]_
tangent_frame                                                  per-pixel (x̂, ŷ) from a tangent direction

References
----------
.. [Pho75] B. T. Phong, "Illumination for computer generated pictures", Commun. ACM 18(6), 311–317 (1975),
   doi:10.1145/360825.360839.
.. [Bli77] J. F. Blinn, "Models of light reflection for computer synthesized pictures", SIGGRAPH '77, 192–198
   (1977), doi:10.1145/563858.563893.
.. [ON94] M. Oren, S. K. Nayar, "Generalization of Lambert's reflectance model", SIGGRAPH '94, 239–246 (1994),
   doi:10.1145/192161.192213.
.. [War92] G. J. Ward, "Measuring and modeling anisotropic reflection", SIGGRAPH '92, Computer Graphics 26(2),
   265–272 (1992), doi:10.1145/142920.134078.
.. [Wal05] B. Walter, "Notes on the Ward BRDF", Technical report PCG-05-06, Cornell University (2005).
.. [Dür06] A. Dür, "An improved normalization for the Ward reflectance model", J. Graphics Tools 11(1), 51–59
   (2006) (not used here; drops the square root for a bounded albedo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import (
    _EPS,
    REFLECTANCE_MODELS,
    VIEW_DIR,
    ReflectanceModel,
    _dots,
    _expand,
    _float_dtype,
    _unit_rows,
)

__all__ = [
    "BlinnPhongParams",
    "OrenNayarParams",
    "PhongParams",
    "WardAnisotropicParams",
    "WardParams",
    "blinn_phong",
    "blinn_phong_brdf",
    "oren_nayar",
    "oren_nayar_brdf",
    "phong",
    "phong_brdf",
    "tangent_frame",
    "ward",
    "ward_anisotropic",
    "ward_anisotropic_brdf",
    "ward_brdf",
]

_ON_VARIANTS = ("full", "qualitative")


# ---------------------------------------------------------------------------------------------- helpers
def _check(name: str, value, *, positive: bool = False, upper: float | None = None) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is >= 0 (> 0 if ``positive``) and <= ``upper``."""
    ok = value > 0 if positive else value >= 0
    if not (ok and (upper is None or value <= upper)):  # also rejects NaN
        rng = ("> 0" if positive else ">= 0") + ("" if upper is None else f" and <= {upper}")
        raise ValueError(f"{name} must be {rng}, got {value!r}")


class _Geometry:
    """Cosines shared by the models: ``nl`` (K, ...), ``nv`` (...), ``lv`` (K, 1...), half vectors (K, 3)."""

    def __init__(self, normals, light_dirs, view_dir):
        self.dtype = _float_dtype(normals)
        self.lights, self.single = _unit_rows(light_dirs, "light_dirs")
        view, _ = _unit_rows(view_dir, "view_dir")
        if view.shape[0] != 1:
            raise ValueError(f"view_dir must be a single (3,) vector (distant camera), got shape {np.shape(view_dir)}")
        self.v = view[0]
        self.n = np.asarray(normals)
        extra = self.n.ndim - 1
        self.nl = _dots(self.n, self.lights, self.dtype)                          # (K, ...)
        self.nv = _dots(self.n, view, self.dtype)[0]                              # (...)
        self.lv = _expand((self.lights @ self.v).astype(self.dtype), extra)       # (K, 1...)
        half = self.lights + self.v
        hnorm = np.linalg.norm(half, axis=1, keepdims=True)
        self.half = half / np.maximum(hnorm, 1e-9)                                # l = -v: no half vector,
        self.front = (self.nl > 0) & (self.nv > 0)                                # but then n·l or n·v <= 0

    def finish(self, out):
        """Zero outside the front-facing configurations, cast, drop the light axis for a single light."""
        out = np.where(self.front, out, 0.0).astype(self.dtype, copy=False)
        return out[0] if self.single else out


def _brdf_from_image(geom: _Geometry, image) -> np.ndarray:
    """:math:`f_r = I / (\\pi\\, \\mathbf{n}\\cdot\\mathbf{l})` for a front-facing image term (sr⁻¹)."""
    return geom.finish(image / (np.pi * np.maximum(geom.nl, _EPS)))


# ------------------------------------------------------------------------------------ Phong / Blinn
def _phong_lobe(geom: _Geometry, k_s: float, alpha: float, blinn: bool):
    """:math:`k_s \\max(0, \\cos\\theta_s)^\\alpha` with :math:`\\cos\\theta_s` = R·V (Phong) or N·H (Blinn)."""
    if blinn:
        c = _dots(geom.n, geom.half, geom.dtype)
    else:  # R = 2(n·l)n − l, so R·v = 2(n·l)(n·v) − l·v (symmetric in l, v)
        c = 2.0 * geom.nl * geom.nv - geom.lv
    return k_s * np.maximum(c, 0.0) ** alpha


def _phong_image(normals, light_dirs, view_dir, ambient, k_d, k_s, alpha, blinn, with_ambient):
    for name, value in (("ambient", ambient), ("k_d", k_d), ("k_s", k_s), ("alpha", alpha)):
        _check(name, value)
    geom = _Geometry(normals, light_dirs, view_dir)
    image = k_d * geom.nl + _phong_lobe(geom, k_s, alpha, blinn)
    if not with_ambient:
        return geom, image
    out = np.where(geom.front, image, 0.0) + np.where(geom.nv > 0, ambient, 0.0)
    out = out.astype(geom.dtype, copy=False)
    return geom, (out[0] if geom.single else out)


def phong(normals, light_dirs, view_dir=VIEW_DIR, *, ambient: float = 0.0, k_d: float, k_s: float,
          alpha: float) -> np.ndarray:
    """Phong shading, thesis eq. 3.11 / [Pho75]_: :math:`I_a + k_d\\cos\\theta_i + k_s\\max(0,\\cos\\theta_s)^\\alpha`.

    :math:`\\cos\\theta_i = \\mathbf{n}\\cdot\\mathbf{l}`, :math:`\\cos\\theta_s = \\mathbf{R}\\cdot\\mathbf{v}` with the
    mirror direction :math:`\\mathbf{R} = 2(\\mathbf{n}\\cdot\\mathbf{l})\\mathbf{n} - \\mathbf{l}`. The thesis writes
    :math:`(\\cos\\theta_s)^\\alpha`; it is clipped at 0 here (a lobe never subtracts light).

    Parameters
    ----------
    normals : (..., 3) array_like
        Unit surface normals, camera frame.
    light_dirs : (K, 3) or (3,) array_like
        Toward the distant lights (normalised here).
    view_dir : (3,) array_like
        Toward the camera; default ``(0, 0, 1)``.
    ambient : float
        Ambient term :math:`I_a` (≥ 0), added to the image under every light where ``n·v > 0``.
    k_d, k_s : float
        Diffuse and specular coefficients (≥ 0; :math:`k_d` is the albedo of :func:`~.reflectance.lambert`).
    alpha : float
        Specular exponent α (≥ 0); large α gives a sharp highlight.

    Returns
    -------
    (K, ...) or (...) ndarray
        Image term (dimensionless, ≥ 0); diffuse and specular terms 0 where ``n·l <= 0`` or ``n·v <= 0``.

    Notes
    -----
    Equals ``ambient + π·phong_brdf·max(0, n·l)``. An empirical shading model, not a BRDF: its implied BRDF is not
    reciprocal and, for small α, its directional albedo grows without bound toward grazing incidence.
    """
    return _phong_image(normals, light_dirs, view_dir, ambient, k_d, k_s, alpha, False, True)[1]


def phong_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, ambient: float = 0.0, k_d: float, k_s: float,
               alpha: float) -> np.ndarray:
    """BRDF implied by eq. 3.11: :math:`k_d/\\pi + k_s\\max(0,\\mathbf{R}\\cdot\\mathbf{v})^\\alpha / (\\pi\\cos\\theta_i)`.

    Parameters as :func:`phong` (``ambient`` is accepted and ignored: it is not a directional reflectance).
    Not reciprocal (the :math:`1/\\cos\\theta_i`). Returns ``(K, ...)`` or ``(...)`` in sr⁻¹, 0 where back-facing.
    """
    geom, image = _phong_image(normals, light_dirs, view_dir, ambient, k_d, k_s, alpha, False, False)
    return _brdf_from_image(geom, image)


def blinn_phong(normals, light_dirs, view_dir=VIEW_DIR, *, ambient: float = 0.0, k_d: float, k_s: float,
                alpha: float) -> np.ndarray:
    """Blinn–Phong shading, thesis eqs. 3.12–3.14 / [Bli77]_: :math:`I_a + k_d\\,\\mathbf{l}\\cdot\\mathbf{n} +
    k_s\\max(0, \\mathbf{n}\\cdot\\mathbf{h})^\\alpha`, :math:`\\mathbf{h} = (\\mathbf{l}+\\mathbf{v})/|\\mathbf{l}+\\mathbf{v}|`.

    Parameters, return and Notes as :func:`phong`. For the same highlight width α must be about 4× Phong's
    (:math:`\\theta_h \\approx \\theta_s/2` near the peak). The lobe peaks (value :math:`k_s`) where
    :math:`\\mathbf{n} = \\mathbf{h}`.
    """
    return _phong_image(normals, light_dirs, view_dir, ambient, k_d, k_s, alpha, True, True)[1]


def blinn_phong_brdf(normals, light_dirs, view_dir=VIEW_DIR, *, ambient: float = 0.0, k_d: float, k_s: float,
                     alpha: float) -> np.ndarray:
    """BRDF implied by eq. 3.14: :math:`k_d/\\pi + k_s\\max(0,\\mathbf{n}\\cdot\\mathbf{h})^\\alpha/(\\pi\\cos\\theta_i)`.

    As :func:`phong_brdf`: sr⁻¹, not reciprocal, ``ambient`` ignored.
    """
    geom, image = _phong_image(normals, light_dirs, view_dir, ambient, k_d, k_s, alpha, True, False)
    return _brdf_from_image(geom, image)


# ------------------------------------------------------------------------------------ Oren–Nayar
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
        raise ValueError(f"variant must be one of {list(_ON_VARIANTS)}, got {variant!r}")
    _check("sigma", sigma)
    a = np.asarray(albedo)
    if not np.all((a >= 0) & (a <= 1)):
        raise ValueError(f"albedo must be in [0, 1], got values in [{np.nanmin(a)}, {np.nanmax(a)}]")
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


# ------------------------------------------------------------------------------------ Ward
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
        raise ValueError(f"tangent must be finite (3,) or (..., 3) broadcastable to normals, got shape {t.shape}")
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
    a = np.asarray(rho_d)
    if not np.all((a >= 0) & (a <= 1)):
        raise ValueError(f"rho_d must be in [0, 1], got values in [{np.nanmin(a)}, {np.nanmax(a)}]")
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


# ------------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class PhongParams:
    """Phong / Blinn–Phong parameters (thesis eqs. 3.11, 3.14); illustrative defaults.

    Parameters
    ----------
    ambient : float
        Ambient term :math:`I_a` (≥ 0).
    k_d, k_s : float
        Diffuse and specular coefficients (≥ 0).
    alpha : float
        Specular exponent (≥ 0).
    """

    ambient: float = 0.0
    k_d: float = 0.6
    k_s: float = 0.3
    alpha: float = 20.0

    def __post_init__(self):
        for name in ("ambient", "k_d", "k_s", "alpha"):
            _check(name, getattr(self, name))


@dataclass(frozen=True)
class BlinnPhongParams(PhongParams):
    """Blinn–Phong parameters; as :class:`PhongParams` with α = 80 (≈ the highlight of Phong's α = 20)."""

    alpha: float = 80.0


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
            raise ValueError(f"variant must be one of {list(_ON_VARIANTS)}, got {self.variant!r}")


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
            raise ValueError(f"tangent must be 3 finite numbers, not all 0, got {self.tangent!r}")
        object.__setattr__(self, "tangent", t)


# ------------------------------------------------------------------------------------- registry
REFLECTANCE_MODELS.update({
    "phong": ReflectanceModel("phong", "diffuse+specular", PhongParams, phong, "thesis eq. 3.11; Phong 1975"),
    "blinn_phong": ReflectanceModel("blinn_phong", "diffuse+specular", BlinnPhongParams, blinn_phong,
                                    "thesis eqs. 3.12-3.14; Blinn 1977"),
    "oren_nayar": ReflectanceModel("oren_nayar", "diffuse", OrenNayarParams, oren_nayar,
                                   "thesis eqs. 3.15-3.18; Oren & Nayar 1994, doi:10.1145/192161.192213"),
    "ward": ReflectanceModel("ward", "diffuse+specular", WardParams, ward,
                             "thesis eq. 3.27; Ward 1992, doi:10.1145/142920.134078"),
    "ward_anisotropic": ReflectanceModel("ward_anisotropic", "diffuse+specular", WardAnisotropicParams,
                                         ward_anisotropic, "thesis eq. 3.26; Ward 1992; Walter 2005"),
})
