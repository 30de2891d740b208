"""Motion compensation on REAL photometric-stereo frames moved by known motions (docs/motion.md, "Evidence on real
frames"): each real frame of UW psmImages and DiLiGenT ball is moved by a known Euclidean motion with
``cv2.warpAffine`` (bicubic, rounded back to the camera's integers), so every frame shows the real object under its
real light at a known pose. The truth is the applied motion (matrices built here, not the aligner's), the static
set's own PS normals, the fitted sphere (UW gray) and the true normals (DiLiGenT).

What this does not show: the motion is a rigid image motion (real skin deforms), the light does not move with the
object (it is the same light at every pose), and the moved frames are interpolated once more than a real capture.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from napari_skinps.calibration.sphere import fit_sphere_mask, sphere_normals
from napari_skinps.io import native as io
from napari_skinps.reconstruction.alignment import align_acquisition, alignment_summary
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.validation.metrics import angular_error_deg


def _track(k: int, seed: int = 0) -> np.ndarray:
    """(K, 3) poses (dx px right, dy px up, rotation ° counter-clockwise about the image centre): frame 0 still,
    frames 1–4 the worst corners (±6 px, ±1°), the rest uniform within them."""
    rng = np.random.default_rng(seed)
    track = np.column_stack([rng.uniform(-6, 6, (k, 2)), rng.uniform(-1, 1, k)])
    track[0] = 0
    track[1:5] = [[6, 6, 1], [-6, 6, -1], [6, -6, -1], [-6, -6, 1]]
    return track


def _pose_matrix(row, shape) -> np.ndarray:
    """3×3 map of (col, row) pixel coordinates: a point p about the centre (x right, y up) goes to R p + t."""
    H, W = shape
    cx, cy = (W - 1) / 2, (H - 1) / 2
    a = np.deg2rad(row[2])
    c, s = np.cos(a), np.sin(a)
    # col' − cx = c (col − cx) + s (row − cy) + dx;  row' − cy = −s (col − cx) + c (row − cy) − dy
    return np.array([[c, s, cx - c * cx - s * cy + row[0]], [-s, c, cy + s * cx - c * cy - row[1]], [0, 0, 1]])


def _warp(acq, track, *, back: bool = False):
    """The acquisition with frame k moved to pose ``track[k]`` (``back``: moved back from it, its light turned
    by −θ like a turned surface's normals), rounded to the camera's integer type."""
    K, H, W, _ = acq.images.shape
    top = np.iinfo(acq.images.dtype).max
    flags = cv2.INTER_CUBIC | (cv2.WARP_INVERSE_MAP if back else 0)
    moved = [cv2.warpAffine(acq.images[k].astype(np.float32), _pose_matrix(track[k], (H, W))[:2], (W, H), flags=flags,
                            borderMode=cv2.BORDER_CONSTANT).reshape(acq.images.shape[1:]) for k in range(K)]
    images = np.clip(np.rint(np.stack(moved)), 0, top).astype(acq.images.dtype)
    if not back:
        return acq.replace(images=images)
    a = -np.deg2rad(track[:, 2])
    L = np.array(acq.light_dirs, dtype=float)
    L[:, 0], L[:, 1] = np.cos(a) * L[:, 0] - np.sin(a) * L[:, 1], np.sin(a) * L[:, 0] + np.cos(a) * L[:, 1]
    return acq.replace(images=images, light_dirs=L)


def _motion_errors(motions, track, mask):
    """Largest error (px) of the estimated motion at the object's bounding-box corners and at its centroid."""
    shape = mask.shape
    r, c = np.nonzero(mask)
    box = np.array([[c.min(), r.min(), 1], [c.max(), r.min(), 1], [c.min(), r.max(), 1], [c.max(), r.max(), 1]]).T
    centroid = np.array([c.mean(), r.mean(), 1.0])
    corner, centre = [], []
    for m, t in zip(motions, track):
        diff = _pose_matrix([m.dx_px, m.dy_px, m.rotation_deg], shape) - _pose_matrix(t, shape)
        corner.append(np.hypot(*(diff @ box)[:2]).max())
        centre.append(np.hypot(*(diff @ centroid)[:2]))
    return max(corner), max(centre)


def _ps_errors(sets: dict, truths: dict, mask) -> dict:
    """Mean angular error (°) of each set's grey least-squares PS against each truth, on the pixels all see."""
    normals = {}
    for name, a in sets.items():
        nm = photometric_stereo(a.normalised_stack("grey"), a.light_dirs, mask=a.mask, saturated=a.saturated("grey"),
                                channel="grey")
        normals[name], mask = nm.normals, mask & nm.mask
    return {(name, t): float(np.nanmean(angular_error_deg(n, truth if not isinstance(truth, str) else normals[truth],
                                                          mask)))
            for name, n in normals.items() for t, truth in truths.items()}


def _moved_and_aligned(acq):
    track = _track(acq.n_lights)
    moving = _warp(acq, track)
    aligned, result = align_acquisition(moving)
    sets = {"static": acq, "floor": _warp(moving, track, back=True), "aligned": aligned, "unaligned": moving}
    return track, result, sets


# ----------------------------------------------------------------------------------- UW psmImages
@pytest.mark.parametrize("obj", ["cat", "horse"])
def test_uw_textured_objects_are_aligned_by_their_tiles(shared_data, obj):
    """Measured (docs/motion.md): cat 0.34 px at the object's corners, aligned 0.82° from the static PS where
    moving back by the true motion costs 0.67° (interpolation) and not aligning 20°; horse 0.63 px, 1.55°
    (floor 0.87°, not aligned 20.6°)."""
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / f"{obj}.txt")
    track, result, sets = _moved_and_aligned(acq)
    assert all(m.measured and m.method == "tiles" for m in result.motions)
    corner, _ = _motion_errors(result.motions, track, acq.mask)
    assert corner < 0.9, corner
    err = _ps_errors(sets, {"static": "static"}, acq.mask & result.valid)
    floor, aligned, unaligned = (err[(s, "static")] for s in ("floor", "aligned", "unaligned"))
    assert aligned < floor + 0.9 and unaligned > 15.0, err


