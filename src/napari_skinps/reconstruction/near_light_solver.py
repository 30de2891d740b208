"""The near-light PS solver: per-pixel lights from the current height ↔ PS ↔ integration (the LED model is in
:mod:`.near_light`, which re-exports these names).

Public objects
--------------
near_light_ps    one channel's normals, albedo and height under near LEDs.
NearLightResult  its result: normal map, height, integrator, coarse iterations, last height change, timings.

Speed: the light vectors and attenuations vary smoothly over the patch (they depend on the form, not on the
microrelief), so for up to :data:`NODES_MAX_LIGHTS` lights the per-pixel solve ``m = Σ_k Q_k I_k / a_k`` uses
``Q_k = (Σ_j l_j l_jᵀ)⁻¹ l_k`` and ``1 / a_k`` computed exactly on a node grid every :data:`NODE_MM` and
interpolated bilinearly (error < 0.01° in direction; checked against the exact per-pixel solve in the tests).
Pixels that lose a light (shadow, saturation) and the robust estimator use the exact per-pixel lights.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .integration import integrate
from .near_light import NearLightError, _fields
from .photometric_stereo import (IRLS_ITERATIONS, MAX_CONDITION, ROBUST_MIN_KEEP, TUKEY_C, NormalMap,
                                 PhotometricStereoError, _check_dark_fraction, _usable)

__all__ = ["NearLightResult", "near_light_ps"]

#: Coarse grid of the alternation (longest side, px): the lights depend on the form, not on the microrelief.
COARSE_PX = 256
#: Node spacing (mm) of the interpolated light fields, and up to how many lights they are used.
NODE_MM, NODES_MAX_LIGHTS = 0.25, 16
_BLOCK = 1 << 16  # observations per pixel block of the exact solve (temporaries in cache, bounded memory)


@dataclass(frozen=True, eq=False)
class NearLightResult:
    """Result of :func:`near_light_ps`: normals/albedo (albedo in units of Φ), height (mm), convergence.

    ``iterations`` and ``height_change_mm`` (largest change of the last one) are those of the coarse alternation;
    ``timings_s``: ``"alternation"``, ``"photometric_stereo"`` and ``"integration"`` (full resolution).
    """

    normal_map: NormalMap
    height: np.ndarray
    integrator: str
    iterations: int
    height_change_mm: float
    timings_s: dict


def _inverse(L, w):
    """Entries (i00, i01, i02, i11, i12, i22) of ``(Σ w l lᵀ)⁻¹`` per pixel (adjugate / det) and ok (N,).

    ``L = (lx, ly, lz)`` each (K, N); ``w`` (K, N) or None (all 1). float32 is enough: unit lights, weights ≤ 1,
    and the condition test refuses the near-singular systems.
    """
    lx, ly, lz = L
    wx, wy, wz = (lx, ly, lz) if w is None else (w * lx, w * ly, w * lz)
    a, b, c, d, e, f = ((u * v).sum(axis=0) for u, v in ((wx, lx), (wx, ly), (wx, lz), (wy, ly), (wy, lz), (wz, lz)))
    adj = (d * f - e * e, c * e - b * f, b * e - c * d, a * f - c * c, b * c - a * e, a * d - b * b)
    det = a * adj[0] + b * adj[1] + c * adj[2]
    # λmax ≤ tr and λmid·λmax ≤ tr²/4 give cond(Σ w l lᵀ) ≤ tr³ / (4 det): refused beyond MAX_CONDITION² (the
    # lights' condition number MAX_CONDITION, as in photometric_stereo); conservative, only near-degenerate fail
    tr = a + d + f
    ok = (det > 0) & (tr ** 3 <= 4 * det * np.float32(MAX_CONDITION ** 2))
    inv_det = 1 / np.where(ok, det, np.float32(1))
    return tuple(x * inv_det for x in adj), ok, (wx, wy, wz)


def _solve_pixels(I, L, w, min_lights):
    """Per-pixel weighted least squares ``Σ w (I − l·m)²`` with per-pixel lights; m (3, N) float32, ok (N,)."""
    (i00, i01, i02, i11, i12, i22), ok, (wx, wy, wz) = _inverse(L, w)
    if w is not None:
        ok &= (w > 0).sum(axis=0) >= min_lights
    x, y, z = ((u * I).sum(axis=0) for u in (wx, wy, wz))
    return np.stack([i00 * x + i01 * y + i02 * z, i01 * x + i11 * y + i12 * z, i02 * x + i12 * y + i22 * z]), ok


def _tukey_irls(I, L, usable, m, ok, min_lights, iterations=IRLS_ITERATIONS):
    """Tukey-biweight IRLS on the per-pixel-light residuals (scale 1.4826 × median |residual|, as the robust PS)."""
    count = usable.sum(axis=0)
    for _ in range(iterations):
        r = np.abs(I - (L[0] * m[0] + L[1] * m[1] + L[2] * m[2]))
        srt = np.sort(np.where(usable, r, np.inf), axis=0)  # unusable last: the median of the usable ones
        med = np.take_along_axis(srt, (np.maximum(count, 1) - 1)[None] // 2, axis=0)[0]
        u = r / (TUKEY_C * (1.4826 * med + 1e-6 * np.linalg.norm(m, axis=0) + 1e-30))
        w = np.maximum(1 - u * u, 0) ** 2 * usable
        m_new, ok_new = _solve_pixels(I, L, w, min_lights)
        acc = ok & ok_new
        step = np.abs(m_new - m)[:, acc].max(initial=0) / max(float(np.abs(m[:, acc]).max(initial=0)), 1e-30)
        m[:, acc] = m_new[:, acc]
        if step < 1e-5:
            break
    return m


def _coords(h, w, ps):
    """x (W,) and y (H,) mm of the pixel centres, origin at the image centre, y up; ``ps = (psy, psx)``."""
    return (np.arange(w) - (w - 1) / 2) * ps[1], ((h - 1) / 2 - np.arange(h)) * ps[0]


def _smooth_fields(leds, z, ps, channel):
    """``1/a_k`` and ``Q_k``, lists of K and 3 × K (H, W) maps: exact on nodes every ~NODE_MM, bilinear between.

    The node grid extends one node beyond the image so that OpenCV's pixel-centre bilinear resize never clamps
    inside the image (its clamped border strip falls in the cropped margin).
    """
    import cv2
    from scipy import ndimage

    h, w = z.shape
    f = max(1, round(NODE_MM / min(ps)))  # node spacing in pixels
    ny, nx = math.ceil(h / f) + 2, math.ceil(w / f) + 2
    rows, cols = (np.arange(ny) - 0.5) * f - 0.5, (np.arange(nx) - 0.5) * f - 0.5  # node centres, image pixels
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    zn = ndimage.map_coordinates(z, [rr.ravel(), cc.ravel()], order=1, mode="nearest").astype(np.float32)
    x, y = (cols - (w - 1) / 2) * ps[1], ((h - 1) / 2 - rows) * ps[0]
    X, Y = np.meshgrid(x.astype(np.float32), y.astype(np.float32))
    *L, att = _fields(leds, X.ravel(), Y.ravel(), zn, channel)
    (i00, i01, i02, i11, i12, i22), _, _ = _inverse(L, None)
    lx, ly, lz = L
    Q = (i00 * lx + i01 * ly + i02 * lz, i01 * lx + i11 * ly + i12 * lz, i02 * lx + i12 * ly + i22 * lz)
    inv_att = np.divide(1, att, out=np.zeros_like(att), where=att > 0)
    up = lambda a: cv2.resize(a.reshape(ny, nx), (nx * f, ny * f), interpolation=cv2.INTER_LINEAR)[f:f + h, f:f + w]  # noqa: E731
    return [up(a) for a in inv_att], [[up(a) for a in q] for q in Q]  # views of the crops: no copies


def _near_ps(images, leds, z, ps, *, mask, saturated, channel, method, dark_fraction, min_lights):
    """One PS solve with the lights at the points of height ``z`` (H, W) mm: NormalMap. Images (K, H, W)."""
    k, h, wd = images.shape
    n = h * wd
    flat = images.reshape(k, n)
    sat = None if saturated is None else saturated.reshape(k, n)
    m, ok, n_used = np.zeros((3, n), np.float32), np.ones(n, bool), np.full(n, k, np.uint16)
    exact = np.arange(n)
    if k <= NODES_MAX_LIGHTS and not (method == "robust" and k > ROBUST_MIN_KEEP):
        inv_att, Q = _smooth_fields(leds, z, ps, channel)
        I = np.empty((k, h, wd), np.float32)
        for i in range(k):  # radiance as if 1/r² and the emission profile were 1
            np.multiply(images[i], inv_att[i], out=I[i])
        tmp = np.empty((h, wd), np.float32)
        for j in range(3):  # m = Σ_k Q_k I_k, accumulated in place
            mj = m[j].reshape(h, wd)
            np.multiply(Q[j][0], I[0], out=mj)
            for i in range(1, k):
                mj += np.multiply(Q[j][i], I[i], out=tmp)
        I = I.reshape(k, n)
        usable = _usable(I, sat, dark_fraction, min_lights)
        exact = np.flatnonzero(~usable.all(axis=0))  # pixels that lost a light: their own lights, exactly
    x, y = _coords(h, wd, ps)
    step = max(_BLOCK // k, 1024)
    for a in range(0, exact.size, step):  # pixel blocks: bounded memory at large K, temporaries in cache
        idx = exact[a:a + step]
        r, c = np.divmod(idx, wd)
        *L, att = _fields(leds, x[c].astype(np.float32), y[r].astype(np.float32), z.reshape(-1)[idx], channel)
        I = np.divide(flat[:, idx], att, out=np.zeros_like(att), where=att > 0)
        usable = _usable(I, None if sat is None else sat[:, idx], dark_fraction, min_lights)
        usable &= att > 0
        mb, okb = _solve_pixels(I, L, None if usable.all() else usable.astype(np.float32), min_lights)
        if method == "robust" and k > ROBUST_MIN_KEEP:
            mb = _tukey_irls(I, L, usable, mb, okb, min_lights)
        m[:, idx], ok[idx], n_used[idx] = mb, okb, usable.sum(axis=0)
    if mask is not None:
        ok &= mask.reshape(-1)
        n_used *= mask.reshape(-1)
    rho = np.sqrt(np.einsum("jn,jn->n", m, m))
    ok &= rho > 0
    inv = np.divide(1, rho, out=np.zeros_like(rho), where=ok)
    normals = np.empty((n, 3), np.float32)
    for j in range(3):
        np.multiply(m[j], inv, out=normals[:, j])
    normals[:, 2] += ~ok  # invalid pixels: (0, 0, 1), as photometric_stereo
    return NormalMap(normals.reshape(h, wd, 3), (rho * ok).reshape(h, wd), ok.reshape(h, wd),
                     n_used.reshape(h, wd), channel)


def _integrate_height(nmap, integrator, ps, aspect=1.0):
    from .pipeline import resolve_integrator

    used = resolve_integrator(integrator, nmap.mask)
    p, q = nmap.gradients()
    return integrate(p, q * np.float32(aspect), method=used, mask=nmap.mask, pixel_size_mm=ps), used


def near_light_ps(images, leds, *, pixel_size_mm: float, mask=None, saturated=None, channel: str = "red",
                  method: str = "lsq", dark_fraction: float = 0.05, integrator: str = "auto",
                  max_iterations: int = 10, tol_mm: float = 1e-4, coarse_px: int = COARSE_PX,
                  min_lights: int = 3) -> NearLightResult:
    """Near-light photometric stereo: per-pixel lights from the current height ↔ PS ↔ integration.

    The alternation (Quéau et al. 2018, §4: a simple alternating scheme) runs on a coarse grid (images
    area-averaged to ``coarse_px`` on the longest side) from the working plane ``z = 0`` until the height changes
    by less than ``tol_mm``: the light vectors and the attenuation depend on the form, not on the microrelief (a
    0.1 mm relief moves the light direction by ~0.1° at 40 mm). One full-resolution PS with the lights at the
    upsampled coarse height, then one integration, give the result.

    Parameters
    ----------
    images : (K, H, W) array_like
        Linear images, divided by exposure and by the acquisition's light intensities.
    leds : sequence of LED
        One per image.
    pixel_size_mm : float
    mask, saturated : optional
        As for :func:`~napari_skinps.reconstruction.photometric_stereo.photometric_stereo`.
    method : {"lsq", "robust"}
        ``"robust"``: Tukey-biweight IRLS after the shadow rejection when K > 6 (else least squares).
    dark_fraction : float
        Shadow threshold on the attenuation-corrected images.
    integrator : str
        As in :class:`~napari_skinps.reconstruction.pipeline.ReconstructionSettings`.
    max_iterations, tol_mm, coarse_px, min_lights
        The alternation's limits and grid; least number of usable lights per pixel.
    """
    import cv2

    t0 = time.perf_counter()
    images = np.asarray(images, dtype=np.float32)
    if images.ndim != 3:
        raise PhotometricStereoError(f"images must be (K lights, H, W), got shape {images.shape}")
    k, h, w = images.shape
    leds = tuple(leds)
    if len(leds) != k:
        raise NearLightError(f"{len(leds)} LED(s) for {k} image(s); give one LED per image")
    if pixel_size_mm is None or not (float(pixel_size_mm) > 0):
        raise NearLightError("near-light reconstruction needs the pixel size (mm); set pixel_size_mm "
                             "(skinps reconstruct --pixel-size-mm)")
    ps = float(pixel_size_mm)
    if not np.isfinite(images).all():
        raise PhotometricStereoError("images contain NaN or inf values; replace them or exclude those pixels")
    opts = dict(channel=channel, method=method, dark_fraction=_check_dark_fraction(dark_fraction),
                min_lights=min_lights)
    mask = None if mask is None else np.asarray(mask, bool)
    sat = None if saturated is None else np.asarray(saturated, bool)
    # coarse grid: area averages; a coarse pixel is valid / saturated when all / any of its pixels are
    f = max(1, math.ceil(max(h, w) / coarse_px))
    hc, wc = max(2, round(h / f)), max(2, round(w / f))
    down = lambda a: cv2.resize(np.ascontiguousarray(a, np.float32), (wc, hc), interpolation=cv2.INTER_AREA)  # noqa: E731
    ic = np.stack([down(im) for im in images])
    mc = None if mask is None else down(mask) > 0.999
    sc = None if sat is None else np.stack([down(s) > 0 for s in sat])
    pc = (ps * h / hc, ps * w / wc)
    z = np.zeros((hc, wc), np.float32)
    change, it = np.inf, 0
    while it < max_iterations and change > tol_mm:
        it += 1
        nmap = _near_ps(ic, leds, z, pc, mask=mc, saturated=sc, **opts)
        if not nmap.mask.any():
            raise PhotometricStereoError("no pixel has 3 usable lights (images too dark or saturated?)")
        z_new = np.nan_to_num(_integrate_height(nmap, "auto", pc[1], pc[0] / pc[1])[0])  # q scaled to x's pitch
        change = float(np.abs(z_new - z)[nmap.mask].max())
        z = z_new
    z_full = z if (hc, wc) == (h, w) else cv2.resize(z, (w, h), interpolation=cv2.INTER_LINEAR)
    t1 = time.perf_counter()
    nmap = _near_ps(images, leds, z_full, (ps, ps), mask=mask, saturated=sat, **opts)
    if not nmap.mask.any():
        raise PhotometricStereoError("no pixel has 3 usable lights (images too dark or saturated?)")
    t2 = time.perf_counter()
    height, used = _integrate_height(nmap, integrator, ps)
    timings = {"alternation": t1 - t0, "photometric_stereo": t2 - t1, "integration": time.perf_counter() - t2}
    return NearLightResult(nmap, height, used, it, change, timings)
