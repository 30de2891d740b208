"""Renders under near point LEDs (1/r² falloff, emission profile) with ground truth: the near-light test bench.

Public objects
--------------
curved_wrinkled_patch  a curved, wrinkled skin height field (mm) from the package's surface generator.
render_near_light      Lambertian images of a height field lit by LEDs at finite distance → Acquisition.
render_chrome_sphere   a chrome sphere under near LEDs (the LED calibration's target) and its mask.
plane_height           a flat (optionally tilted) target's height map, rendered by ``render_near_light``.

The shading is computed here from the true surface points and normals, independently of the solver
(:mod:`napari_skinps.reconstruction.near_light`): brightness ``ρ Φ max(0, n_s·(−ŝ))^µ max(0, n·ŝ) / |S − P|²``
(Quéau et al. 2018, :doi:`10.1007/s10851-017-0761-1`, eq. 2.8), no cast shadows, no interreflection, no noise
(unless ``noise_sigma``). Frame: camera frame, mm, origin at the patch centre, orthographic camera; the true
height has zero mean (the working plane is the patch's mean height, the solver's convention).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from .errors import SyntheticError
from .rendering import DEFAULT_ALBEDO, normals_from_height
from .skin_surface import skin_height_field

__all__ = ["curved_wrinkled_patch", "plane_height", "render_chrome_sphere", "render_near_light"]


def curved_wrinkled_patch(size_px: int = 256, *, field_mm: float = 20.0, form_radius_mm=(40.0, 80.0),
                          n_wrinkles: int = 2, seed: int = 3) -> np.ndarray:
    """(size, size) float32 height (mm, zero mean): a skin patch on a convex form of radii ``form_radius_mm``."""
    surf = skin_height_field((size_px, size_px), pixel_size_mm=field_mm / size_px, seed=seed,
                             form_radius_mm=tuple(form_radius_mm), n_wrinkles=n_wrinkles)
    h = surf.height_mm.astype(np.float64)
    return (h - h.mean()).astype(np.float32)


def render_near_light(height_mm, *, pixel_size_mm: float, leds, albedo: dict | None = None,
                      channels=("red", "green", "blue"), noise_sigma: float = 0.0, seed: int = 0) -> Acquisition:
    """Render float32 images of ``height_mm`` under ``leds`` (sequence of ``LED``: position, direction, µ, Φ).

    ``light_dirs`` of the acquisition are the unit vectors from the patch centre toward each LED (what a
    directional reconstruction assumes); the LEDs themselves are in ``metadata.extra["near_light_leds"]``.
    """
    h = np.asarray(height_mm, dtype=np.float64)
    if h.ndim != 2:
        raise SyntheticError(f"height_mm must be (H, W), got shape {h.shape}")
    ps = float(pixel_size_mm)
    H, W = h.shape
    cols, rows = np.meshgrid(np.arange(W), np.arange(H))
    P = np.stack([(cols - (W - 1) / 2) * ps, ((H - 1) / 2 - rows) * ps, h], axis=-1)  # true surface points
    normals = normals_from_height(h, ps).astype(np.float64)
    alb = {c: float((albedo or DEFAULT_ALBEDO).get(c, 0.4)) for c in channels}
    images = np.empty((len(leds), H, W, len(channels)), np.float32)
    for k, led in enumerate(leds):  # one light at a time: whole-image array operations
        v = np.asarray(led.position_mm, dtype=np.float64) - P
        r = np.linalg.norm(v, axis=-1)
        v /= r[..., None]
        profile = np.maximum(-(v @ np.asarray(led.direction, dtype=np.float64)), 0) ** led.mu
        shade = np.maximum(np.einsum("hwj,hwj->hw", normals, v), 0) * profile / r ** 2
        for i, c in enumerate(channels):
            images[k, ..., i] = alb[c] * led.intensity[("red", "green", "blue").index(c)] * shade
    if noise_sigma:
        images += np.random.default_rng(seed).normal(0, noise_sigma, images.shape).astype(np.float32)
        np.maximum(images, 0, out=images)
    dirs = np.array([led.position_mm for led in leds], dtype=np.float64)
    rows_txt = [[*led.position_mm, *led.direction, led.mu] for led in leds]  # leds.txt columns
    md = dataclasses.replace(AcquisitionMetadata(), device="napari-skinps near-light renderer",
                             source="render_near_light", extra={"near_light_leds": rows_txt})
    return Acquisition(images=images, channels=tuple(channels), light_dirs=dirs / np.linalg.norm(dirs, axis=1)[:, None],
                       pixel_size_mm=ps, metadata=md,
                       ground_truth=GroundTruth(normals=normals.astype(np.float32), height_mm=h.astype(np.float32)))


def render_chrome_sphere(leds, *, centre_mm, radius_mm: float, shape, pixel_size_mm: float,
                         shininess: float = 2000.0, supersample: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(K, H, W) float32 images of a chrome (near-mirror) sphere under ``leds`` and its (H, W) coverage mask.

    Orthographic camera (module frame): the sphere's visible point under pixel ``(x, y)`` is ``C + R n``; its
    mirror direction ``r = 2 n_z n − v`` and the direction ``ŝ`` from that point to the LED give the radiance
    ``Φ / |s|² · max(0, r·ŝ)^shininess`` (a Phong lobe around the mirror direction: a finite highlight, as a
    real ball's blurred by its polish and the LED's size; the default 2000, half width at half maximum 1.5°, is a
    polished ball under a ~3 mm die at 60 mm), plus 0.2 % of Φ/|s|² as a faint diffuse floor.
    Each pixel is the mean of ``supersample²`` sub-pixel samples (anti-aliased rim and highlight).
    """
    h, w = (int(s) for s in shape)
    ps, ss = float(pixel_size_mm), int(supersample)
    c = np.asarray(centre_mm, dtype=np.float64)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    cols = (np.arange(w)[:, None] + off[None]).ravel()
    rows = (np.arange(h)[:, None] + off[None]).ravel()
    X, Y = np.meshgrid((cols - (w - 1) / 2) * ps, ((h - 1) / 2 - rows) * ps)
    u, v = (X - c[0]) / radius_mm, (Y - c[1]) / radius_mm
    inside = u * u + v * v < 1
    n = np.stack([u, v, np.sqrt(np.clip(1 - u * u - v * v, 0, None))], axis=-1)[inside]
    P = c + radius_mm * n
    r = 2 * n[:, 2:3] * n - np.array([0.0, 0.0, 1.0])
    images = np.zeros((len(leds), h, w), np.float32)
    for k, led in enumerate(leds):
        s = np.asarray(led.position_mm) - P
        d2 = np.einsum("nj,nj->n", s, s)
        cos = np.einsum("nj,nj->n", r, s) / np.sqrt(d2)
        full = np.zeros(X.shape)
        full[inside] = float(np.mean(led.intensity)) / d2 * (np.maximum(cos, 0) ** shininess + 0.002)
        images[k] = full.reshape(h, ss, w, ss).mean(axis=(1, 3))
    return images, inside.reshape(h, ss, w, ss).mean(axis=(1, 3)).astype(np.float32)


def plane_height(shape, *, pixel_size_mm: float, height_mm: float = 0.0, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(H, W) height (mm) of a flat target through ``(0, 0, height_mm)`` with ``normal``, for
    :func:`render_near_light` (a plane's finite-difference normals are exact)."""
    h, w = (int(s) for s in shape)
    nx, ny, nz = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    X, Y = np.meshgrid((np.arange(w) - (w - 1) / 2) * pixel_size_mm, ((h - 1) / 2 - np.arange(h)) * pixel_size_mm)
    return height_mm - (nx * X + ny * Y) / nz
