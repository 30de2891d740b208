"""Rigid in-plane motion of the skin between frames: a motion model, moved surfaces, moving acquisitions.

In vivo the subject moves during the ~0.6 s sequence (thesis §2.5.6), so each light's frame sees the surface at
another position. The truth here moves the HEIGHT map and renders each frame from its moved surface, so the
shading of every frame is physically consistent (the normals rotate with the surface; cast shadows and
interreflection are those of the moved surface).

Motion convention (one row per frame, ``(dx_px, dy_px, rotation_deg)``): the project frame, x right (columns),
y up (rows decreasing), rotation counter-clockwise as displayed (from +x toward +y) about the image centre
``((W − 1)/2, (H − 1)/2)``. A surface point at ``p`` (relative to the centre) in the rest pose is at
``R(θ) p + (dx, dy)`` in the moved pose.

This module is independent of the aligner (:mod:`napari_skinps.reconstruction.alignment`): it warps with
scipy's spline interpolation, the aligner with OpenCV, so a convention error is not shared by the truth.

Public objects
--------------
MotionModel       drift + tremor + breathing + sway rotation, amplitudes configurable, seeded.
motion_track      (n, 3) rows (dx_px, dy_px, rotation_deg) of the surface at each frame time.
relative_motion   the rows relative to one reference frame (what an aligner estimates).
move_surface      the height map of the rigidly moved surface.
render_moving     an acquisition whose light ``k`` frame is rendered from the surface in pose ``k``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..acquisition import Acquisition, GroundTruth
from .errors import SyntheticError
from .rendering import normals_from_height, render_height_field

__all__ = ["MotionModel", "motion_track", "move_surface", "relative_motion", "render_moving"]


@dataclass(frozen=True)
class MotionModel:
    """In-plane rigid motion of the skin during a capture (pixels, seconds, degrees).

    Parameters
    ----------
    drift_px_per_s : float or (float, float)
        Steady drift: a speed (px/s) along a direction drawn from ``seed``, or a velocity ``(vx, vy)``
        (x right, y up).
    tremor_px : float
        Physiological tremor: an independent Gaussian displacement per frame, standard deviation per axis (px).
    breathing_px, breathing_hz : float
        Breathing: a sinusoidal displacement of amplitude ``breathing_px`` along y (the forehead rises and
        falls), frequency ``breathing_hz`` (0.25 Hz = 15 breaths a minute), phase drawn from ``seed``.
    rotation_deg : float
        Maximum rotation: a slow sway ``rotation_deg · sin(2π rotation_hz t + φ)`` (``φ`` from ``seed``).
    rotation_hz : float
        Frequency of the sway.
    seed : int
        Seed of the drift direction, the phases and the tremor.
    """

    drift_px_per_s: float | tuple[float, float] = 0.0
    tremor_px: float = 0.0
    breathing_px: float = 0.0
    breathing_hz: float = 0.25
    rotation_deg: float = 0.0
    rotation_hz: float = 0.2
    seed: int = 0

    def __post_init__(self):
        drift = np.atleast_1d(np.asarray(self.drift_px_per_s, dtype=np.float64))
        if drift.shape not in ((1,), (2,)) or not np.all(np.isfinite(drift)):
            raise SyntheticError(f"drift_px_per_s must be a speed or (vx, vy), got {self.drift_px_per_s!r}")
        for name in ("tremor_px", "breathing_px", "breathing_hz", "rotation_deg", "rotation_hz"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise SyntheticError(f"MotionModel.{name} must be finite and >= 0, got {value}")


def motion_track(times_s, model: MotionModel) -> np.ndarray:
    """Pose of the surface at each frame time.

    Parameters
    ----------
    times_s : (n,) array_like
        Frame times (s), e.g. the capture's timestamps.
    model : MotionModel

    Returns
    -------
    (n, 3) float64 ndarray
        Rows ``(dx_px, dy_px, rotation_deg)`` relative to the rest pose (module docstring for the convention).
    """
    t = np.asarray(times_s, dtype=np.float64).ravel()
    if not np.all(np.isfinite(t)):
        raise SyntheticError("times_s must be finite")
    rng = np.random.default_rng(np.random.SeedSequence([int(model.seed), 0x30710]))
    angle, phase_b, phase_r = rng.uniform(0.0, 2 * np.pi, 3)
    drift = np.atleast_1d(np.asarray(model.drift_px_per_s, dtype=np.float64))
    velocity = drift[0] * np.array([np.cos(angle), np.sin(angle)]) if drift.size == 1 else drift
    tremor = rng.standard_normal((t.size, 2)) * model.tremor_px
    xy = t[:, None] * velocity + tremor
    xy[:, 1] += model.breathing_px * np.sin(2 * np.pi * model.breathing_hz * t + phase_b)
    rot = model.rotation_deg * np.sin(2 * np.pi * model.rotation_hz * t + phase_r)
    return np.column_stack([xy, rot])


def _rotation(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def relative_motion(track, reference: int = 0) -> np.ndarray:
    """The rows of ``track`` relative to frame ``reference``: where a point of the reference frame is in each.

    With the poses ``P_k(p) = R_k p + t_k``, frame ``k`` relative to the reference is ``P_k ∘ P_ref⁻¹``:
    rotation ``θ_k − θ_ref`` and shift ``t_k − R(θ_k − θ_ref) t_ref``.
    """
    tr = np.atleast_2d(np.asarray(track, dtype=np.float64))
    if tr.ndim != 2 or tr.shape[1] != 3 or not -len(tr) <= reference < len(tr):
        raise SyntheticError(f"track must be (n, 3) and reference one of its rows, got {tr.shape}, {reference}")
    ref = tr[reference]
    out = np.empty_like(tr)
    out[:, 2] = tr[:, 2] - ref[2]
    for k, row in enumerate(tr):
        out[k, :2] = row[:2] - _rotation(out[k, 2]) @ ref[:2]
    return out


def move_surface(height_mm, motion_row, *, pixel_size_mm: float | None = None, order: int = 3,
                 mode: str = "nearest") -> np.ndarray:
    """The height map of the surface moved rigidly by ``motion_row`` (rotation about the centre, then shift).

    Parameters
    ----------
    height_mm : (H, W) array_like
        Surface in its rest pose (mm; the values are not changed by an in-plane motion, only moved).
    motion_row : (3,) array_like
        ``(dx_px, dy_px, rotation_deg)`` (module docstring).
    pixel_size_mm : float, optional
        The map's pixel size; only checked (the motion is in pixels).
    order : int
        Spline order of :func:`scipy.ndimage.affine_transform` (3: cubic, accurate for smooth relief).
    mode : str
        How the surface is continued where the moved map sees beyond the given one (``"nearest"``); render a
        larger map and crop (:func:`render_moving`'s ``margin_px``) to avoid using it.

    Returns
    -------
    (H, W) float32 ndarray
        ``h'(p) = h(R(θ)⁻¹ (p − t))`` with ``p`` relative to the image centre.
    """
    h = np.asarray(height_mm, dtype=np.float64)
    row = np.asarray(motion_row, dtype=np.float64).ravel()
    if h.ndim != 2 or row.shape != (3,) or not np.all(np.isfinite(row)):
        raise SyntheticError(f"height_mm must be (H, W) and motion_row (dx_px, dy_px, rotation_deg), got "
                             f"{h.shape} and {np.shape(motion_row)}")
    if pixel_size_mm is not None and not pixel_size_mm > 0:
        raise SyntheticError(f"pixel_size_mm must be > 0, got {pixel_size_mm}")
    H, W = h.shape
    # index offsets (row, col) − centre = S (x, y) with S = [[0, −1], [1, 0]] (y up, rows down); the input index
    # of output index o is S R(−θ) Sᵀ (o − centre − S t) + centre
    S = np.array([[0.0, -1.0], [1.0, 0.0]])
    centre = np.array([(H - 1) / 2, (W - 1) / 2])
    shift_rc = S @ row[:2]
    inv = S @ _rotation(-row[2]) @ S.T  # output (row, col) offset → input offset, before the shift is removed
    offset = centre - inv @ (centre + shift_rc)
    out = ndimage.affine_transform(h, inv, offset=offset, order=order, mode=mode)
    return out.astype(np.float32)


def render_moving(height_mm, track, *, pixel_size_mm: float, light_dirs, margin_px: int = 0, reference: int = 0,
                  seed: int = 0, light_intensities=None, **render_options) -> Acquisition:
    """Render a sequential acquisition of a moving surface: frame ``k`` lit by light ``k`` in pose ``track[k]``.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Rest-pose surface (mm), ``margin_px`` larger on each side than the images.
    track : (K, 3) array_like
        Pose per frame (:func:`motion_track` or explicit rows), one per light.
    pixel_size_mm : float
    light_dirs : (K, 3) array_like
        One light per frame.
    margin_px : int
        Border cropped from every rendered frame, so the images never see beyond the given surface (make it
        larger than the motion).
    reference : int
        The frame whose pose the ground truth is given in (what an aligner registers to).
    seed : int
        Noise seed; frame ``k`` uses ``seed + k``.
    light_intensities : (K,) or (K, C) array_like, optional
    **render_options
        Passed to :func:`~napari_skinps.synthetic.rendering.render_height_field` (albedo, channels, effects,
        noise, bit depth, exposure, metadata).

    Returns
    -------
    Acquisition
        ``(K, H − 2m, W − 2m, C)`` images; the ground truth (normals, height) of the surface in pose
        ``track[reference]``; ``metadata.extra["motion"]`` = {"track_dx_dy_rot": rows, "reference": index}.
    """
    h = np.asarray(height_mm, dtype=np.float32)
    tr = np.atleast_2d(np.asarray(track, dtype=np.float64))
    dirs = np.atleast_2d(np.asarray(light_dirs, dtype=np.float64))
    m = int(margin_px)
    if tr.shape != (len(dirs), 3):
        raise SyntheticError(f"track must have one (dx_px, dy_px, rotation_deg) row per light ({len(dirs)}), "
                             f"got shape {tr.shape}")
    if h.ndim != 2 or m < 0 or min(h.shape) - 2 * m < 2:
        raise SyntheticError(f"margin_px = {margin_px} leaves no image of the {h.shape} height map")
    li = None if light_intensities is None else np.asarray(light_intensities, dtype=np.float64)
    crop = (slice(m, h.shape[0] - m), slice(m, h.shape[1] - m))
    frames = []
    for k, row in enumerate(tr):  # one render per frame: its own surface pose
        moved = move_surface(h, row, pixel_size_mm=pixel_size_mm)
        one = render_height_field(moved, pixel_size_mm=pixel_size_mm, light_dirs=dirs[k:k + 1], seed=seed + k,
                                  light_intensities=None if li is None else li[k:k + 1], **render_options)
        frames.append(one.images[0][crop])
    truth = move_surface(h, tr[reference], pixel_size_mm=pixel_size_mm)
    gt = GroundTruth(normals=normals_from_height(truth, pixel_size_mm)[crop], height_mm=truth[crop])
    md = one.metadata
    md = dataclasses.replace(md, extra={**md.extra, "motion": {"track_dx_dy_rot": tr.round(6).tolist(),
                                                               "reference": int(reference)}})
    return one.replace(images=np.stack(frames), light_dirs=dirs, ground_truth=gt, metadata=md,
                       light_intensities=None if li is None else li)
