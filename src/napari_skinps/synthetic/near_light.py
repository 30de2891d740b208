"""Renders under near point LEDs (1/r² falloff, emission profile) with ground truth: the near-light test bench.

Public objects
--------------
curved_wrinkled_patch  a curved, wrinkled skin height field (mm) from the package's surface generator.
render_near_light      Lambertian images of a height field lit by LEDs at finite distance → Acquisition.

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

__all__ = ["curved_wrinkled_patch", "render_near_light"]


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
