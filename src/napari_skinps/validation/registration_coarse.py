"""Coarse registration and point-cloud helpers for :mod:`napari_skinps.validation.registration` (Qt-free).

Public objects
--------------
coarse_register     2D similarity (reference mm → our mm) by log-polar phase correlation, NCC sweep or markers.
AUTO_SWEEP_BELOW    NCC below which ``method="auto"`` adds the sweep to the log-polar candidates.
COARSE_METHODS      the registry of coarse methods.
affine              (N, 3) points through a 4×4 transform.
planar_points       (N, 3) points ``(x, y, z)`` mm of a height map (x = col·px, y = −row·px).
target_cloud        our points and normals around where the reference lands.
check_height_map, check_pixel_size, fill_nan   input validation / NaN filling shared with the callers.
highpass            a height minus its NaN-aware Gaussian mean (the coarse grids; the ICP's texture).
RegistrationError   invalid input to a registration (a ``ValueError``).
"""

from __future__ import annotations

import numpy as np

from .errors import RegistrationError

__all__ = ["AUTO_SWEEP_BELOW", "COARSE_METHODS", "RegistrationError", "check_height_map", "check_pixel_size",
           "coarse_register", "affine", "fill_nan", "highpass", "planar_points", "target_cloud"]

#: Longest side of our map on the common coarse grid, pixels (bounds the cost of the FFTs).
COARSE_MAX_SIDE = 640


def check_height_map(height, name: str) -> np.ndarray:
    """``height`` as a (H, W) float64 array with some finite pixels (else :class:`RegistrationError`)."""
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2 or min(h.shape) < 8:
        raise RegistrationError(f"{name} must be a (H, W) height map of at least 8 × 8 px, got shape {h.shape}")
    if np.isfinite(h).sum() < 64:
        raise RegistrationError(f"{name} has {int(np.isfinite(h).sum())} finite pixels; at least 64 are needed")
    return h


