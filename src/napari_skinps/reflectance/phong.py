"""Phong and Blinn–Phong shading (thesis §3.1.2, eqs. 3.11–3.14), registered as ``"phong"`` and ``"blinn_phong"``.

Conventions and the image term are those of :mod:`.registry`; for these two models the image term is the thesis's
intensity (irradiance E = 1) plus the ambient term, which needs only ``n·v > 0`` (every other term is 0 where
``n·l <= 0`` or ``n·v <= 0``). ``*_brdf``: the implied :math:`f_r` in sr⁻¹, without the ambient term.

Neither is reciprocal: the specular lobe is added to the *image*, so :math:`f_r \\propto 1/\\cos\\theta_i`
and :math:`f(\\mathbf{l},\\mathbf{v})\\,\\mathbf{n}\\cdot\\mathbf{l} =
f(\\mathbf{v},\\mathbf{l})\\,\\mathbf{n}\\cdot\\mathbf{v}` for the specular part;
not energy-bounded for small α at grazing incidence.

Public objects
--------------
phong, phong_brdf                  thesis eq. 3.11, [Pho75]_.
blinn_phong, blinn_phong_brdf      thesis eqs. 3.12–3.14, [Bli77]_.
PhongParams, BlinnPhongParams      frozen parameter records (ambient, k_d, k_s, α).

References
----------
.. [Pho75] B. T. Phong, "Illumination for computer generated pictures", Commun. ACM 18(6), 311–317 (1975),
   doi:10.1145/360825.360839.
.. [Bli77] J. F. Blinn, "Models of light reflection for computer synthesized pictures", SIGGRAPH '77, 192–198
   (1977), doi:10.1145/563858.563893.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import VIEW_DIR, ReflectanceModel, _brdf_from_image, _check, _dots, _Geometry, _register

__all__ = ["BlinnPhongParams", "PhongParams", "blinn_phong", "blinn_phong_brdf", "phong", "phong_brdf"]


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
        Diffuse and specular coefficients (≥ 0; :math:`k_d` is the albedo of :func:`~.lambert.lambert`).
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


_register(ReflectanceModel("phong", "diffuse+specular", PhongParams, phong, "thesis eq. 3.11; Phong 1975"),
          ReflectanceModel("blinn_phong", "diffuse+specular", BlinnPhongParams, blinn_phong,
                           "thesis eqs. 3.12-3.14; Blinn 1977"))
