"""Motion estimation between differently lit frames: phase-doubled tile correlations, Euclidean fit,
registration ↔ PS passes, the object's outline where there is no texture (the method:
:mod:`napari_skinps.reconstruction.alignment`, docs/motion.md).

Public objects
--------------
estimate_motion   the motion of every frame relative to the reference (FrameMotion records).
FrameMotion       the motion of one frame: dx, dy (px, y up), rotation, quality, whether it was measured.
AlignmentError    motion too large to correct.
MAX_SHIFT_FRACTION, MAX_ROTATION_DEG, MIN_PSR, MIN_TILE_FRACTION, MIN_REFINE_FRAMES, REFINE_RESIDUAL_PX,
MIN_OUTLINE_SHIFT_PX, TILES_PER_AXIS   the limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import scipy.fft as sfft

from ..errors import SkinpsError

__all__ = ["MAX_ROTATION_DEG", "MAX_SHIFT_FRACTION", "MIN_OUTLINE_SHIFT_PX", "MIN_PSR", "MIN_REFINE_FRAMES",
           "MIN_TILE_FRACTION", "REFINE_RESIDUAL_PX", "TILES_PER_AXIS", "AlignmentError", "FrameMotion",
           "estimate_motion"]

#: Largest shift corrected, as a fraction of the smaller image side: beyond it the frames share too little of
#: the patch (the tiles' correlation peaks leave their unambiguous range) and the lost border grows.
MAX_SHIFT_FRACTION = 0.1
#: Largest rotation corrected (degrees): a larger one moves the corners of a 1000-px frame by > 25 px between
#: frames, beyond the tiles' range after the coarse shift.
MAX_ROTATION_DEG = 3.0
#: Most tiles per axis (spread over the object; 36 tiles fit 3 motion parameters with ample redundancy).
TILES_PER_AXIS = 6
#: Peak-to-sidelobe ratio below which a tile's correlation has no clear peak (textureless, or content that
#: moves with the light) and is not used; textured skin tiles reach 7–13.
MIN_PSR = 6.0
#: Fraction of the tiles that must show a clear peak and agree on a frame's motion for it to be measured; a
#: frame below it (a textureless object such as a smooth ball) is left in place and reported as not measured.
MIN_TILE_FRACTION = 0.5
#: Fewest single-light frames for the automatic registration ↔ PS pass (the others must predict a frame well).
MIN_REFINE_FRAMES = 6
#: RMS disagreement of the tiles (px) above which the automatic registration ↔ PS pass runs.
REFINE_RESIDUAL_PX = 0.25
#: Smallest motion (px, of the object's centroid) an outline fit must show to be applied: its error on real frames
#: reached 1.3–1.6 px (the rim's brightness moves the outline with the light); a still DiLiGenT ball "moved" by up to
#: 1.2 px, which cost 0.45° against the true normals, and a smooth object's PS tolerates 1 px (+0.07° on the ball).
MIN_OUTLINE_SHIFT_PX = 1.5


class AlignmentError(SkinpsError, ValueError):
    """A frame moved more than can be corrected, or could not be registered to the reference."""


@dataclass(frozen=True)
class FrameMotion:
    """Motion of one frame relative to the reference frame: a reference point ``p`` (relative to the image
    centre) is at ``R(rotation) p + (dx, dy)`` in this frame (x right, y up, counter-clockwise positive).

    Attributes
    ----------
    frame : int
    dx_px, dy_px : float
    rotation_deg : float
    quality : float
        Weighted mean correlation-peak height of the agreeing tiles, in [0, 1] (1: identical content).
    residual_px : float
        RMS distance of the agreeing tiles' displacements from the fitted motion.
    tiles : int
        Tiles that show a clear peak and agree with the fitted motion.
    measured : bool
        False: too few tiles agreed (:data:`MIN_TILE_FRACTION`) and the outline did not measure it either; the
        frame is left in place (motion 0).
    method : str
        "tiles" (phase-doubled tile correlations) or "silhouette" (the object's outline; then ``tiles`` counts
        the agreeing outline points and ``residual_px`` is their RMS distance from the reference's outline).
    """

    frame: int
    dx_px: float
    dy_px: float
    rotation_deg: float
    quality: float
    residual_px: float
    tiles: int
    measured: bool = True
    method: str = "tiles"

    def as_dict(self) -> dict:
        return {"frame": self.frame, "dx_px": round(self.dx_px, 4), "dy_px": round(self.dy_px, 4),
                "rotation_deg": round(self.rotation_deg, 5), "quality": round(self.quality, 4),
                "residual_px": round(self.residual_px, 4), "tiles": self.tiles, "measured": self.measured,
                "method": self.method}


# ----------------------------------------------------------------------------------- representation
def _log(frames: np.ndarray) -> np.ndarray:
    """Log images (albedo and intensity changes additive), floored at 1 % of the 90th percentile so shadows
    and a dark background (noise) do not dominate."""
    sample = frames[..., ::7, ::7]  # a percentile of a subsample: as good, 50× faster at 1000²
    positive = sample[sample > 0]
    floor = np.float32(0.01 * (np.percentile(positive, 90) if positive.size else 1.0))
    return np.log(np.maximum(frames, floor))


@lru_cache(maxsize=16)
def _band(shape, lo: float, hi: float) -> np.ndarray:
    """rfft2 band-pass weight (cycles/px): Gaussian roll-off above ``hi``, below ``lo`` (the form, vignetting)."""
    fr = np.fft.fftfreq(shape[0])[:, None]
    fc = np.fft.rfftfreq(shape[1])[None, :]
    f2 = fr ** 2 + fc ** 2
    return (np.exp(-f2 / hi ** 2) * (1.0 - np.exp(-f2 / lo ** 2))).astype(np.float32)


@lru_cache(maxsize=16)
def _hann(shape) -> np.ndarray:
    return np.outer(np.hanning(shape[0]), np.hanning(shape[1])).astype(np.float32)


def _spectra(tiles: np.ndarray) -> np.ndarray:
    """rfft2 of mean-free, Hann-windowed tiles (T, h, w) (complex64; both cores)."""
    t = tiles - tiles.mean(axis=(-2, -1), keepdims=True, dtype=np.float32)
    return sfft.rfft2(t * _hann(tiles.shape[-2:]), workers=-1)


def _doubled_peaks(F_ref: np.ndarray, F_mov: np.ndarray, band: np.ndarray, shape):
    """Displacement (T, 2) (row, col) of the moving tiles' content, the peak heights (T,) in [0, 1] and the
    peak-to-sidelobe ratios (T,) (peak − mean over the standard deviation of the correlation surface)."""
    R = F_ref * np.conj(F_mov)
    R2 = R * R / np.maximum(R.real ** 2 + R.imag ** 2, np.float32(1e-30)) * band  # the sign per frequency squared
    full = 2.0 * band.sum() - band[:, 0].sum() - (band[:, -1].sum() if shape[1] % 2 == 0 else 0.0)
    corr = sfft.irfft2(R2, s=shape, workers=-1) * np.float32(shape[0] * shape[1] / full)  # 1: identical tiles
    T = corr.shape[0]
    h, w = shape
    flat = corr.reshape(T, -1).argmax(axis=1)
    r, c = np.unravel_index(flat, shape)
    idx = np.arange(T)
    peak = corr[idx, r, c]

    def refine(m, p, z):  # 3-point Gaussian fit (log-parabola) of the peak: subpixel offset in [-0.5, 0.5]
        lm, l0, lp = (np.log(np.maximum(v, 1e-6)) for v in (m, z, p))
        den = lm - 2 * l0 + lp
        return np.clip(np.where(den < 0, 0.5 * (lm - lp) / np.where(den < 0, den, -1.0), 0.0), -0.5, 0.5)

    psr = (peak - corr.mean(axis=(1, 2))) / np.maximum(corr.std(axis=(1, 2)), 1e-12)  # peak-to-sidelobe ratio
    dr = refine(corr[idx, (r - 1) % h, c], corr[idx, (r + 1) % h, c], peak)
    dc = refine(corr[idx, r, (c - 1) % w], corr[idx, r, (c + 1) % w], peak)
    pos = np.stack([r + dr, c + dc], axis=1)
    pos = np.where(pos > np.array([h, w]) / 2, pos - np.array([h, w]), pos)
    return -pos / 2.0, np.clip(peak, 0.0, 1.0), psr  # the peak is at −2 × the displacement


# ----------------------------------------------------------------------------------- geometry
def _matrix(dx_img: float, dy_img: float, theta_deg: float, centre) -> np.ndarray:
    """3×3 map of reference pixel coords (col, row) to frame coords: rotation about ``centre`` then shift."""
    M = np.eye(3)
    M[:2] = cv2.getRotationMatrix2D(tuple(float(c) for c in centre), float(theta_deg), 1.0)
    M[:2, 2] += (dx_img, dy_img)
    return M


def _fit_euclidean(points: np.ndarray, disp: np.ndarray, weights: np.ndarray, centre, scale_px: float = 1.0):
    """Shift (col, row) + small rotation (deg, counter-clockwise as displayed) fitted to tile displacements by
    Tukey-reweighted least squares; returns (params, inliers, residual RMS)."""
    u, v = points[:, 0] - centre[0], points[:, 1] - centre[1]
    # d_col = tx + θ v, d_row = ty − θ u (a counter-clockwise rotation on screen, rows pointing down)
    A = np.zeros((2 * len(points), 3))
    A[0::2, 0], A[0::2, 2] = 1.0, v
    A[1::2, 1], A[1::2, 2] = 1.0, -u
    b = disp.reshape(-1)
    w = np.repeat(weights, 2)
    params = np.zeros(3)
    c = 4.0 * scale_px
    for _ in range(8):
        sw = np.sqrt(w)
        params = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)[0]
        res = np.hypot(*(A @ params - b).reshape(-1, 2).T)
        c = max(min(c, 4.685 * 1.4826 * np.median(res[weights > 0]) if (weights > 0).any() else c), 0.25 * scale_px)
        tukey = np.clip(1 - (res / c) ** 2, 0, None) ** 2
        w = np.repeat(weights * tukey, 2)
    inliers = (res < c) & (weights > 0)
    rms = float(np.sqrt(np.average(res[inliers] ** 2, weights=weights[inliers]))) if inliers.any() else np.inf
    return np.array([params[0], params[1], np.rad2deg(params[2])]), inliers, rms


def _tile_layout(shape, mask, tile: int | None):
    """Tile side, top-left corners (T, 2) (row, col) and usability (T,): up to :data:`TILES_PER_AXIS` tiles per
    axis spread evenly over the mask's bounding box (the whole frame without one), at most half overlapping;
    a tile is used when at least a quarter of it is in the mask."""
    H, W = shape
    if mask is None:
        r0, r1, c0, c1 = 0, H, 0, W
    else:
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    side = int(tile or np.clip(min(r1 - r0, c1 - c0) // 3, 32, 64))
    side = min(side, H, W)

    def starts(a0, a1, size):
        n = int(np.clip(np.ceil(2 * (a1 - a0) / side) - 1, 1, TILES_PER_AXIS))
        centre_lo, centre_hi = a0 + side / 2, max(a1 - side / 2, a0 + side / 2)
        return np.clip(np.round(np.linspace(centre_lo, centre_hi, n) - side / 2), 0, size - side).astype(int)

    corners = np.array([(r, c) for r in starts(r0, r1, H) for c in starts(c0, c1, W)])
    if mask is None:
        usable = np.ones(len(corners), bool)
    else:
        usable = np.array([mask[r:r + side, c:c + side].mean() >= 0.25 for r, c in corners])
    return side, corners, usable


def _tiles(img: np.ndarray, corners, side: int) -> np.ndarray:
    return np.stack([img[r:r + side, c:c + side] for r, c in corners])


def _coarse_shift(ref: np.ndarray, mov: np.ndarray, band_cycles_px) -> np.ndarray:
    """Whole-frame phase-doubled shift (col, row), at < 800 px resolution (the tiles refine it)."""
    q = max(1, min(ref.shape) // 400)
    small = [cv2.resize(a, (a.shape[1] // q, a.shape[0] // q), interpolation=cv2.INTER_AREA) if q > 1 else a
             for a in (ref, mov)]
    d, _, _ = _doubled_peaks(_spectra(small[0][None]), _spectra(small[1][None]), _band(small[0].shape, *band_cycles_px),
                          small[0].shape)
    return d[0, ::-1] * q


# ----------------------------------------------------------------------------------- estimation
def _check(k: int, motion, limit_px: float) -> None:
    shift = float(np.hypot(motion[0], motion[1]))
    if shift > limit_px or abs(motion[2]) > MAX_ROTATION_DEG:
        raise AlignmentError(
            f"frame {k} moved too much to be corrected: estimated shift ({motion[0]:+.1f}, {motion[1]:+.1f}) px "
            f"(|{shift:.1f}| px), rotation {motion[2]:+.2f}°; the limits are {limit_px:.1f} px "
            f"({MAX_SHIFT_FRACTION:.0%} of the smaller image side) and {MAX_ROTATION_DEG:g}° (docs/motion.md)")


def _tile_pass(moving, F_ref, M, layout, iterations):
    """Refine ``M`` (reference → frame) by tile correlations: warp, measure, fit, compose (``iterations`` times)."""
    side, corners, usable, points, band, centre = layout
    H, W = moving.shape
    fit = None
    for _ in range(iterations):
        moved = cv2.warpAffine(moving, M[:2], (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_REPLICATE)
        disp, peak, psr = _doubled_peaks(F_ref, _spectra(_tiles(moved, corners, side)), band, (side, side))
        weights = np.where(usable & (psr >= MIN_PSR), peak, 0.0)  # a tile without a clear peak says nothing
        params, inliers, rms = _fit_euclidean(points, disp[:, ::-1], weights, centre)
        M = M @ _matrix(params[0], params[1], params[2], centre)
        fit = (peak, weights, inliers, rms)
    return M, fit


def _predictions(linear, Ms, light_dirs):
    """Each frame rendered from the others: Lambertian PS of the other aligned frames (leave one out), lit by
    the frame's own light, ``max(0, l_k · b_−k)`` — the same lighting as the frame, so the registration that
    follows compares like with like. With ``s = Σ_j l_j I_j`` and ``G = Σ_j l_j l_jᵀ``:
    ``l_k · b_−k = a_k · (s − l_k I_k)``, ``a_k = (G − l_k l_kᵀ)⁻¹ l_k`` (one 3×3 solve per frame)."""
    K, H, W = linear.shape
    aligned = np.stack([cv2.warpAffine(linear[k], Ms[k][:2], (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_REPLICATE) for k in range(K)])
    L = np.asarray(light_dirs, dtype=np.float64)
    s = np.tensordot(L.T.astype(np.float32), aligned, axes=1)  # (3, H, W)
    G = L.T @ L
    for k in range(K):
        a = np.linalg.solve(G - np.outer(L[k], L[k]), L[k]).astype(np.float32)
        yield k, np.maximum(np.tensordot(a, s, axes=1) - np.float32(a @ L[k]) * aligned[k], 0)


def estimate_motion(frames, *, reference: int = 0, mask=None, light_dirs=None, tile: int | None = None,
                    iterations: int = 2, refine: int | None = None, silhouette: bool = True,
                    band_cycles_px: tuple[float, float] = (0.02, 0.3)) -> tuple[FrameMotion, ...]:
    """The motion of every frame relative to ``frames[reference]``.

    Parameters
    ----------
    frames : (K, H, W) array_like
        Linear registration images (:func:`registration_frames`), one per light.
    reference : int
        The frame the others are registered to (its motion is zero).
    mask : (H, W) bool array_like, optional
        Pixels of the object (the reference frame's): the tiles cover its bounding box, and a tile less than a
        quarter in it is not used (the image content around the object, e.g. its silhouette, is kept).
    light_dirs : (K, 3) array_like, optional
        One light per frame: enables the ``refine`` passes (registration ↔ PS). None: phase-doubled only.
    tile : int, optional
        Tile side in pixels; default a third of the bounding box's smaller side, clipped to 32–64 (on the real
        UW cat, 64-px tiles measured every frame where 32-px tiles left a third unmeasured).
    iterations : int
        Tile refinements (warp by the estimate, measure the residual) per stage.
    refine : int, optional
        Passes registering each frame to its rendering from the other frames' PS (needs ``light_dirs``).
        None (default): one pass when there are at least :data:`MIN_REFINE_FRAMES` frames and a frame was not
        measured or its tiles disagree by more than :data:`REFINE_RESIDUAL_PX` (real objects: their shading
        changes with the light more than skin relief does; on the UW objects the pass brought the unmeasured
        frames in and halved the error), else none (on the 4-light skin render it did not lower the error:
        0.085 vs 0.080 px at the corners). The rendering takes the frames as they are: give frames of equal
        light intensity and exposure.
    silhouette : bool
        Frames still not measured are fitted to the outline of ``mask`` (:mod:`.silhouette_motion`) when the
        object has one against a dark background (a smooth ball): reported with ``method="silhouette"``.
    band_cycles_px : (float, float)
        Band pass of the correlations (cycles per pixel): the form below, the noise above is left out.

    Returns
    -------
    tuple of FrameMotion

    Raises
    ------
    AlignmentError
        A frame moved beyond the limits (:data:`MAX_SHIFT_FRACTION`, :data:`MAX_ROTATION_DEG`). Frames that
        neither enough tiles nor the outline measure are not refused but left in place (``measured=False``).
    """
    lin = np.asarray(frames, dtype=np.float32)
    if lin.ndim != 3 or not -len(lin) <= reference < len(lin):
        raise AlignmentError(f"frames must be (K, H, W) and reference one of them, got {lin.shape}, {reference}")
    K, H, W = lin.shape
    reference %= K
    f = _log(lin)
    valid = None if mask is None else np.asarray(mask, dtype=bool)
    limit_px = MAX_SHIFT_FRACTION * min(H, W)
    centre = ((W - 1) / 2, (H - 1) / 2)
    side, corners, usable = _tile_layout((H, W), valid, tile)
    layout = (side, corners, usable, corners[:, ::-1] + (side - 1) / 2, _band((side, side), *band_cycles_px), centre)
    F_ref = _spectra(_tiles(f[reference], corners, side))
    Ms, fits = [np.eye(3)] * K, [None] * K
    for k in range(K):  # 1. phase-doubled: illumination-insensitive
        if k != reference:
            d = _coarse_shift(f[reference], f[k], band_cycles_px)
            Ms[k], fits[k] = _tile_pass(f[k], F_ref, _matrix(d[0], d[1], 0.0, centre), layout, iterations)
    lost = [k for k, fit in enumerate(fits) if fit is not None and not _agreed(fit, usable)]
    outline = {}
    if silhouette and lost and valid is not None:  # 2. the object's outline, where the tiles found no texture
        from .silhouette_motion import silhouette_motions

        outline = silhouette_motions(lin, valid, [reference, *lost])
        outline = {} if reference not in outline else outline
        rows, cols = np.nonzero(valid)
        outline_centre = np.array([cols.mean(), rows.mean(), 1.0])
    if refine is None:  # frames the outline measures need no rendering (on the ball it measured nothing)
        weak = [k not in outline and (not _agreed(fit, usable) or fit[3] > REFINE_RESIDUAL_PX)
                for k, fit in enumerate(fits) if fit is not None]
        refine = int(K >= MIN_REFINE_FRAMES and any(weak))
    if light_dirs is not None and K >= 4:
        for _ in range(refine):  # 3. registration ↔ PS: each frame against its rendering from the others
            for k, pred in list(_predictions(lin, Ms, light_dirs)):
                if k != reference:
                    F_pred = _spectra(_tiles(_log(pred), corners, side))
                    Ms[k], fits[k] = _tile_pass(f[k], F_pred, Ms[k], layout, iterations)
    out = []
    for k, (M, fit) in enumerate(zip(Ms, fits)):
        if k == reference:
            out.append(FrameMotion(k, 0.0, 0.0, 0.0, 1.0, 0.0, int(usable.sum())))
            continue
        peak, weights, inliers, rms = fit
        n_in = int(inliers.sum())
        quality = float(np.average(peak[inliers], weights=weights[inliers])) if n_in else 0.0
        method = "tiles"
        if k in outline and not _agreed(fit, usable):
            # relative to the reference's own outline fit: a bias common to both outlines cancels
            M, n_in, rms = outline[k][0] @ np.linalg.inv(outline[reference][0]), outline[k][1], outline[k][2]
            method = "silhouette"
            moved = np.hypot(*(M[:2] @ outline_centre - outline_centre[:2]))
            if moved < MIN_OUTLINE_SHIFT_PX:  # within the outline's own error: no motion shown, left in place
                out.append(FrameMotion(k, 0.0, 0.0, 0.0, quality, rms, n_in, measured=False, method=method))
                continue
        elif not _agreed(fit, usable):  # no texture, no outline: left in place, said in the report
            out.append(FrameMotion(k, 0.0, 0.0, 0.0, quality, rms, n_in, measured=False))
            continue
        theta = float(np.rad2deg(np.arctan2(M[0, 1], M[0, 0])))
        t_img = M[:2] @ np.array([*centre, 1.0]) - np.array(centre)
        motion = (float(t_img[0]), float(-t_img[1]), theta)
        _check(k, motion, limit_px)
        out.append(FrameMotion(k, *motion, quality, rms, n_in, method=method))
    return tuple(out)


def _agreed(fit, usable) -> bool:
    """Whether enough tiles showed a clear peak and agreed on the fitted motion (:data:`MIN_TILE_FRACTION`)."""
    return int(fit[2].sum()) >= MIN_TILE_FRACTION * usable.sum()