def check_pixel_size(value, name: str) -> float:
    if value is None:
        raise RegistrationError(f"{name} is missing: a registration in mm needs the pixel size of each map "
                                "(write it into the file, e.g. io.native.write_height_tiff(..., pixel_size_mm=...))")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RegistrationError(f"{name} must be a number of mm, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise RegistrationError(f"{name} must be > 0 mm, got {value!r}")
    return v


def fill_nan(height) -> np.ndarray:
    """Copy with every NaN replaced by its nearest finite pixel (so spline and FFT steps do not spread NaN)."""
    from scipy import ndimage

    h = np.asarray(height, dtype=np.float64)
    bad = ~np.isfinite(h)
    if not bad.any():
        return h.copy()
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return h[tuple(idx)]


def affine(M, p):
    """``p @ M[:3, :3].T + M[:3, 3]`` column by column (a (N, 3) @ (3, 3) matmul is slow in numpy)."""
    return np.stack([M[i, 0] * p[:, 0] + M[i, 1] * p[:, 1] + M[i, 2] * p[:, 2] + M[i, 3] for i in range(3)],
                    axis=1)


def planar_points(height, pixel_size_mm: float, *, valid_only: bool = True, max_points: int | None = None):
    """(N, 3) float64 points ``(col·px, −row·px, z)`` mm; all pixels in raster order, or the finite ones on a
    regular sub-grid of at most ``max_points``."""
    h = np.asarray(height, dtype=np.float64)
    rows, cols = np.indices(h.shape)
    pts = np.stack([cols * pixel_size_mm, -rows * pixel_size_mm, h], axis=-1)
    if not valid_only:
        return pts.reshape(-1, 3)
    step = 1
    n = int(np.isfinite(h).sum())
    if max_points is not None and n > max_points:
        step = int(np.ceil(np.sqrt(n / max_points)))
    sub = pts[::step, ::step].reshape(-1, 3)
    return sub[np.isfinite(sub[:, 2])]


def target_cloud(height, pixel_size_mm: float, where, *, margin_mm: float):
    """Our finite points and unit normals in the bounding box of ``where`` (N, 3) ± ``margin_mm``."""
    from ..synthetic.rendering import normals_from_height

    h = np.asarray(height, dtype=np.float64)
    ps = pixel_size_mm
    c0, c1 = np.floor((where[:, 0].min() - margin_mm) / ps), np.ceil((where[:, 0].max() + margin_mm) / ps)
    r0, r1 = np.floor((-where[:, 1].max() - margin_mm) / ps), np.ceil((-where[:, 1].min() + margin_mm) / ps)
    r0, c0 = int(max(r0, 0)), int(max(c0, 0))
    r1, c1 = int(min(r1 + 1, h.shape[0])), int(min(c1 + 1, h.shape[1]))
    if r1 - r0 < 3 or c1 - c0 < 3:
        return np.empty((0, 3)), np.empty((0, 3))
    crop = h[r0:r1, c0:c1]
    n = normals_from_height(crop, ps).astype(np.float64).reshape(-1, 3)
    rows, cols = np.indices(crop.shape)
    pts = np.stack([(cols + c0) * ps, -(rows + r0) * ps, crop], axis=-1).reshape(-1, 3)
    ok = np.isfinite(pts[:, 2]) & np.isfinite(n).all(axis=1)
    return pts[ok], n[ok]


# ------------------------------------------------------------------------------------ common grid
def _to_grid(h, ps: float, g: float, highpass_mm: float):
    """Anti-aliased resampling to step ``g`` mm, then a NaN-aware Gaussian high-pass (σ ``highpass_mm``)."""
    from scipy import ndimage

    valid = np.isfinite(h)
    f = fill_nan(h)
    if g > ps:
        f = ndimage.gaussian_filter(f, 0.5 * g / ps)
    shape = (int((h.shape[0] - 1) * ps / g) + 1, int((h.shape[1] - 1) * ps / g) + 1)
    rr, cc = np.meshgrid(np.arange(shape[0]) * g / ps, np.arange(shape[1]) * g / ps, indexing="ij")
    out = ndimage.map_coordinates(f, [rr, cc], order=1, mode="nearest")
    v = ndimage.map_coordinates(valid.astype(np.float32), [rr, cc], order=1) > 0.99
    return highpass(out, v, highpass_mm / g, fill=0.0), v


def highpass(height, valid, sigma_px: float, *, fill: float = np.nan) -> np.ndarray:
    """``height`` minus its NaN-aware Gaussian mean (σ ``sigma_px``; normalised convolution, only ``valid``
    pixels count), ``fill`` outside ``valid``: the texture without the form, tilt and piston."""
    from scipy import ndimage

    h = np.asarray(height, dtype=np.float64)
    num = ndimage.gaussian_filter(np.where(valid, h, 0.0), sigma_px)
    den = ndimage.gaussian_filter(np.asarray(valid, dtype=np.float64), sigma_px)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid, h - num / den, fill)


def _rotation(theta_deg: float) -> np.ndarray:
    t = np.radians(theta_deg)
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


class _Matcher:
    """Normalised cross-correlation of many templates against one image (Lewis 1995, "Fast normalized
    cross-correlation"). Hand-written instead of ``skimage.feature.match_template`` because that recomputes the
    image's FFT and running sums for every template; here dozens of rotated templates share them."""

    def __init__(self, image):
        from scipy import fft

        self.image = np.asarray(image, dtype=np.float64)
        self.shape = fft.next_fast_len(self.image.shape[0], True), fft.next_fast_len(self.image.shape[1], True)
        self.F = fft.rfft2(self.image, s=self.shape)
        pad = lambda a: np.pad(a, ((1, 0), (1, 0)))  # noqa: E731
        self.s1 = pad(self.image.cumsum(0).cumsum(1))
        self.s2 = pad((self.image ** 2).cumsum(0).cumsum(1))

    def match(self, tmpl):
        """NCC map over the valid positions (template inside the image) of ``tmpl``."""
        from scipy import fft

        th, tw = tmpl.shape
        H, W = self.image.shape
        t0 = tmpl - tmpl.mean()
        num = fft.irfft2(self.F * np.conj(fft.rfft2(t0, s=self.shape)), s=self.shape)[:H - th + 1, :W - tw + 1]
        box = lambda s: s[th:, tw:] - s[:-th, tw:] - s[th:, :-tw] + s[:-th, :-tw]  # noqa: E731
        var = box(self.s2) - box(self.s1) ** 2 / (th * tw)
        den = np.sqrt(np.maximum(var, 0.0) * np.sum(t0 * t0))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 1e-12 * max(den.max(), 1e-300), num / den, 0.0)


