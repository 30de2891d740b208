"""Lambertian photometric stereo: surface normals and albedo from K images under known lights.

Public objects
--------------
NormalMap                 record of one channel's result: unit normals, albedo, validity mask, lights used.
photometric_stereo        dispatcher: per-pixel least squares with shadow/saturation rejection.
PS_METHODS                registry of estimators: ``"lsq"`` (= ``"Woodham1980"``), ``"robust"``
                          (= ``"trimmed_irls_Tukey"``).
PS_METHOD_CHOICES         the estimators' canonical names (the user's choices); canonical_ps_method(alias).
PSMethod                  one registry entry (estimator function, default ``dark_fraction``, description).
normals_to_gradients      unit normals -> gradients ``(p, q)``, and back: re-exported from :mod:`.gradients`.
gradients_to_normals
PhotometricStereoError    raised for invalid input (a ``ValueError``).

Frame: x right (column), y up (row decreasing), z toward the camera; light vectors point from the surface
toward the light. Gradients: p = dz/dx = -nx/nz, q = dz/dy = -ny/nz (y up).

References
----------
.. [1] R. J. Woodham, "Photometric method for determining surface orientation from multiple images",
       Optical Engineering 19(1), 139-144 (1980). :doi:`10.1117/12.7972479`
.. [2] S. Barsky and M. Petrou, "The 4-source photometric stereo technique for three-dimensional surfaces in
       the presence of highlights and shadows", IEEE TPAMI 25(10), 1239-1252 (2003).
       :doi:`10.1109/TPAMI.2003.1233898`
.. [3] A. E. Beaton and J. W. Tukey, "The fitting of power series, meaning polynomials, illustrated on
       band-spectroscopic data", Technometrics 16(2), 147-185 (1974). :doi:`10.1080/00401706.1974.10489171`
.. [4] P. W. Holland and R. E. Welsch, "Robust regression using iteratively reweighted least-squares",
       Communications in Statistics 6(9), 813-827 (1977). :doi:`10.1080/03610927708827533`
.. [5] B. Shi et al., "A benchmark dataset and evaluation for non-Lambertian and uncalibrated photometric
       stereo", CVPR 2016, 3707-3716. :doi:`10.1109/CVPR.2016.403`
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import SkinpsError
from .gradients import gradients_to_normals, normals_to_gradients

__all__ = [
    "PS_METHODS",
    "PS_METHOD_CHOICES",
    "canonical_ps_method",
    "NormalMap",
    "PSMethod",
    "PhotometricStereoError",
    "gradients_to_normals",
    "normals_to_gradients",
    "photometric_stereo",
]

#: Largest accepted condition number of a (sub)set of light directions (ratio of extreme singular values).
MAX_CONDITION = 1e3
#: Robust estimator: fraction of each pixel's darkest / brightest usable observations discarded ([2], [5]).
TRIM_DARK, TRIM_BRIGHT = 0.30, 0.05
#: Trimming and reweighting never leave a pixel with fewer observations than this (twice the 3 unknowns).
ROBUST_MIN_KEEP = 6
#: Tukey biweight tuning constant (95 % efficiency under Gaussian noise) [3], and IRLS iterations [4].
TUKEY_C, IRLS_ITERATIONS = 4.685, 10
_GROUP_MAX_LIGHTS = 16  # up to here, pixels are grouped on the bit pattern of their usable lights
_BLOCK = 1 << 18  # observations per pixel block (K × pixels): cache-friendly, bounds memory at large K


class PhotometricStereoError(SkinpsError, ValueError):
    """Invalid photometric-stereo input; the message names the argument and its actual value."""


@dataclass(frozen=True, eq=False)
class NormalMap:
    """Result of photometric stereo for one channel.

    Parameters
    ----------
    normals : (H, W, 3) float32 ndarray
        Unit surface normals, camera frame (x right, y up, z toward the camera); (0, 0, 1) where ``mask``
        is False.
    albedo : (H, W) float32 ndarray
        Lambertian albedo ``|m|`` in the units of the input images (linear, divided by light intensity and
        exposure); 0 where ``mask`` is False.
    mask : (H, W) bool ndarray
        Pixels with a valid normal.
    n_lights : (H, W) uint16 ndarray
        Observations used per pixel (after shadow/saturation rejection and, for ``"robust"``, with non-zero
        weight). Inside the input mask it is reported even when it fell below ``min_lights`` (the pixel is then
        invalid); 0 outside the input mask.
    channel : str
        Name of the channel the images came from (may be empty).
    """

    normals: np.ndarray
    albedo: np.ndarray
    mask: np.ndarray
    n_lights: np.ndarray
    channel: str = ""

    def __post_init__(self):
        n = np.asarray(self.normals, dtype=np.float32)
        if n.ndim != 3 or n.shape[2] != 3:
            raise PhotometricStereoError(f"normals must be (H, W, 3), got shape {n.shape}")
        for name, dtype in (("albedo", np.float32), ("mask", bool), ("n_lights", np.uint16)):
            a = np.asarray(getattr(self, name), dtype=dtype)
            if a.shape != n.shape[:2]:
                raise PhotometricStereoError(f"{name} must be {n.shape[:2]} like the normals, got {a.shape}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "normals", n)

    def gradients(self, *, max_slope: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
        """Surface gradients ``(p, q)``, see :func:`normals_to_gradients`; 0 outside the mask."""
        return normals_to_gradients(self.normals, mask=self.mask, max_slope=max_slope)


@dataclass(frozen=True)
class PSMethod:
    """A registered estimator.

    ``func(I, L, usable, *, min_lights)`` takes the observations ``I`` (K, N) float32, the unit light
    directions ``L`` (K, 3) float64 and the ``usable`` (K, N) bool observations, and returns ``m`` (3, N)
    float32 (albedo × normal), ``n_used`` (N,) int and ``ok`` (N,) bool.
    """

    func: Callable
    default_dark_fraction: float
    description: str


def photometric_stereo(images, light_dirs, *, mask=None, method: str = "lsq", saturated=None,
                       dark_fraction: float | None = None, min_lights: int = 3, channel: str = "") -> NormalMap:
    """Normals and albedo of a Lambertian surface from images under known distant lights.

    Solves ``I_k = rho * n . l_k`` per pixel for ``m = rho * n`` (rho = ``|m|``, n = ``m / |m|``) from the
    observations that survive rejection [1]_.

    Parameters
    ----------
    images : (K, H, W) array_like, float
        Linear images, one per light, already divided by light intensity and exposure time
        (e.g. :meth:`Acquisition.normalised_stack`). Must be finite.
    light_dirs : (K, 3) array_like
        Direction from the surface toward each light, camera frame (x right, y up, z toward the camera).
        Rows are normalised to unit length; zero rows are an error.
    mask : (H, W) bool array_like, optional
        Pixels to reconstruct (default: all).
    method : str
        Key of :data:`PS_METHODS`: ``"lsq"`` (plain least squares, [1]_) or ``"robust"`` (trimmed least
        squares refined by Tukey-weighted IRLS, [2]_ [3]_ [4]_).
    saturated : (K, H, W) bool array_like, optional
        Saturated observations (e.g. :meth:`Acquisition.saturated`); they are never used.
    dark_fraction : float in [0, 1), optional
        An observation is a shadow, and is rejected, when ``I <= dark_fraction * ref``, where ``ref`` is the
        pixel's ``(s+1)``-th brightest non-saturated observation, ``s = floor(0.05 K)`` (the maximum for
        K < 20; a few specular spikes cannot inflate it at large K). ``0`` rejects only observations at or below
        the black level. Default: the method's ``default_dark_fraction`` (``"lsq"``: 0, which reproduces the
        textbook estimator; ``"robust"``: 0.05).
    min_lights : int
        Least number of usable observations for a valid pixel (>= 3).
    channel : str
        Channel name stored in the result.

    Returns
    -------
    NormalMap
        Normals (H, W, 3) float32, albedo (H, W) float32 in image units, mask, lights used per pixel.

    Raises
    ------
    PhotometricStereoError
        Fewer than 3 (or ``min_lights``) lights, coplanar / ill-conditioned lights (condition number
        > :data:`MAX_CONDITION`), mismatched shapes, NaN/inf values, zero light vectors, unknown method.

    Notes
    -----
    An observation is used only if it is not saturated and above the shadow threshold. Shadow rejection never
    drops a pixel below ``min_lights``: where it would, the pixel keeps its ``min_lights`` brightest observations
    that are neither saturated nor at or below the black level (``I <= 0``: no measurement of ``n . l``).
    Saturated and black observations are always rejected; a pixel left with fewer than ``min_lights`` others
    (e.g. saturated under 2 of 4 lights), or with ill-conditioned usable lights, is invalid. Pixels with every
    light usable are solved by one product ``pinv(L) @ I``; for K <= 16 the others are grouped by the bit
    pattern of their usable lights (one pseudo-inverse per pattern present), for larger K they are solved by
    batched 3×3 normal equations. Work proceeds in cache-sized pixel blocks, in float32.

    ``"robust"`` is meant for many lights. Per pixel, of the ``n - 6`` redundant usable observations it discards
    the darkest 30 % (attached shadows and grazing light, where real diffuse reflection departs most from
    Lambert's law) and the brightest 5 % (highlights), solves, then runs up to 10 IRLS iterations with Tukey's
    biweight (c = 4.685; scale 1.4826 × median absolute residual). It never keeps fewer than 6 observations,
    so with K <= 6 (3- and 4-light rigs) it is least squares with shadow (``dark_fraction`` 0.05) and
    saturation rejection.

    Measured (mean angular error over the object mask, R / G / B / BT.709 grey). DiLiGenT "ball" [5]_, 96
    lights: ``"lsq"`` 3.99 / 4.09 / 4.81 / 4.16° (published least squares, which keeps the zero values:
    4.07 / 4.15 / 4.88°, grey 4.10°); with the saturation mask 3.66 / 3.83 / 4.37 / 3.76°, adding
    ``dark_fraction=0.05`` 2.82 / 3.00 / 3.59 / 2.85°; ``"robust"`` with the saturation mask 1.80 / 1.92 /
    1.74 / 1.84° (best classical methods 1.74°).
    UW gray sphere (:func:`~napari_skinps.io.native.load_uw_psm`), 12 lights, grey, against the sphere fitted to its
    mask (anti-aliased rim included): ``"lsq"`` 5.77°, ``"robust"`` 4.95°. Speed at 1000 × 1000 px, 4 lights, 2 cores: ``"lsq"`` 15 ms per channel, 24 ms with a
    saturation mask (1 % of pixels losing a light), 31 ms adding ``dark_fraction=0.05``.

    Examples
    --------
    >>> L = np.array([[0.5, 0, 0.866], [0, 0.5, 0.866], [-0.5, 0, 0.866], [0, -0.5, 0.866]])
    >>> images = np.einsum("kc,hwc->khw", L, np.broadcast_to([0.0, 0.0, 0.8], (4, 5, 3)))
    >>> nm = photometric_stereo(images, L)
    >>> bool(np.allclose(nm.normals[2, 2], [0, 0, 1], atol=1e-6)), round(float(nm.albedo[2, 2]), 4)
    (True, 0.8)
    """
    if method not in PS_METHODS:
        raise PhotometricStereoError(f"method={method!r} is unknown; valid methods are {sorted(PS_METHODS)}")
    entry = PS_METHODS[method]
    images = np.asarray(images, dtype=np.float32)
    if images.ndim != 3:
        raise PhotometricStereoError(f"images must be (K lights, H, W), got an array of shape {images.shape}")
    k, h, w = images.shape
    L = _check_lights(light_dirs, k)
    if not isinstance(min_lights, (int, np.integer)) or min_lights < 3 or k < min_lights:
        raise PhotometricStereoError(f"min_lights must be an integer >= 3 and <= the {k} lights, got {min_lights!r}")
    dark_fraction = _check_dark_fraction(entry.default_dark_fraction if dark_fraction is None else dark_fraction)
    if not np.isfinite(images.sum()) and not np.isfinite(images).all():  # the sum is cheaper
        raise PhotometricStereoError("images contain NaN or inf values; replace them or exclude those pixels")
    mask = _bool_like(mask, (h, w), "mask")
    if mask is not None and not mask.any():
        raise PhotometricStereoError("mask selects no pixel")
    saturated = _bool_like(saturated, images.shape, "saturated")

    flat = images.reshape(k, h * w)
    sat = None if saturated is None else saturated.reshape(k, h * w)
    # A small mask: gather its pixels. A large one: solve every pixel, then invalidate those outside (cheaper).
    sel = np.flatnonzero(mask) if mask is not None and mask.mean() < 0.5 else None
    inside = None if mask is None or sel is not None else mask.reshape(h * w)
    if sel is not None:
        flat = np.ascontiguousarray(flat[:, sel])  # fancy indexing may return Fortran order: slow below
        sat = None if sat is None else np.ascontiguousarray(sat[:, sel])
    n = flat.shape[1]
    normals, albedo = np.empty((n, 3), np.float32), np.empty(n, np.float32)
    ok, n_lights = np.empty(n, bool), np.empty(n, np.uint16)
    step = max(_BLOCK // k, 256)
    for a in range(0, n, step):  # pixel blocks that stay in cache: several times faster than whole images
        b = min(a + step, n)
        blk = flat[:, a:b]
        usable = _usable(blk, None if sat is None else sat[:, a:b], dark_fraction, min_lights)
        m, n_used, ok_b = entry.func(blk, L, usable, min_lights=min_lights)
        if inside is not None:
            ok_b &= inside[a:b]
            n_used = n_used * inside[a:b]
        rho = albedo[a:b]
        np.sqrt(np.einsum("in,in->n", m, m), out=rho)
        np.logical_and(ok_b, rho > 0, out=ok[a:b])
        inv = np.divide(1, rho, out=np.zeros_like(rho), where=ok[a:b])
        for i in range(3):
            np.multiply(m[i], inv, out=normals[a:b, i])
        normals[a:b, 2] += ~ok[a:b]  # invalid pixels: m * 0 + (0, 0, 1)
        rho *= ok[a:b]
        n_lights[a:b] = n_used
    if sel is not None:  # scatter into full-size maps with the documented fill values
        normals, albedo, ok, n_lights = (_scatter(v, fill, sel, h * w) for v, fill in (
            (normals, (0.0, 0.0, 1.0)), (albedo, 0.0), (ok, False), (n_lights, 0)))
    return NormalMap(normals.reshape(h, w, 3), albedo.reshape(h, w), ok.reshape(h, w),
                     n_lights.reshape(h, w), channel)


def _scatter(v: np.ndarray, fill, sel: np.ndarray, size: int) -> np.ndarray:
    out = np.empty((size,) + v.shape[1:], v.dtype)
    out[:] = fill
    out[sel] = v
    return out


def _check_dark_fraction(dark_fraction) -> float:
    """``dark_fraction`` as a float in [0, 1) (NaN refused), else :class:`PhotometricStereoError`."""
    value = float(dark_fraction)
    if not 0.0 <= value < 1.0:
        raise PhotometricStereoError(f"dark_fraction must be in [0, 1), got {dark_fraction!r}")
    return value


def _check_lights(light_dirs, k: int) -> np.ndarray:
    L = np.asarray(light_dirs, dtype=np.float64)
    if L.ndim != 2 or L.shape[1] != 3:
        raise PhotometricStereoError(f"light_dirs must be (K, 3), got shape {L.shape}")
    if L.shape[0] != k:
        raise PhotometricStereoError(f"light_dirs has {L.shape[0]} rows but images hold {k} lights")
    if k < 3:
        raise PhotometricStereoError(f"photometric stereo needs at least 3 lights, got {k}")
    if not np.isfinite(L).all():
        raise PhotometricStereoError(f"light_dirs contain NaN or inf: {L.tolist()}")
    norms = np.linalg.norm(L, axis=1)
    if np.any(norms < 1e-9):
        raise PhotometricStereoError(f"light_dirs rows {np.flatnonzero(norms < 1e-9).tolist()} are zero vectors")
    L = L / norms[:, None]
    cond = _condition(L)
    if cond > MAX_CONDITION:
        raise PhotometricStereoError(
            f"light_dirs are coplanar or nearly so (condition number {cond:.3g} > {MAX_CONDITION:g}); "
            "the lights must not all lie in one plane through the origin")
    return L


def _bool_like(a, shape: tuple, name: str) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a)
    if a.shape != shape:
        raise PhotometricStereoError(f"{name} must be {shape}, got shape {a.shape}")
    return np.asarray(a, dtype=bool)


def _condition(L: np.ndarray) -> float:
    s = np.linalg.svd(L, compute_uv=False)
    return float(s[0] / s[2]) if s[2] > 0 else float("inf")


def _usable(I: np.ndarray, sat: np.ndarray | None, dark_fraction: float, min_lights: int = 3) -> np.ndarray:
    """(K, N) bool: not saturated, above the shadow threshold, topped up to ``min_lights`` (photometric_stereo)."""
    k = I.shape[0]
    s = int(0.05 * k)  # the reference is the (s+1)-th brightest non-saturated observation
    if dark_fraction == 0.0:
        ref = None
    elif s == 0:
        ref = I.max(axis=0)
        some = None if sat is None else np.flatnonzero(sat.any(axis=0))
        if some is not None and some.size:  # rare: recompute the maximum without the saturated values
            ref[some] = np.where(sat[:, some], -np.inf, I[:, some]).max(axis=0)
    else:
        ref = np.partition(I if sat is None else np.where(sat, -np.inf, I), k - 1 - s, axis=0)[k - 1 - s]
    usable = I > 0 if ref is None else I > dark_fraction * np.maximum(ref, 0)
    if sat is not None:
        np.greater(usable, sat, out=usable)  # usable & ~sat in one pass
    if ref is None:  # the threshold is the black level itself: nothing to top up
        return usable
    # Fewer than min_lights left: keep the min_lights brightest non-saturated ones above the black level, if any.
    count = usable.view(np.uint8).sum(axis=0, dtype=np.uint8 if k < 256 else np.int64)  # 10× count_nonzero
    short = np.flatnonzero((count < min_lights) & (ref > 0)) if count.min() < min_lights else np.empty(0, int)
    if short.size:  # (ref <= 0: nothing above the black level)
        cand = I[:, short] > 0
        if sat is not None:
            np.greater(cand, sat[:, short], out=cand)
        fix = cand.view(np.uint8).sum(axis=0, dtype=count.dtype) >= min_lights
        if fix.any():
            cols = short[fix]
            vals = np.where(cand[:, fix], I[:, cols], -np.inf)
            top = np.argpartition(vals, k - min_lights, axis=0)[k - min_lights:]  # (min_lights, n) light indices
            usable[:, cols] = False
            usable[top, cols[None, :]] = True
    return usable


def _lsq_Woodham1980(I, L, usable, *, min_lights=3):
    """Least squares on the usable observations of each pixel [1]_; m is (3, N)."""
    k, n = I.shape
    m = _pattern_pinv(L.tobytes(), None) @ I  # every pixel as if all its lights were usable
    n_used = np.full(n, k, dtype=np.int64)
    ok = np.ones(n, dtype=bool)
    if usable.all():
        return m, n_used, ok
    if k <= _GROUP_MAX_LIGHTS:
        code = _bit_codes(usable)
        rej = np.flatnonzero(code != (1 << k) - 1)
        code = code[rej]
        for pat in np.flatnonzero(np.bincount(code)):  # one pseudo-inverse per pattern of usable lights present
            idx = rej[code == pat]
            lights = np.flatnonzero((int(pat) >> np.arange(k)) & 1)
            n_used[idx] = lights.size
            P = _pattern_pinv(L.tobytes(), int(pat)) if lights.size >= min_lights else None
            if P is None:
                ok[idx] = False
                continue
            v = P @ np.take(I, idx, axis=1)[lights]
            for i in range(3):
                m[i, idx] = v[i]
        return m, n_used, ok
    rej = np.flatnonzero(~usable.all(axis=0))
    w = usable[:, rej]
    m[:, rej], ok[rej] = _weighted_solve(I[:, rej], L, w.astype(np.float32), min_lights)
    n_used[rej] = w.sum(axis=0)
    return m, n_used, ok


def _trimmed_irls_Tukey(I, L, usable, *, min_lights=3):
    """Trimmed least squares [2]_ refined by IRLS [4]_ with Tukey's biweight [3]_; m is (3, N)."""
    if I.shape[0] <= ROBUST_MIN_KEEP:  # no redundancy to trim: plain least squares with rejection
        return _lsq_Woodham1980(I, L, usable, min_lights=min_lights)
    n_valid = usable.sum(axis=0)
    # Trim by rank among each pixel's usable observations (unusable ones sort last, as NaN).
    srt = np.sort(np.where(usable, I, np.nan), axis=0)
    n_extra = np.maximum(n_valid - ROBUST_MIN_KEEP, 0)  # trim fractions of the redundant observations only
    n_dark, n_bright = (TRIM_DARK * n_extra).astype(np.int64), (TRIM_BRIGHT * n_extra).astype(np.int64)
    lo = np.take_along_axis(srt, np.minimum(n_dark, I.shape[0] - 1)[None], axis=0)[0]
    hi = np.take_along_axis(srt, np.clip(n_valid - 1 - n_bright, 0, None)[None], axis=0)[0]
    keep = usable & (I >= lo) & (I <= hi)
    w = keep.astype(np.float32)
    m, ok = _weighted_solve(I, L, w, min_lights)
    refine = ok & (keep.sum(axis=0) >= ROBUST_MIN_KEEP)
    L32 = L.astype(np.float32)
    for _ in range(IRLS_ITERATIONS):
        r = I - np.einsum("kj,jn->kn", L32, m)
        # Residual scale: 1.4826 × median |residual| over the observations in use (MAD) [4].
        support = w > 0
        absr = np.sort(np.where(support, np.abs(r), np.nan), axis=0)
        med = np.take_along_axis(absr, ((np.maximum(support.sum(axis=0), 1) - 1) // 2)[None], axis=0)[0]
        scale = 1.4826 * med + 1e-6 * np.sqrt(np.einsum("in,in->n", m, m)) + 1e-30
        u = r / (TUKEY_C * scale)
        w_new = 1 - u * u  # Tukey's biweight (1 - u²)² for |u| < 1, else 0
        np.maximum(w_new, 0, out=w_new)
        w_new *= w_new
        w_new *= keep
        m_new, ok_new = _weighted_solve(I, L, w_new, min_lights)
        acc = refine & ok_new
        step = np.abs(m_new - m)[:, acc].max(initial=0) / max(float(np.abs(m[:, acc]).max(initial=0)), 1e-30)
        m[:, acc], w[:, acc] = m_new[:, acc], w_new[:, acc]
        if step < 1e-5:
            break
    return m, (w > 0).sum(axis=0), ok


def _weighted_solve(I, L, w, min_lights):
    """Batched weighted normal equations ``(L^T W L) m = L^T W I``; returns m (3, N) float32, ok (N,)."""
    iu = ([0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2])
    LL = (L[:, iu[0]] * L[:, iu[1]]).T.astype(np.float32)  # (6, K) unique entries of l l^T
    a, b, c, d, e, f = np.einsum("jk,kn->jn", LL, w).astype(np.float64)  # einsum, not BLAS (threads spin)
    x, y, z = np.einsum("kj,kn->jn", L.astype(np.float32), w * I).astype(np.float64)
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d  # adjugate of the symmetric 3×3 matrix
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    # cond(L^T W L) = cond(W^(1/2) L)^2 <= tr^3 / (4 det) (lambda_max <= tr, lambda_mid lambda_max <= tr^2 / 4);
    # the exact eigenvalues are computed only where this cheap bound exceeds the limit.
    tr = a + d + f
    ok = (det > 0) & ((w > 0).sum(axis=0) >= min_lights)
    doubt = np.flatnonzero(ok & (tr**3 > 4 * det * MAX_CONDITION**2))
    if doubt.size:
        A = np.stack([np.stack([a, b, c], -1), np.stack([b, d, e], -1), np.stack([c, e, f], -1)], -2)[doubt]
        ev = np.linalg.eigvalsh(A)
        ok[doubt] = ev[:, 0] * MAX_CONDITION**2 > ev[:, 2]
    det = np.where(ok, det, 1.0)
    m = np.stack([c00 * x + c01 * y + c02 * z, c01 * x + c11 * y + c12 * z, c02 * x + c12 * y + c22 * z])
    return (m / det).astype(np.float32), ok


@functools.lru_cache(maxsize=1024)
def _pattern_pinv(L_bytes: bytes, pattern: int | None) -> np.ndarray | None:
    """float32 pseudo-inverse of the lights in bit ``pattern`` (None: all), None if ill-conditioned."""
    L = np.frombuffer(L_bytes, dtype=np.float64).reshape(-1, 3)
    if pattern is not None:
        L = L[np.flatnonzero((pattern >> np.arange(L.shape[0])) & 1)]
    return None if _condition(L) > MAX_CONDITION else np.linalg.pinv(L).astype(np.float32)


def _bit_codes(usable: np.ndarray) -> np.ndarray:
    """(N,) uint8/uint16: bit k set when light k is usable (K <= 16)."""
    dtype = np.uint8 if usable.shape[0] <= 8 else np.uint16
    code = usable[0].astype(dtype)
    for k in range(1, usable.shape[0]):
        code |= usable[k].astype(dtype) << dtype(k)
    return code


_LSQ = PSMethod(_lsq_Woodham1980, 0.0, "least squares over the unsaturated observations above the shadow threshold [1]")
_ROBUST = PSMethod(_trimmed_irls_Tukey, 0.05,
                   "per-pixel trimmed least squares (darkest 30 %, brightest 5 % of the redundant observations) "
                   "refined by Tukey-biweight IRLS [2-4]")
#: Estimators by name: the generic names and the implementations' own names.
PS_METHODS: dict[str, PSMethod] = {"lsq": _LSQ, "Woodham1980": _LSQ, "robust": _ROBUST, "trimmed_irls_Tukey": _ROBUST}




def _first_name(entry: PSMethod) -> str:
    return next(name for name, e in PS_METHODS.items() if e is entry)


#: The estimators' canonical names (each one's first name in :data:`PS_METHODS`; the others are aliases): what
#: the user chooses from (``skinps reconstruct --ps-method``, the Reconstruction dock).
PS_METHOD_CHOICES = tuple(dict.fromkeys(map(_first_name, PS_METHODS.values())))


def canonical_ps_method(method: str) -> str:
    """The canonical name of the estimator ``method`` (``"Woodham1980"`` → ``"lsq"``); an unknown name raises
    :class:`PhotometricStereoError`."""
    if method not in PS_METHODS:
        raise PhotometricStereoError(f"PS method {method!r} is unknown; choose one of {list(PS_METHOD_CHOICES)} "
                                     f"(aliases: {sorted(set(PS_METHODS) - set(PS_METHOD_CHOICES))})")
    return _first_name(PS_METHODS[method])
