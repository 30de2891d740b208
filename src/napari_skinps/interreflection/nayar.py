"""Interreflection removed by inverting an explicit Lambertian light-transport model (Nayar et al. 1991; Qt-free).

A Lambertian surface of albedo ρ under a distant light has radiance ``L = L_s + (ρ/π)·∫ K(x, y) L(y) dA_y``
(the direct term L_s plus what its neighbours send it), with the form-factor kernel

    K(x, y) = max(0, n_x·(y − x)) · max(0, n_y·(x − y)) / |x − y|⁴ · V(x, y)        (V: y visible from x)

[Nay91]_. While no facet faces away from a light (no attached shadows), every term is linear in the light
direction, so the least-squares photometric-stereo (PS) scaled normal ``B = a·N`` is the same equation in
vectors: ``B = ρ·n + (ρ/π)·∫ K B dA`` — the images are not needed again, B holds them. Nayar's iteration:
start from the channel's pseudo shape (PS normals N, albedo a, height integrated from them), compute K on it,
remove the interreflected part, ``b = B − (ρ/π)·∫ K B dA`` (B the *observed* radiance field, fixed), take the
new normal ``b/|b|`` and albedo ``|b|``, integrate, and repeat until the height stops changing (3–6 rounds;
the shape converges because the bounce is a contraction, ρ·F < 1). Each channel is corrected with its own
albedo; the corrected channels should then agree, and ``combine`` says which one (or what mean) is returned.

The kernel is evaluated exactly on the pixel grid for every displacement within ``window_mm`` (wrinkles are
local: the bounce light of a groove comes from its own walls): one array operation per displacement, facets
of area ``pixel² · √(1 + p² + q²)``, visibility by the height field's horizon along the segment (samples on
the grid; a sample may lie up to half a pixel off the segment, tolerated by its slope). Beyond
``max_window_px`` pixels the kernel is gathered on a block-averaged grid and the correction upsampled.

Assumptions and where it fails
------------------------------
* Lambertian reflection with interreflection: it removes the bounce the model predicts whether or not it was
  there — on the bench's direct-light control of the grooves the RMS rises 1.5–2.8×, under a white specular
  lobe (rough plastic, not in the model) 1.9–2.5×; subsurface scattering is a blur, not a bounce — on a translucent slab
  it changes almost nothing. Not part of ``auto`` (``docs/interreflection.md``).
* Known albedo: the PS albedo is the surface reflectance (``albedo_scale`` × it; the light calibrated in
  radiance, e.g. against a white reference): the correction grows as ρ², so a wrong scale biases it; a median
  albedo > 1 (camera counts) is refused — the channel of lowest albedo is returned, ``skipped`` says why.
* Orthographic camera, distant lights, no attached or cast shadows of the lights (PS is linear), a height
  field (no overhangs), light bouncing only within ``window_mm``; the border is extended by mirroring.
* The pixel grid resolves the geometry: at a sharp V bottom the pixel-mean normal is flatter than either
  wall, and the kernel between adjacent pixels there is a point-sample of a near-field integral.

Public objects
--------------
NayarParams      window, iterations, convergence, how the channels are combined, albedo scale
bounce_field     ``∫ K(x, y) B(y) dA_y`` on a height field (the gather; any (H, W, k) field B)
nayar1991        the method (the dispatcher's signature; needs the PS albedo maps)

References
----------
.. [Nay91] S. K. Nayar, K. Ikeuchi, T. Kanade, "Shape from interreflections", IJCV 6(3), 173–195 (1991).
.. [KvD83] J. J. Koenderink, A. J. van Doorn, "Geometrical modes as a general method to treat diffuse
   interreflections in radiometry", JOSA 73(6), 843–850 (1983).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..reconstruction.integration import integrate
from .albedo_extrapolation import CHANNELS, acted_mask, channel_albedos
from .errors import InterreflectionError

__all__ = ["COMBINE", "NayarParams", "bounce_field", "nayar1991"]

#: How the corrected channels make one result (:attr:`NayarParams.combine`).
COMBINE = ("lowest_albedo", "mean", "red", "green", "blue")


@dataclass(frozen=True)
class NayarParams:
    """Iterative inversion of the Lambertian interreflection model.

    Parameters
    ----------
    window_mm : float
        Radius (mm) of the neighbourhood whose light is gathered (a few wrinkle widths).
    iterations : int
        Largest number of shape updates.
    tolerance : float
        Stop when the RMS change of the gradients in one round falls below this (dimensionless slope).
    combine : {"lowest_albedo", "mean", "red", "green", "blue"}
        The corrected channel returned: the one of lowest albedo (least correction, least model error), the
        mean of the three corrected gradient fields, or a named channel.
    albedo_scale : float
        Reflectance = ``albedo_scale`` × PS albedo (1 when the lights are calibrated in radiance).
    max_window_px : int
        Largest window radius in pixels; above it the gather runs on a block-averaged grid.
    """

    window_mm: float = 2.0
    iterations: int = 5
    tolerance: float = 1e-3
    combine: str = "lowest_albedo"
    albedo_scale: float = 1.0
    max_window_px: int = 32

    def __post_init__(self):
        for name in ("window_mm", "tolerance", "albedo_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise InterreflectionError(f"{name} must be a number > 0, got {v!r}")
        for name, lo in (("iterations", 1), ("max_window_px", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise InterreflectionError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.combine not in COMBINE:
            raise InterreflectionError(f"combine must be one of {', '.join(COMBINE)}, got {self.combine!r}")


def _offsets(radius_px: float) -> list[tuple[int, int]]:
    r = int(np.floor(radius_px))
    return [(dr, dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1)
            if 0 < dr * dr + dc * dc <= radius_px * radius_px]


def _mirror_pad(a: np.ndarray, n: int, odd: int | None = None) -> np.ndarray:
    """Mirror-extend an (H, W) array by n pixels; ``odd`` = 1 (0) flips the sign in the column (row)
    extensions: the slope across a mirror line changes sign."""
    out = np.pad(a, n, mode="symmetric")
    if odd == 1:
        out[:, :n] *= -1
        out[:, -n:] *= -1
    elif odd == 0:
        out[:n] *= -1
        out[-n:] *= -1
    return out


def bounce_field(z, p, q, B, *, pixel_size_mm: float, window_mm: float, horizon_samples: int = 6) -> np.ndarray:
    """The light a height field's facets receive from their neighbours: ``F(x) = Σ_y K(x, y) B(y) dA_y``.

    Parameters
    ----------
    z : (H, W) array_like
        Height (mm), row 0 at the top.
    p, q : (H, W) array_like
        Slopes ``∂z/∂x`` (x right), ``∂z/∂y`` (y up): the facets' normals ``(−p, −q, 1)/‖·‖``.
    B : (H, W, k) array_like
        What each facet sends (radiance, or PS scaled normals: one component per light axis).
    pixel_size_mm, window_mm : float
        Pixel side and the radius of the gather (mm).
    horizon_samples : int
        Largest number of points along a segment where the visibility is tested (evenly spaced; every grid
        step for shorter segments).

    Returns
    -------
    (H, W, k) float32 ndarray
        Multiply by ``ρ(x)/π`` for the interreflected radiance (Lambertian).
    """
    z, p, q = (np.asarray(a, np.float32) for a in (z, p, q))
    B = np.asarray(B, np.float32)
    h = float(pixel_size_mm)
    offs = _offsets(window_mm / h)
    H, W = z.shape
    n = max((max(abs(a), abs(b)) for a, b in offs), default=1)
    zp, pp, qp = _mirror_pad(z, n), _mirror_pad(p, n, odd=1), _mirror_pad(q, n, odd=0)
    Bp = np.stack([_mirror_pad(B[..., k], n, odd={0: 1, 1: 0}.get(k)) for k in range(B.shape[-1])], -1)
    # a grid sample lies ≤ ½ pixel from the segment in each axis: tolerate the height that offset makes
    tol = 0.5 * h * (np.abs(pp) + np.abs(qp))
    z0, p0, q0 = z, p, q
    Wp = W + 2 * n
    base = ((np.arange(H)[:, None] + n) * Wp + np.arange(W) + n).ravel()      # centre pixels in the padded grid
    zf, tolf, Bf = zp.ravel(), tol.ravel(), Bp.reshape(-1, B.shape[-1])
    F = np.zeros((H * W, B.shape[-1]), np.float32)

    def at(a, dr, dc):
        return a[n + dr:n + dr + H, n + dc:n + dc + W]

    for dr, dc in offs:
        dx, dy = dc * h, -dr * h                         # y up, rows down
        dz = at(zp, dr, dc) - z0
        a = dz - p0 * dx - q0 * dy                        # ‖n_x‖·n_x·(y − x)
        b = at(pp, dr, dc) * dx + at(qp, dr, dc) * dy - dz    # ‖n_y‖·n_y·(x − y)
        w = (np.maximum(a, 0) * np.maximum(b, 0)).ravel()
        i = np.flatnonzero(w)                             # facets facing each other: the few in concavities
        if not i.size:
            continue
        w, dz, bi = w[i], dz.ravel()[i], base[i]
        m = max(abs(dr), abs(dc))
        steps = min(m, horizon_samples + 1)
        for k in range(1, steps):                          # horizon: the segment stays above the surface
            t = k / steps
            j = bi + round(t * dr) * Wp + round(t * dc)
            w *= (zf[bi] + t * dz) >= zf[j] - tolf[j]
        r2 = dx * dx + dy * dy + dz * dz
        # dA_y = h²·‖n_y‖ and n_y = (−p, −q, 1)/‖n_y‖: the ‖·‖ cancel; n_x's norm divides once
        F[i] += (w * (h * h) / (r2 * r2))[:, None] * Bf[bi + dr * Wp + dc]
    F = F.reshape(B.shape)
    return F / np.sqrt(1 + p0 * p0 + q0 * q0)[..., None]


def _gather(z, p, q, B, ps, params: NayarParams) -> np.ndarray:
    """``bounce_field`` at full resolution, or on a grid block-averaged so that the window fits
    ``max_window_px`` (the correction then upsampled bilinearly)."""
    f = int(np.ceil(params.window_mm / ps / params.max_window_px))
    if f <= 1:
        return bounce_field(z, p, q, B, pixel_size_mm=ps, window_mm=params.window_mm)
    H, W = z.shape
    Hc, Wc = -(-H // f), -(-W // f)

    def down(a):
        a = np.pad(a, [(0, Hc * f - H), (0, Wc * f - W)] + [(0, 0)] * (a.ndim - 2), mode="edge")
        return a.reshape(Hc, f, Wc, f, *a.shape[2:]).mean(axis=(1, 3))

    Fc = bounce_field(down(z), down(p), down(q), down(B), pixel_size_mm=ps * f, window_mm=params.window_mm)
    rows, cols = np.meshgrid((np.arange(H) + 0.5) / f - 0.5, (np.arange(W) + 0.5) / f - 0.5, indexing="ij")
    return np.stack([ndimage.map_coordinates(Fc[..., k], [rows, cols], order=1, mode="nearest")
                     for k in range(Fc.shape[-1])], -1).astype(np.float32)


def _correct_channel(p, q, a, valid, ps, integrator, params: NayarParams):
    """One channel: returns corrected (p, q, ρ map, height, rounds, last change)."""
    norm = np.sqrt(1 + p * p + q * q)
    a = np.where(valid & np.isfinite(a), a, 0).astype(np.float32) * np.float32(params.albedo_scale)
    B = (a / norm)[..., None] * np.stack([-p, -q, np.ones_like(p)], -1)        # observed scaled normal, fixed
    rho, pc, qc = a, p, q
    z = integrate(pc, qc, method=integrator, mask=valid, pixel_size_mm=ps)
    change, k = np.inf, 0
    for k in range(1, params.iterations + 1):
        F = _gather(np.where(valid, z, 0), pc, qc, B, ps, params)
        b = B - (rho / np.float32(np.pi))[..., None] * F
        bz, bn = b[..., 2], np.linalg.norm(b, axis=-1)
        # the model holds where it leaves a normal facing the camera and ≥ 20 % of the light: else keep PS's
        ok = valid & (bz > 0.1 * bn) & (bn >= 0.2 * a)
        pn = np.where(ok, -b[..., 0] / np.where(ok, bz, 1), p).astype(np.float32)
        qn = np.where(ok, -b[..., 1] / np.where(ok, bz, 1), q).astype(np.float32)
        change = float(np.sqrt(np.mean(((pn - pc) ** 2 + (qn - qc) ** 2)[valid])))
        pc, qc = pn, qn
        rho = np.where(ok, bn, a).astype(np.float32)
        z = integrate(pc, qc, method=integrator, mask=valid, pixel_size_mm=ps)
        if change < params.tolerance:
            break
    return pc, qc, rho, z, k, change


def nayar1991(g: dict, *, valid, pixel_size_mm, integrator, params: NayarParams, albedo=None, **_) -> tuple:
    """Corrected height, gradients, acted mask and diagnostics (the dispatcher's method signature)."""
    if albedo is None or any(c not in albedo for c in CHANNELS):
        raise InterreflectionError("nayar1991 needs the PS albedo of red, green and blue (albedo= per channel "
                                   "(H, W) maps; a reconstruction folder has them in <channel>/albedo.tif)")
    rho0 = channel_albedos(albedo, valid)
    ref = min(CHANNELS, key=rho0.get)
    if max(rho0.values()) * params.albedo_scale > 1:
        # not a reflectance (e.g. camera counts): the model's bounce ρ·F would be meaningless, and it diverges
        p, q = g[ref]
        z = integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
        return z, p, q, np.zeros_like(valid), {
            "reference_channel": ref, "albedo_before": rho0,
            "skipped": f"PS albedo × albedo_scale up to {max(rho0.values()) * params.albedo_scale:.3g} is not a "
                       "reflectance (> 1): no correction; set albedo_scale = reflectance / PS albedo (white "
                       "reference)"}
    out, diag = {}, {"rounds": {}, "last_change": {}, "albedo_before": rho0, "albedo_after": {}}
    for c in CHANNELS:
        p, q, rho, z, k, change = _correct_channel(*g[c], albedo[c], valid, pixel_size_mm, integrator, params)
        out[c] = (p, q, z)
        diag["rounds"][c], diag["last_change"][c] = k, change
        diag["albedo_after"][c] = float(np.median(rho[valid]))
    if params.combine == "mean":
        p = np.mean([out[c][0] for c in CHANNELS], axis=0).astype(np.float32)
        q = np.mean([out[c][1] for c in CHANNELS], axis=0).astype(np.float32)
        z = integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
    else:
        ref = ref if params.combine == "lowest_albedo" else params.combine
        p, q, z = out[ref]
    acted = acted_mask(np.hypot(p - g[ref][0], q - g[ref][1]), valid)
    # the corrected channels should agree: their spread is the model's own check
    spread = {c: float(np.sqrt(np.mean(((out[c][0] - p) ** 2 + (out[c][1] - q) ** 2)[valid]))) for c in CHANNELS}
    diag.update(reference_channel=ref, channel_spread=spread)
    return z, p, q, acted, diag
