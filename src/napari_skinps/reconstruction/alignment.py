"""Motion compensation: register every frame to a reference frame before photometric stereo.

The frames of a sequential capture differ by their lighting, so their intensities cannot be compared directly.
To first order in the slopes a Lambertian frame is ``I_k ≈ ρ (l_z − l_k,xy · ∇z)``: the relief appears as a
directional derivative of the height whose sign, per spatial frequency ``f``, is ``sign(l_k,xy · f)`` — opposite
lights show inverted relief, orthogonal lights different halves of the spectrum. The cross-power spectrum
``F_ref F_k*`` of two frames is therefore real up to the shift's phase ``e^{2πi f·t}`` with a sign that changes
from frequency to frequency (the albedo texture, common to every frame, adds a positive part). Squaring the
normalised cross-power spectrum removes that sign: its inverse transform peaks at ``−2t`` whatever the lights,
without knowing them ("phase-doubled" phase correlation; phase correlation: Kuglin & Hines 1975; a sign-
ambiguous cross spectrum squared, as in the orientation-doubling of Knutsson's tensor methods).

Registration of frame ``k`` (:mod:`.motion_estimation`; log images, so albedo and intensity changes are additive):

1. coarse shift: the phase-doubled correlation of the whole frames (Hann-windowed, band-passed);
2. shift + rotation: the phase-doubled correlation of up to 6 × 6 tiles gives one subpixel displacement per
   tile (3-point Gaussian peak fit); tiles without a clear peak (peak-to-sidelobe ratio < :data:`MIN_PSR`) are
   left out; a Euclidean motion (shift + small rotation about the image centre) is fitted to the others by
   Tukey-reweighted least squares; the frame is warped by the estimate and the residual measured again;
3. where the tiles found no texture (a smooth ball), the object's outline against a dark background
   (:mod:`.silhouette_motion`), applied when it shows more motion than its own error;
4. registration ↔ PS (``refine``; automatic with 6 frames or more when a frame's tiles disagree or found no
   texture): each frame against its rendering from the other frames' Lambertian PS under its own light, which
   removes the lighting difference.

The frames are then warped with :func:`cv2.warpAffine` (bicubic), each frame's light direction is rotated by
its rotation (the normals of a rotated surface rotate with it, ``n_k·l = n·R(−θ) l``) and the mask keeps the
pixels every frame sees. When the capture record says each channel was its own exposure (the rig's sequential
colours: 4 lights × R, G, B = 12 frames), each (image, channel) is registered and warped on its own. Motion larger than :data:`MAX_SHIFT_FRACTION` of the smaller image side or
:data:`MAX_ROTATION_DEG` is refused (:class:`AlignmentError`). A frame on which fewer than
:data:`MIN_TILE_FRACTION` of the tiles agree and whose outline shows no motion beyond its error is left in
place and reported as not measured. What is not corrected: non-rigid motion (skin stretching, a frown), motion
within a frame (blur), out-of-plane tilt and scale changes, and the change of a near LED's position relative to the moved patch
(docs/motion.md).

Public objects
--------------
FrameMotion          the motion of one frame relative to the reference: dx, dy (px, y up), rotation, quality.
AlignmentResult      every frame's motion, the reference, the pixels seen by all frames; ``report()``.
AlignmentError       motion too large to correct.
registration_frames  the (K, H, W) linear images registration works on (channels summed).
estimate_motion      the motion of every frame relative to the reference.
warp_frames          images and mask moved into the reference frame.
align_acquisition    estimate + warp an acquisition (what ``reconstruct(..., align=True)`` runs).
alignment_summary    one line on the motion of a report (CLI output, the dock's results).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from .motion_estimation import (MAX_ROTATION_DEG, MAX_SHIFT_FRACTION, MIN_PSR, MIN_TILE_FRACTION, AlignmentError,
                                FrameMotion, _matrix, estimate_motion)

__all__ = ["MAX_ROTATION_DEG", "MAX_SHIFT_FRACTION", "MIN_PSR", "MIN_TILE_FRACTION", "AlignmentError", "AlignmentResult",
           "FrameMotion", "align_acquisition", "alignment_summary", "estimate_motion", "registration_frames",
           "warp_frames"]


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """The motion of every frame, the reference and the pixels all aligned frames see."""

    motions: tuple[FrameMotion, ...]
    reference: int
    valid: np.ndarray
    seconds: float = 0.0
    #: per frame (image, channel) when each channel was its own exposure (sequential colours), else None
    frame_images: tuple | None = None

    def report(self) -> dict:
        """The ``report.json`` entry: reference, limits and per-frame motion."""
        frames = [m.as_dict() for m in self.motions]
        for f, (image, channel) in zip(frames, self.frame_images or ()):
            f.update(image=image, channel=channel)
        return {"reference_frame": self.reference, "frames": frames,
                "max_shift_fraction": MAX_SHIFT_FRACTION, "max_rotation_deg": MAX_ROTATION_DEG,
                "valid_pixels": int(self.valid.sum()), "seconds": round(self.seconds, 4)}


# ----------------------------------------------------------------------------------- representation
def registration_frames(acq) -> np.ndarray:
    """(K, H, W) float32 linear images registration works on: the channels summed (every channel moved
    together), each divided by its light's intensity when the acquisition has them."""
    # a scale does not move a correlation peak or an outline, but the registration ↔ PS rendering compares
    # frames with each other: equal light intensities (DiLiGenT's differ by up to 3×)
    raw, li = acq.images, acq.light_intensities
    if li is None:
        out = raw[..., 0].astype(np.float32)
        for c in range(1, raw.shape[-1]):
            out += raw[..., c]
        return out
    scale = (1.0 / li).astype(np.float32)  # (K, C)
    out = raw[..., 0] * scale[:, 0, None, None]
    for c in range(1, raw.shape[-1]):
        out += raw[..., c] * scale[:, c, None, None]
    return out