def test_uw_gray_sphere_within_the_target_of_the_static_error(shared_data):
    """The matte sphere: the frames the tiles do not measure are fitted to its outline. Measured: 5.20° against
    the fitted sphere, 5.10° static, 11.48° not aligned; the sphere's centre within 1.4 px (a sphere's rotation
    about its centre is not visible in its images, and photometric stereo does not need it)."""
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "gray.txt")
    track, result, sets = _moved_and_aligned(acq)
    assert all(m.measured for m in result.motions)
    _, centre = _motion_errors(result.motions, track, acq.mask)
    assert centre < 2.0, centre
    sphere, _ = sphere_normals(fit_sphere_mask(acq.mask), acq.mask.shape)
    err = _ps_errors(sets, {"sphere": sphere}, acq.mask & result.valid)
    assert err[("aligned", "sphere")] <= err[("static", "sphere")] + 0.2, err  # the target
    assert err[("unaligned", "sphere")] > err[("static", "sphere")] + 3.0, err


# ----------------------------------------------------------------------------------- DiLiGenT ball
def test_diligent_ball_is_aligned_by_its_outline(shared_data):
    """The smooth ball has no texture the tiles lock on: its frames are fitted to its outline. 24 of the 96
    frames, cropped around the ball. Measured (all 96, docs/motion.md): 3.41° against the true normals, 3.07°
    static, 3.28° moved back by the true motion, 3.69° not aligned."""
    acq = io.load_diligent(shared_data / "diligent_ball")
    rows, cols = np.flatnonzero(acq.mask.any(1)), np.flatnonzero(acq.mask.any(0))
    crop = np.s_[rows[0] - 40:rows[-1] + 41, cols[0] - 40:cols[-1] + 41]
    pick = np.linspace(0, acq.n_lights - 1, 24).round().astype(int)
    gt = acq.ground_truth.normals[crop]
    acq = acq.replace(images=acq.images[pick][:, crop[0], crop[1]], light_dirs=acq.light_dirs[pick],
                      light_intensities=acq.light_intensities[pick], mask=acq.mask[crop], ground_truth=None)
    track, result, sets = _moved_and_aligned(acq)
    assert sum(m.method == "silhouette" for m in result.motions) >= 20 and all(m.measured for m in result.motions)
    assert "measured from the object's outline" in alignment_summary(result.report())
    _, centre = _motion_errors(result.motions, track, acq.mask)
    assert centre < 2.0, centre
    err = _ps_errors(sets, {"truth": gt}, acq.mask & result.valid)
    static, aligned, unaligned = (err[(s, "truth")] for s in ("static", "aligned", "unaligned"))
    assert aligned <= static + 0.45 and aligned < unaligned - 0.5, err