def _ncc(matcher, ref, ref_valid, g: float, theta_deg: float, scale: float):
    """NCC peak of the reference rotated by θ and scaled, inside our grid image → ``(score, 3×3 matrix)``."""
    from scipy import ndimage

    hr, wr = ref.shape
    centre = np.array([(wr - 1) * g / 2, -(hr - 1) * g / 2])
    L = scale * _rotation(theta_deg)
    corners = np.array([[0, 0], [(wr - 1) * g, 0], [0, -(hr - 1) * g], [(wr - 1) * g, -(hr - 1) * g]]) - centre
    half = np.abs(corners @ L.T).max(axis=0)  # (hw, hh), mm
    th, tw = int(np.ceil(2 * half[1] / g)) + 1, int(np.ceil(2 * half[0] / g)) + 1
    if th > matcher.image.shape[0] or tw > matcher.image.shape[1]:
        return -np.inf, None
    rr, cc = np.indices((th, tw))
    Y = np.stack([cc * g - half[0], half[1] - rr * g], axis=-1)
    X = Y @ np.linalg.inv(L).T + centre
    coords = [-X[..., 1] / g, X[..., 0] / g]
    tmpl = ndimage.map_coordinates(ref, coords, order=1, cval=0.0)
    tmpl *= ndimage.map_coordinates(ref_valid.astype(np.float64), coords, order=1, cval=0.0) > 0.99
    res = matcher.match(tmpl)
    r0, c0 = np.unravel_index(np.argmax(res), res.shape)
    score = float(res[r0, c0])
    sub = []  # sub-pixel peak by a parabola through the neighbours of each axis
    for axis, k in ((0, r0), (1, c0)):
        if 0 < k < res.shape[axis] - 1:
            a, b, c = (res[k - 1, c0], res[k, c0], res[k + 1, c0]) if axis == 0 else \
                (res[r0, k - 1], res[r0, k], res[r0, k + 1])
            d = a - 2 * b + c
            sub.append(k + (0.5 * (a - c) / d if d < 0 else 0.0))
        else:
            sub.append(float(k))
    t = np.array([sub[1] * g + half[0], -(sub[0] * g + half[1])]) - L @ centre
    M = np.eye(3)
    M[:2, :2], M[:2, 2] = L, t
    return score, M


def _best(level, candidates):
    """Best ``(score, matrix, (angle, scale))`` of the candidates on one pyramid level."""
    results = [_ncc(level["matcher"], level["ref"], level["ref_valid"], level["g"], a, s) for a, s in candidates]
    i = int(np.argmax([r[0] for r in results]))
    if results[i][1] is None:  # the reference never fits inside our field at any tried angle and scale
        hr, wr = level["ref"].shape
        H, W = level["matcher"].image.shape
        g = level["g"]
        raise RegistrationError(
            f"the reference field ({wr * g:.1f} × {hr * g:.1f} mm) does not fit inside ours ({W * g:.1f} × "
            f"{H * g:.1f} mm) at any tried rotation: the coarse search looks for the reference inside our height; "
            "crop the reference, or give markers")
    return results[i][0], results[i][1], candidates[i]