# ----------------------------------------------------------------------------------- warping
def warp_frames(images, motions, *, mask=None, border_px: int = 2):
    """Images moved into the reference frame and the pixels every frame sees.

    Parameters
    ----------
    images : (K, H, W, C) array_like
    motions : sequence of FrameMotion (or (dx_px, dy_px, rotation_deg) rows), one per frame
    mask : (H, W) bool array_like, optional
        The reference frame's mask, combined with the coverage.
    border_px : int
        Pixels dropped inside the coverage's edge (the bicubic kernel's reach).

    Returns
    -------
    warped : (K, H, W, C) float32 ndarray
    valid : (H, W) bool ndarray
    """
    imgs = np.asarray(images)
    K, H, W = imgs.shape[:3]
    centre = ((W - 1) / 2, (H - 1) / 2)
    out = np.empty(imgs.shape, np.float32)
    valid = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool).copy()
    for k, m in enumerate(motions):
        dx, dy, rot = (m.dx_px, m.dy_px, m.rotation_deg) if isinstance(m, FrameMotion) else m
        M = _matrix(dx, -dy, rot, centre)[:2]
        src = imgs[k].astype(np.float32, copy=False)
        if dx == 0 and dy == 0 and rot == 0:
            out[k] = src
            continue
        w = cv2.warpAffine(src, M, (W, H), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_REPLICATE)
        out[k] = w.reshape(out[k].shape)
        # the frame's footprint in the reference: its corners mapped back (a convex quadrilateral)
        corners = np.array([[0, 0, 1], [W - 1, 0, 1], [W - 1, H - 1, 1], [0, H - 1, 1]], np.float64)
        inside = (np.linalg.inv(_matrix(dx, -dy, rot, centre)) @ corners.T)[:2].T
        seen = cv2.fillConvexPoly(np.zeros((H, W), np.uint8), np.round(inside * 16).astype(np.int32), 1,
                                  lineType=cv2.LINE_8, shift=4)
        valid &= seen > 0
    if border_px and not valid.all():
        valid = cv2.erode(valid.astype(np.uint8), np.ones((2 * border_px + 1,) * 2, np.uint8),
                          borderType=cv2.BORDER_REPLICATE).astype(bool)
    return out, valid


def _rotated_lights(light_dirs: np.ndarray, motions) -> np.ndarray:
    """Each frame's light in the reference pose of the surface: ``R_z(−θ_k) l_k`` (the normals of a rotated
    surface rotate with it, so ``n_k · l = n · R(−θ) l``)."""
    out = np.array(light_dirs, dtype=np.float64, copy=True)
    for k, m in enumerate(motions):
        a = np.deg2rad(-m.rotation_deg)
        x, y = out[k, 0], out[k, 1]
        out[k, 0], out[k, 1] = np.cos(a) * x - np.sin(a) * y, np.sin(a) * x + np.cos(a) * y
    return out


