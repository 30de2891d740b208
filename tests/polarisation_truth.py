"""Closed-form optics for the polarisation tests, written from the textbook formulas (independent of the package).

* Fresnel reflectances of a dielectric of index n (Born & Wolf §1.5.2): Snell ``sin i = n sin t``,
  ``r_s = (cos i − n cos t)/(cos i + n cos t)``, ``r_p = (n cos i − cos t)/(n cos i + cos t)``,
  ``R = r²``; normal incidence ``((n − 1)/(n + 1))²``; Brewster angle ``arctan n`` where ``R_p = 0``.
* Malus's law: linearly polarised light of intensity ``I`` through an analyser at angle α passes ``I cos²α``.
* Torrance–Sparrow image term ``π ρs F D G / (n·v)`` with the normalised Beckmann
  ``D = exp(−tan²α/m²)/(π m² cos⁴α)`` and ``G = min(1, 2(n·h)(n·v)/(v·h), 2(n·h)(n·l)/(v·h))`` (thesis
  eqs. 3.19–3.23), camera along +z.
"""

from __future__ import annotations

import numpy as np


def fresnel_rs_rp(i, n):
    """``(R_s, R_p)`` at incidence angle ``i`` (radians) on a dielectric of index ``n``."""
    i = np.asarray(i, np.float64)
    cos_i, cos_t = np.cos(i), np.sqrt(1 - (np.sin(i) / n) ** 2)
    r_s = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    r_p = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return r_s ** 2, r_p ** 2


def malus(intensity, angle):
    """Intensity of linearly polarised light passed by an analyser at ``angle`` (radians) to its plane."""
    return np.asarray(intensity) * np.cos(angle) ** 2


def ts_image(normals, lights, *, rho_s, m, n, reflectance="unpolarised"):
    """(K, ...) Torrance–Sparrow image term for unit ``normals`` (..., 3) and ``lights`` (K, 3), view +z.

    ``reflectance``: ``"unpolarised"`` uses ``F = (R_s + R_p)/2``; ``"s"`` / ``"p"`` the reflectance of light
    polarised perpendicular / parallel to the plane of incidence (what an s- or p-oriented LED polariser and a
    parallel analyser pass).
    """
    N = np.asarray(normals, np.float64)
    L = np.asarray(lights, np.float64)
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    v = np.array([0.0, 0.0, 1.0])
    h = L + v
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nv = N @ v
    nl = np.moveaxis(N @ L.T, -1, 0)
    nh = np.moveaxis(N @ h.T, -1, 0)
    vh = (h @ v).reshape((-1,) + (1,) * (N.ndim - 1))
    R_s, R_p = fresnel_rs_rp(np.arccos(vh), n)
    F = {"unpolarised": (R_s + R_p) / 2, "s": R_s, "p": R_p}[reflectance]
    c2 = np.clip(nh, 1e-12, 1) ** 2
    D = np.exp(-(1 - c2) / c2 / m ** 2) / (np.pi * m ** 2 * c2 ** 2)
    G = np.clip(np.minimum(1.0, np.minimum(2 * nh * nv / vh, 2 * nh * nl / vh)), 0, 1)
    out = np.pi * rho_s * F * D * G / np.maximum(nv, 1e-12)
    return np.where((nl > 0) & (nv > 0) & (nh > 0), out, 0.0)


def sinusoid_normals(shape, pixel_size_mm, amplitude_mm, kx, ky):
    """Unit normals of ``z = a sin(kx x) sin(ky y)`` (x along columns, y along rows, mm), from its derivatives."""
    H, W = shape
    y, x = np.mgrid[0:H, 0:W] * float(pixel_size_mm)
    p = amplitude_mm * kx * np.cos(kx * x) * np.sin(ky * y)
    q = amplitude_mm * ky * np.sin(kx * x) * np.cos(ky * y)
    n = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