def _refine(level, best, step: float, levels: int = 2):
    """Angle refinement on one level: ±step/3 twice, the three scores' parabola vertex at the end."""
    score, M, (a, s) = best
    for i in range(levels):
        step /= 3.0
        cand = [(a - step, s), (a + step, s)]
        side = [_ncc(level["matcher"], level["ref"], level["ref_valid"], level["g"], *c) for c in cand]
        scores = [side[0][0], score, side[1][0]]
        k = int(np.argmax(scores))
        if k != 1:
            score, M, a = side[k // 2][0], side[k // 2][1], cand[k // 2][0]
        elif i == levels - 1:
            d = scores[0] - 2 * scores[1] + scores[2]
            if d < 0:
                a_v = a + 0.5 * step * (scores[0] - scores[2]) / d
                score, M = _ncc(level["matcher"], level["ref"], level["ref_valid"], level["g"], a_v, s)
    return score, M


def _logpolar_angle_scale(ours, ref, v_ours):
    """Rotation (deg, mod 180) and scale of the reference's texture relative to ours (Reddy & Chatterji 1996).

    The reference is a sub-field, so its Fourier magnitude is compared with the mean magnitude of our map's
    tiles of the same size (Welch-style average: the skin texture is statistically stationary)."""
    from skimage.filters import window
    from skimage.registration import phase_cross_correlation
    from skimage.transform import warp_polar

    m = min(ref.shape)
    m -= m % 2
    w = window("hann", (m, m))
    r0, c0 = (ref.shape[0] - m) // 2, (ref.shape[1] - m) // 2
    f_ref = np.abs(np.fft.fftshift(np.fft.fft2(ref[r0:r0 + m, c0:c0 + m] * w)))
    tiles = []
    for r in range(0, ours.shape[0] - m + 1, max(m // 2, 1)):
        for c in range(0, ours.shape[1] - m + 1, max(m // 2, 1)):
            if v_ours[r:r + m, c:c + m].mean() > 0.9:
                tiles.append(np.abs(np.fft.fft2(ours[r:r + m, c:c + m] * w)))
    if not tiles:
        return 0.0, 1.0
    f_ours = np.fft.fftshift(np.mean(tiles, axis=0))
    radius = m // 2
    shape = (360, radius)
    lp_ref = warp_polar(f_ref, radius=radius, output_shape=shape, scaling="log", order=1)[:180]
    lp_ours = warp_polar(f_ours, radius=radius, output_shape=shape, scaling="log", order=1)[:180]
    # drop the lowest radii (the high-pass leaves little there; DC dominates the correlation otherwise)
    lo = radius // 8
    shift = phase_cross_correlation(lp_ours[:, lo:], lp_ref[:, lo:], upsample_factor=10, normalization=None)[0]
    klog = shape[1] / np.log(radius)
    # warp_polar measures angles clockwise in (row, col) display = counter-clockwise in x-right, y-up
    return float(-shift[0]), float(np.exp(-shift[1] / klog))


def _refine_best(coarse, fine, families, angle_step_deg):
    """Best candidate of each family on the coarse level; the winners are compared on the fine level, where
    the best one is refined.

    Families matter because skin's long wrinkles look alike after a half turn on a coarse grid: the 180° twin
    can win there and lose only at the finer resolution."""
    winners = [_best(coarse, fam)[2] for fam in families if fam]
    return _refine(fine, _best(fine, winners), angle_step_deg)


def _coarse_logpolar(coarse, fine, angle_step_deg):
    """Log-polar estimate (biased towards 0°/180° by up to ~15° on skin texture), then NCC candidates within
    ±15° of it and of its 180° twin on the coarse level, refined on the fine level."""
    a, s = _logpolar_angle_scale(coarse["ours"], coarse["ref"], coarse["ours_valid"])
    scales = [1.0] + ([s] if 0.8 < s < 1.25 and abs(s - 1) > 0.05 else [])  # else ICP finds the scale
    k = int(np.ceil(15.0 / angle_step_deg))
    families = [[(a + base + i * angle_step_deg, sc) for i in range(-k, k + 1) for sc in scales]
                for base in (0.0, 180.0)]
    return _refine_best(coarse, fine, families, angle_step_deg)


def _coarse_sweep(coarse, fine, angle_step_deg):
    """NCC over every angle of the grid on the coarse level (each half turn a family), refined on the fine level."""
    angles = np.arange(-180.0, 180.0, angle_step_deg)
    families = [[(a, 1.0) for a in angles if a < 0], [(a, 1.0) for a in angles if a >= 0]]
    return _refine_best(coarse, fine, families, angle_step_deg)


def _coarse_bounded(coarse, fine, angle_step_deg, max_rotation_deg):
    """NCC over the angles of the grid within ±max_rotation_deg only (one family), refined on the fine level."""
    k = int(np.ceil(max_rotation_deg / angle_step_deg))
    angles = np.clip(np.arange(-k, k + 1) * angle_step_deg, -max_rotation_deg, max_rotation_deg)
    return _refine_best(coarse, fine, [[(float(a), 1.0) for a in np.unique(angles)]], angle_step_deg)


def _coarse_markers(markers):
    from skimage.transform import SimilarityTransform

    try:
        ref_m, our_m = (np.asarray(m, dtype=np.float64) for m in markers)
    except (TypeError, ValueError):
        raise RegistrationError("markers must be a pair (reference (N, 2), ours (N, 2)) of mm coordinates") from None
    if ref_m.ndim != 2 or ref_m.shape[1] != 2 or our_m.shape != ref_m.shape:
        raise RegistrationError(f"markers must be two (N, 2) arrays of the same shape, got {ref_m.shape} and "
                                f"{our_m.shape}")
    if ref_m.shape[0] < 3:
        raise RegistrationError(f"markers: at least 3 marker pairs are needed, got {ref_m.shape[0]}")
    src, dst = ref_m[:, ::-1] * [1, -1], our_m[:, ::-1] * [1, -1]  # (row, col) world → (x, y)
    tf = SimilarityTransform.from_estimate(src, dst)
    if not tf or np.linalg.matrix_rank(src - src.mean(axis=0)) < 2:
        raise RegistrationError("markers: the reference markers are collinear or coincide; place 3 or more "
                                "markers that span the field")
    M = np.asarray(tf.params, dtype=np.float64)
    resid = src @ M[:2, :2].T + M[:2, 2] - dst
    return -float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1)))), M


def _coarse_auto(coarse, fine, angle_step_deg):
    """Log-polar first (fast); when its best NCC stays below :data:`AUTO_SWEEP_BELOW`, the full sweep too
    (the spectral estimate can be far off on a small, anisotropic field) — the better of the two wins."""
    first = _coarse_logpolar(coarse, fine, angle_step_deg)
    if first[0] >= AUTO_SWEEP_BELOW:
        return first
    return max(first, _coarse_sweep(coarse, fine, angle_step_deg), key=lambda r: r[0])


#: ``coarse="auto"`` also sweeps every angle when the log-polar candidates reach no higher NCC than this.
AUTO_SWEEP_BELOW = 0.4

#: Coarse methods: name → ``(coarse level, fine level, angle step) → (score, matrix)``; markers: no images.
COARSE_METHODS = {"auto": _coarse_auto, "logpolar": _coarse_logpolar, "sweep": _coarse_sweep, "markers": None}


def coarse_register(height, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float,
                    method: str = "auto", markers=None, angle_step_deg: float = 3.0,
                    highpass_mm: float = 0.5, max_rotation_deg: float | None = None):
    """2D similarity from the reference's planar mm coordinates to ours.

    Parameters
    ----------
    height, reference : (H, W), (Hr, Wr) array_like
        Heights, mm, NaN where invalid. The image methods look for the reference inside our field; one that
        cannot fit at every angle is searched by its central square (:func:`_central_crop`).
    pixel_size_mm, reference_pixel_size_mm : float
    method : {"auto", "logpolar", "sweep", "markers"}
        ``"auto"``: log-polar, plus the sweep when the log-polar NCC is below :data:`AUTO_SWEEP_BELOW`.
    markers : pair of (N, 2) array_like, optional
        ``(reference, ours)`` napari world coordinates ``(row·px, col·px)`` mm (``method="markers"``).
    angle_step_deg : float
        Angle grid step, degrees.
    highpass_mm : float
        σ of the Gaussian removed before matching, mm (keeps the wrinkles and lines, drops form and tilt).
    max_rotation_deg : float, optional
        Search only rotations within ±this (degrees; e.g. the same zone re-imaged): the image methods then sweep
        that range alone, so a look-alike at a half turn cannot win. Default: every angle.

    Returns
    -------
    matrix : (3, 3) float64 ndarray
        ``[x_ours, y_ours, 1] = matrix @ [x_ref, y_ref, 1]``.
    score : float
        NCC peak in [−1, 1] (markers: minus the RMS marker residual, mm).
    """
    if method not in COARSE_METHODS:
        raise RegistrationError(f"coarse={method!r} is unknown; valid methods are {', '.join(COARSE_METHODS)}")
    if method == "markers":
        if markers is None:
            raise RegistrationError("coarse='markers' needs markers=(reference (N, 2), ours (N, 2)) in mm")
        score, M = _coarse_markers(markers)
        return M, score
    if not angle_step_deg > 0:
        raise RegistrationError(f"angle_step_deg must be > 0, got {angle_step_deg}")
    if max_rotation_deg is not None and not 0 <= max_rotation_deg <= 180:
        raise RegistrationError(f"max_rotation_deg must be in [0, 180], got {max_rotation_deg}")
    h, ref = np.asarray(height, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    ref, crop_shift = _central_crop(ref, reference_pixel_size_mm, h.shape, pixel_size_mm)
    hp_mm = min(highpass_mm, min(ref.shape) * reference_pixel_size_mm / 6)
    levels = []
    for side in (COARSE_MAX_SIDE // 2, COARSE_MAX_SIDE):  # angle search coarse, refinement fine
        g = max(pixel_size_mm, reference_pixel_size_mm, max(h.shape) * pixel_size_mm / side)
        if levels and g == levels[0]["g"]:  # a small map: one level serves both
            levels.append(levels[0])
            break
        ours, v_ours = _to_grid(h, pixel_size_mm, g, hp_mm)
        rg, v_ref = _to_grid(ref, reference_pixel_size_mm, g, hp_mm)
        levels.append({"g": g, "ours": ours, "ours_valid": v_ours, "ref": rg, "ref_valid": v_ref,
                       "matcher": _Matcher(ours)})
    if max_rotation_deg is None:
        score, M = COARSE_METHODS[method](levels[0], levels[1], angle_step_deg)
    else:
        score, M = _coarse_bounded(levels[0], levels[1], angle_step_deg, float(max_rotation_deg))
    if M is None:
        raise RegistrationError(f"reference field ({ref.shape[1] * reference_pixel_size_mm:.1f} × "
                                f"{ref.shape[0] * reference_pixel_size_mm:.1f} mm) does not fit inside our map "
                                f"({h.shape[1] * pixel_size_mm:.1f} × {h.shape[0] * pixel_size_mm:.1f} mm); "
                                "use markers")
    if crop_shift is not None:  # the crop's coordinates are the full reference's shifted by crop_shift
        T = np.eye(3)
        T[:2, 2] = crop_shift
        M = M @ T
    return M, score


#: A reference whose diagonal exceeds this fraction of our shorter side cannot fit inside our field at every
#: angle; the coarse search then uses its central square of :data:`CROP_FRACTION` × our shorter side.
CROP_ABOVE = 1.0
CROP_FRACTION = 0.6


def _central_crop(ref, rps: float, shape, ps: float):
    """``(reference or its central square, shift (2,) mm or None)`` for the coarse search.

    The image methods look for the reference inside our field. A reference as large as ours (or larger) cannot
    be placed, so its central square of side ``CROP_FRACTION`` × our shorter side (which fits at any angle) is
    searched instead; ``X_crop = X_ref + shift`` in the reference's planar mm coordinates (x right, y up).
    """
    ours_side = min(shape) * ps
    if np.hypot(*ref.shape) * rps <= CROP_ABOVE * ours_side:
        return ref, None
    side = max(8, int(CROP_FRACTION * ours_side / rps))
    r0, c0 = max(0, (ref.shape[0] - side) // 2), max(0, (ref.shape[1] - side) // 2)
    crop = ref[r0:r0 + side, c0:c0 + side]
    if np.isfinite(crop).sum() < 64:
        return ref, None  # an unusable centre: let the search report that the reference does not fit
    # x = c·rps, y = −r·rps: the crop's pixel (0, 0) is the reference's (r0, c0)
    return crop, np.array([-c0 * rps, r0 * rps])
