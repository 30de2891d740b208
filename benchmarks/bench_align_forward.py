"""Evidence: a forward-model multi-frame PS against the warp (issue 19, docs/motion-evidence.md "What was tried").

The warp resamples the moved frames into the reference grid. The forward model never resamples the data: the
unknowns ``b = ρ n`` (3 per pixel and channel) live on the reference grid, ``s`` times finer with ``upsample``,
and every observation ``I_j`` is compared in its OWN frame's grid with the model's image under its light,
resampled by the frame's Euclidean motion: ``min_b Σ_j ||m_j ⊙ (W_j (B l_j) − I_j)||²``. ``W_j`` is a sparse
matrix (bilinear weights, the pixel-area overlap of a pixel-constant model under a shift, or OpenCV's bicubic;
with ``s > 1`` the mean of ``s × s`` sub-samples of the frame pixel's footprint, box integration of the finer
model), ``m_j`` the observation's saturation/shadow mask. The linear least-squares problem is solved by LSQR
(Paige & Saunders 1982, ACM TOMS 8(1)), warm-started from the warped-data PS, damped toward it; the reference
pixels are the mean of their fine cells. The solution is rendered under the aligned lights so the pipeline's PS
returns it.

Measured: on the Mitsuba motion bench (``tests/data/physics/motion/cross-3.npz``, exact truth; one fixed mask,
the scene's eroded by 12 px, mean over R, G, B) with the TRUE and the estimated motion; on UW cat and horse moved
by the real-data test's track (grey PS against the static set's own PS). Not adopted (it does not help enough,
and hurts on real frames), so the code lives here, not in the package.

Run:  nice -n 10 python benchmarks/bench_align_forward.py   (≈ 11 min; writes benchmarks/results/align_forward.md)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from unittest import mock

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, lsqr

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

import test_alignment_real as real_test  # noqa: E402
import test_motion_bench as bench  # noqa: E402
from _results import machine, write_results  # noqa: E402
from bench_align_floor import SETS, _true, scene_mask_poses  # noqa: E402

from napari_skinps.io import native as io  # noqa: E402
from napari_skinps.reconstruction import alignment  # noqa: E402
from napari_skinps.reconstruction.motion_estimation import FrameMotion, _matrix  # noqa: E402
from napari_skinps.reconstruction.pipeline import reconstruct  # noqa: E402

ESTIMATE = alignment.estimate_motion
DATA = HERE.parent.parent / "shared" / "data"
REAL = ("cat", "horse")
#: (kernel, upsample, damp, LSQR iterations, warm start)
VARIANTS = (("bilinear", 1, 0.0, 30, "constant"), ("bicubic", 1, 0.3, 30, "constant"),
            ("bilinear", 2, 0.3, 30, "constant"), ("bilinear", 2, 0.0, 2, "cubic"))


# ----------------------------------------------------------------------------------- the forward model
def _taps(t: np.ndarray, kernel: str):
    """(offsets, (n, taps) weights) of 1-D interpolation at positions ``t`` (bicubic: Keys a = −0.75, OpenCV's)."""
    i0 = np.floor(t)
    f = t - i0
    if kernel == "bilinear":
        return i0, np.array([0, 1]), np.stack([1 - f, f], axis=1)
    a = -0.75
    d = np.stack([1 + f, f, 1 - f, 2 - f], axis=1)
    w = np.where(d <= 1, ((a + 2) * d - (a + 3)) * d * d + 1, ((a * d - 5 * a) * d + 8 * a) * d - 4 * a)
    return i0, np.array([-1, 0, 1, 2]), w


def resampling_matrix(shape, dx_px: float, dy_px: float, rotation_deg: float, kernel: str = "bilinear",
                      upsample: int = 1):
    """The sparse ``(N, N·s²)`` matrix sampling a reference-grid image (``s = upsample`` times finer) at the
    pixels of a frame moved by (dx, dy (y up), rotation) — the adjoint direction of ``alignment.warp_frames``.
    With ``s > 1`` each frame pixel is the mean of ``s × s`` sub-samples of its footprint (box integration of
    the finer model); with no motion that is exactly the mean of the ``s × s`` fine cells.

    Returns
    -------
    W : scipy.sparse.csr_matrix
    inside : (H, W) bool ndarray
        The frame pixels whose kernel lies inside the reference grid (others have empty rows).
    """
    H, Wd = shape
    s = int(upsample)
    Hf, Wf = H * s, Wd * s
    Minv = np.linalg.inv(_matrix(dx_px, -dy_px, rotation_deg, ((Wd - 1) / 2, (H - 1) / 2)))
    r, c = np.mgrid[0:H, 0:Wd]
    d = (np.arange(s) + 0.5) / s - 0.5  # sub-sample offsets within a pixel
    rows_all, cols_all, vals_all, inside = [], [], [], np.ones(H * Wd, bool)
    for dr in d:
        for dc in d:
            x = Minv[0, 0] * (c + dc) + Minv[0, 1] * (r + dr) + Minv[0, 2]
            y = Minv[1, 0] * (c + dc) + Minv[1, 1] * (r + dr) + Minv[1, 2]
            # to fine-grid coordinates (fine cell i covers [i/s, (i+1)/s) − 0.5 of the coarse pixel axis)
            x0, ox, wx = _taps(s * (x.ravel() + 0.5) - 0.5, kernel)
            y0, oy, wy = _taps(s * (y.ravel() + 0.5) - 0.5, kernel)
            inside &= (x0 + ox[0] >= 0) & (x0 + ox[-1] <= Wf - 1) & (y0 + oy[0] >= 0) & (y0 + oy[-1] <= Hf - 1)
            cols = (y0[:, None, None] + oy[None, :, None]) * Wf + x0[:, None, None] + ox[None, None, :]
            cols_all.append(np.clip(cols, 0, Hf * Wf - 1).astype(np.int64))
            vals_all.append(wy[:, :, None] * wx[:, None, :] / s ** 2)
            rows_all.append(np.broadcast_to(np.arange(H * Wd)[:, None, None], cols.shape))
    vals = np.stack(vals_all) * inside[None, :, None, None]
    W = sp.csr_matrix((vals.ravel(), (np.stack(rows_all).ravel(), np.stack(cols_all).ravel())),
                      shape=(H * Wd, Hf * Wf))
    W.eliminate_zeros()
    return W, inside.reshape(H, Wd)


def forward_ps(observations, lights, matrices, usable, x0, *, iterations: int = 30, damp: float = 0.0):
    """``B`` (N, 3) minimising ``Σ_j ||m_j (W_j B l_j − I_j)||²`` from the warm start ``x0``.

    Parameters
    ----------
    observations : (J, N) float array — every observation in its own frame's grid, flattened.
    lights : (J, 3) — each observation's light in the reference pose (times its intensity).
    matrices : sequence of J sparse (N, N) resampling matrices.
    usable : (J, N) bool — not saturated, not in shadow, inside the reference grid.
    x0 : (N, 3) — the warm start (the warped-data PS solution).
    iterations, damp : LSQR's iteration limit and damping (of the correction to ``x0``).
    """
    I = np.asarray(observations, np.float64)
    L = np.asarray(lights, np.float64)
    m = np.asarray(usable, bool).astype(np.float64)
    J, N = I.shape
    Nu = matrices[0].shape[1]  # unknown pixels (N·s² on an s× finer grid)
    Wt = [Wj.T.tocsr() for Wj in matrices]

    def mv(x):
        X = x.reshape(Nu, 3)
        return np.concatenate([m[j] * (matrices[j] @ (X @ L[j])) for j in range(J)])

    def rmv(r):
        r = r.reshape(J, N) * m
        out = np.zeros((Nu, 3))
        for j in range(J):
            out += (Wt[j] @ r[j])[:, None] * L[j][None, :]
        return out.ravel()

    A = LinearOperator((J * N, 3 * Nu), matvec=mv, rmatvec=rmv, dtype=np.float64)
    sol = lsqr(A, (m * I).ravel(), damp=damp, x0=np.asarray(x0, np.float64).ravel(), iter_lim=iterations)
    return sol[0].reshape(Nu, 3)


def forward_images(acq, motions, order, lights, warped, *, kernel: str = "bilinear", iterations: int = 30,
                   dark_fraction: float = 0.05, upsample: int = 1, damp: float = 0.0, warm: str = "constant"):
    """(K, H, W, C) float32 images on the reference grid rendered from the forward-model ``B`` of each channel,
    under ``lights`` (what the aligned acquisition carries), so the pipeline's PS returns ``B``.

    Parameters
    ----------
    acq : Acquisition — the unaligned frames.
    motions : per exposure: per image when ``order`` is None, else per (image, channel) of ``order``.
    order : [(image, channel index)] in capture order, or None (an image's channels moved together).
    lights : (K, 3) the aligned acquisition's lights; warped : (K, H, W, C) the warped frames (warm start).
    """
    K, H, W, C = acq.images.shape
    N = H * W
    order = order or [(k, c) for k in range(K) for c in range(C)]
    per = {(k, c): motions[j if len(motions) == len(order) else k] for j, (k, c) in enumerate(order)}
    li = None if acq.light_intensities is None else np.broadcast_to(
        np.asarray(acq.light_intensities, np.float64).reshape(K, -1), (K, C))
    sat = None if acq.saturation_level is None else 0.98 * float(acq.saturation_level)
    cache: dict = {}
    out = np.empty((K, H, W, C), np.float32)
    for c in range(C):
        scale = np.ones(K) if li is None else li[:, c]
        L = np.asarray(lights, np.float64) * scale[:, None]
        Iw = warped[..., c].reshape(K, N).astype(np.float64)
        x0 = np.linalg.lstsq(L, Iw, rcond=None)[0].T  # (N, 3): every light, the warped data
        if upsample > 1 and warm == "constant":  # pixel-constant: its fine cells' mean is the warm start itself
            x0 = x0.reshape(H, W, 3).repeat(upsample, 0).repeat(upsample, 1).reshape(-1, 3)
        elif upsample > 1:
            x0 = cv2.resize(x0.reshape(H, W, 3).astype(np.float32), (W * upsample, H * upsample),
                            interpolation=cv2.INTER_CUBIC).reshape(-1, 3).astype(np.float64)
        bright = Iw.max(axis=0).reshape(H, W).repeat(upsample, 0).repeat(upsample, 1).ravel()
        obs, Ls, Ws, use = [], [], [], []
        for k in range(K):
            m = per[(k, c)]
            key = (m.dx_px, m.dy_px, m.rotation_deg)
            if key not in cache:
                cache[key] = resampling_matrix((H, W), *key, kernel=kernel, upsample=upsample)
            Wk, inside = cache[key]
            # this exposure's own light in the reference pose (``lights`` hold the image's mean rotation)
            lk = _rot_z(acq.light_dirs[k], -np.deg2rad(m.rotation_deg))
            I = acq.images[k, ..., c].reshape(N).astype(np.float64)
            u = inside.ravel() & (I > 0) & (I > dark_fraction * (Wk @ bright))
            if sat is not None:
                u &= I < sat
            obs.append(I), Ls.append(lk * scale[k]), Ws.append(Wk), use.append(u)
        B = forward_ps(np.stack(obs), np.stack(Ls), Ws, np.stack(use), x0, iterations=iterations, damp=damp)
        if upsample > 1:  # the reference pixels: the mean of their fine cells
            B = B.reshape(H, upsample, W, upsample, 3).mean(axis=(1, 3)).reshape(N, 3)
        out[..., c] = np.maximum(B @ L.T, 0).T.reshape(K, H, W)
    return out


def _rot_z(v, a: float) -> np.ndarray:
    x, y, z = v
    return np.array([np.cos(a) * x - np.sin(a) * y, np.sin(a) * x + np.cos(a) * y, z])



# ----------------------------------------------------------------------------------- scoring
def mitsuba(scene, name, mask, motions, options):
    """(warp, forward) mean angular error (°) and the forward solve's seconds on the bench set ``name``."""
    acq = bench.acquisition(scene, name, False)
    est = (lambda *a, **k: motions) if motions is not None else ESTIMATE
    with mock.patch.object(alignment, "estimate_motion", est):
        aligned, result = alignment.align_acquisition(acq)
    t0 = time.perf_counter()
    imgs = forward_images(acq, result.motions, alignment._exposure_order(acq), aligned.light_dirs, aligned.images,
                          **options)
    seconds = time.perf_counter() - t0
    return (bench.score(scene, reconstruct(aligned), mask)["angle"],
            bench.score(scene, reconstruct(aligned.replace(images=imgs)), mask)["angle"], seconds)


def real(obj, options, true: bool):
    """UW psmImages ``obj`` moved by the real-data test's track (bicubic), aligned by the true or the estimated
    motion: (warp, forward) grey least-squares PS error against the static set's own PS, and seconds."""
    acq = io.load_uw_psm(DATA / "uw_psmimages" / f"{obj}.txt")
    track = real_test._track(acq.n_lights)
    moving = real_test._warp(acq, track)
    motions = tuple(FrameMotion(i, *map(float, r), 1.0, 0.0, 0) for i, r in enumerate(track))
    with mock.patch.object(alignment, "estimate_motion", (lambda *a, **k: motions) if true else ESTIMATE):
        aligned, result = alignment.align_acquisition(moving)
    t0 = time.perf_counter()
    imgs = forward_images(moving, result.motions, None, aligned.light_dirs, aligned.images, **options)
    seconds = time.perf_counter() - t0
    sets = {"static": acq, "warp": aligned, "forward": aligned.replace(images=imgs)}
    err = real_test._ps_errors(sets, {"s": "static"}, acq.mask & result.valid)
    return err[("warp", "s")], err[("forward", "s")], seconds


def _label(v) -> str:
    kernel, up, damp, it, warm = v
    return f"{kernel}, s = {up}, damp {damp}, {it} it., warm start {warm}"


def main() -> int:
    scene, mask, poses = scene_mask_poses()
    rows = [f"## 1. Mitsuba bench ({mask.sum()} px, mean over R, G, B): warp / forward model", "",
            "| forward model | motion | static | moving (model) | worst case (6 px / ±1°) | solve s (192², 12 exposures) |",
            "|---|---|---:|---:|---:|---:|"]
    for v in VARIANTS:
        options = dict(kernel=v[0], upsample=v[1], damp=v[2], iterations=v[3], warm=v[4])
        for label, true in (("true", True), ("estimated", False)):
            errs = [mitsuba(scene, name, mask, _true(poses, name) if true else None, options) for name in SETS]
            rows.append(f"| {_label(v)} | {label} | " + " | ".join(f"{w:.2f}° / {f:.2f}°" for w, f, _ in errs)
                        + f" | {max(e[2] for e in errs):.1f} |")
            print(rows[-1], flush=True)
    rows += ["", "## 2. UW psmImages moved by ±6 px / ±1° (bicubic): grey PS against the static PS, warp / forward",
             "", "| forward model | object | true motion | estimated motion | solve s (512×340, 12 × RGB) |",
             "|---|---|---:|---:|---:|"]
    for v in VARIANTS[1:3]:
        options = dict(kernel=v[0], upsample=v[1], damp=v[2], iterations=v[3], warm=v[4])
        for obj in REAL:
            (wt, ft, _), (we, fe, sec) = real(obj, options, True), real(obj, options, False)
            rows.append(f"| {_label(v)} | {obj} | {wt:.2f}° / {ft:.2f}° | {we:.2f}° / {fe:.2f}° | {sec:.0f} |")
            print(rows[-1], flush=True)
    write_results(HERE / "results" / "align_forward.md",
                  ["# A forward-model multi-frame PS against the warp (`benchmarks/bench_align_forward.py`)", "",
                   f"{machine()}.", "", *rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