def alignment_summary(report: dict | None) -> str:
    """One line on how far the frames moved (the CLI's output, the dock's results); "" without alignment."""
    if not report:
        return ""
    frames = [f for f in report["frames"] if f["frame"] != report["reference_frame"]]
    if not frames:
        return "aligned: one frame only"
    shift = max(np.hypot(f["dx_px"], f["dy_px"]) for f in frames)
    rot = max(abs(f["rotation_deg"]) for f in frames)
    quality = min(f["quality"] for f in frames)
    unmeasured = [f["frame"] for f in frames if not f.get("measured", True)]
    text = (f"aligned {len(frames)} frames to frame {report['reference_frame']}: largest shift {shift:.2f} px, "
            f"largest rotation {rot:.2f}°, lowest quality {quality:.2f}")
    outline = sum(f.get("method") == "silhouette" and f.get("measured", True) for f in frames)
    if outline:
        text += f"; {outline} frame(s) measured from the object's outline"
    if unmeasured:
        text += (f"; {len(unmeasured)} frame(s) without enough texture to measure left in place "
                 f"({', '.join(map(str, unmeasured[:8]))}{' …' if len(unmeasured) > 8 else ''})")
    return text


def align_acquisition(acq, *, reference: int = 0, **options):
    """Register every frame of ``acq`` to frame ``reference`` and return the aligned acquisition.

    Parameters
    ----------
    acq : Acquisition
    reference : int
    **options
        Passed to :func:`estimate_motion` (``tile``, ``iterations``, ``refine``, ``band_cycles_px``).

    Returns
    -------
    aligned : Acquisition
        float32 images in the raw scale (the saturation level kept, so saturated pixels stay rejected), the
        lights rotated with each frame, the mask of the pixels every frame sees (∧ the acquisition's mask).
    result : AlignmentResult

    Raises
    ------
    AlignmentError
        See :func:`estimate_motion`; also when no pixel is seen by every frame.
    """
    t0 = time.perf_counter()
    from .multiplex import is_multiplexed

    multiplexed = is_multiplexed(acq)
    order = None if multiplexed else _exposure_order(acq)
    K, H, W, C = acq.images.shape
    if order is None:  # one exposure per image: its channels moved together
        frames, images = registration_frames(acq), acq.images
        # one light per frame (not multiplexed, not parallel + crossed images): registration ↔ PS applies
        single = not multiplexed and len(set(acq.polariser or ("none",))) == 1
        lights = acq.light_dirs if single else None
    else:  # each (image, channel) its own exposure: register and warp each one, in capture order
        images = np.moveaxis(acq.images, -1, 1)[tuple(np.array(order).T)][..., None]  # (K·C, H, W, 1)
        frames, lights = images[..., 0].astype(np.float32), None
    motions = estimate_motion(frames, reference=reference, mask=acq.mask, light_dirs=lights, **options)
    warped, valid = warp_frames(images, motions, mask=acq.mask)
    if not valid.any():
        raise AlignmentError("no pixel is seen by every aligned frame")
    if order is not None:  # back to (K, H, W, C); each image's light turned by its channels' mean rotation
        out = np.empty((K, C, H, W), np.float32)
        out[tuple(np.array(order).T)] = warped[..., 0]
        warped = np.moveaxis(out, 1, -1)
        rot = np.zeros(K)
        for (k, _), m in zip(order, motions):
            rot[k] += m.rotation_deg / C
        per_image = [FrameMotion(k, 0.0, 0.0, float(r), 1.0, 0.0, 0) for k, r in enumerate(rot)]
    # a multiplexed frame holds several lights: one light's images come from several frames (not rotated)
    new_lights = acq.light_dirs if multiplexed else _rotated_lights(acq.light_dirs,
                                                                    motions if order is None else per_image)
    aligned = acq.replace(images=warped, light_dirs=new_lights, mask=valid, saturation_level=acq.saturation_level)
    labels = None if order is None else tuple((int(k), acq.channels[c]) for k, c in order)
    return aligned, AlignmentResult(motions, reference % len(frames), valid, time.perf_counter() - t0, labels)


def _exposure_order(acq):
    """[(image, channel index)] in capture order when the capture record says each channel of each image was its
    own exposure (the rig lights one LED colour at a time: 4 lights × R, G, B = 12 frames), else None."""
    taken = (acq.metadata.extra.get("capture") or {}).get("taken")
    if not isinstance(taken, list) or len(taken) != acq.n_lights * len(acq.channels) or len(acq.channels) < 2:
        return None
    try:
        order = [(int(k), acq.channels.index(c)) for k, c in taken]
    except (TypeError, ValueError):
        return None
    return order if len(set(order)) == len(order) and all(0 <= k < acq.n_lights for k, _ in order) else None
