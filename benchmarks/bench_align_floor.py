"""Evidence: what limits ``--align`` on the Mitsuba motion bench and on real frames (issue 19, docs/motion-evidence.md).

Two questions, each answered by a measurement against an independent truth:

1. **The resampling floor.** The frames of ``tests/data/physics/motion/cross-3.npz`` (the mesh moved per exposure,
   exact truth at frame 0's pose) are warped back by the TRUE motion with other interpolations: bicubic (what
   :func:`~napari_skinps.reconstruction.alignment.warp_frames` does), Lanczos-4, bicubic followed by a Gaussian
   low-pass of σ px applied to EVERY frame, the reference too (the same effective blur in every frame), and a
   Fourier-shift warp (translation by phase ramps, rotation by three shears, each a per-row Fourier shift: Unser,
   Thévenaz & Yaroslavsky 1995, "Convolution-based interpolation for fast, high-quality rotation of images",
   IEEE TIP 4(10)) — exact for band-limited frames. Static and moving sets, mean angular error over R, G, B on
   one fixed mask (the scene's, eroded by 12 px).
2. **The spurious motion on still frames.** The aligner's estimate on the STATIC bench sets and on still UW frames,
   with its tile scatter: the z-score ``|shift| / (residual / √tiles)``, and the error with the estimated motion,
   with a significance test (frames below 3 σ left in place) and with none (identity).

The Fourier-shear warp lives here, not in the package: it was measured and not adopted (it is worse).
Run:  nice -n 10 python benchmarks/bench_align_floor.py   (≈ 3 min; writes benchmarks/results/align_floor.md)
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from unittest import mock

import cv2
import numpy as np
import scipy.fft as sfft

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

import test_motion_bench as bench  # noqa: E402
from _results import machine, write_results  # noqa: E402
from test_alignment_real import _ps_errors  # noqa: E402

from napari_skinps.io import native as io  # noqa: E402
from napari_skinps.reconstruction import alignment  # noqa: E402
from napari_skinps.reconstruction.motion_estimation import FrameMotion, _matrix  # noqa: E402
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, reconstruct  # noqa: E402

DATA = HERE.parent.parent / "shared" / "data"
SETS = ("images", "seq_model", "seq_worst")
ESTIMATE = alignment.estimate_motion  # the package's, before any patch


# ----------------------------------------------------------------------------------- warps
def _fourier_shift(a: np.ndarray, d: np.ndarray, axis: int) -> np.ndarray:
    """``a`` (H, W, C) sampled at index + d along ``axis`` (1: each row by d[row]; 0: each column by d[col])."""
    f = sfft.rfftfreq(a.shape[axis])
    ramp = np.exp(2j * np.pi * (f[None, :] * d[:, None] if axis == 1 else f[:, None] * d[None, :]))[..., None]
    return sfft.irfft(sfft.rfft(a, axis=axis, workers=-1) * ramp, n=a.shape[axis], axis=axis, workers=-1)


def fourier_warp(src: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``out(p) = src(A p + b)`` for ``M = [A | b]`` (col, row), ``A`` a rotation: translation by two Fourier
    shifts, rotation ``R(α) = S_x(−tan α/2) S_y(sin α) S_x(−tan α/2)`` about the centre, on a reflect-padded copy."""
    a = np.asarray(src, np.float64).reshape(src.shape[0], src.shape[1], -1)
    H, W = a.shape[:2]
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    t = M[:, :2] @ c + M[:, 2] - c
    alpha = np.arctan2(M[1, 0], M[0, 0])
    pad = int(np.ceil(np.abs(t).max() + max(H, W))) // 4 + 8
    a = np.pad(a, ((pad, pad), (pad, pad), (0, 0)), mode="reflect")
    ys, xs = np.arange(a.shape[0]) - pad - c[1], np.arange(a.shape[1]) - pad - c[0]
    a = _fourier_shift(_fourier_shift(a, np.full(a.shape[0], t[0]), 1), np.full(a.shape[1], t[1]), 0)
    for d, axis in ((-np.tan(alpha / 2) * ys, 1), (np.sin(alpha) * xs, 0), (-np.tan(alpha / 2) * ys, 1)):
        a = _fourier_shift(a, d, axis)
    return a[pad:pad + H, pad:pad + W].astype(np.float32).reshape(src.shape)


def _warp_variant(kind: str, sigma: float = 0.0):
    """A drop-in for ``alignment.warp_frames``: the same coverage, the images warped by ``kind``; every frame
    (the reference too) low-passed by a Gaussian of ``sigma`` px."""
    original = alignment.warp_frames

    def warp(images, motions, *, mask=None, border_px=2):
        imgs = np.asarray(images)
        _, valid = original(images, motions, mask=mask, border_px=border_px)
        K, H, W = imgs.shape[:3]
        out = np.empty(imgs.shape, np.float32)
        for k, m in enumerate(motions):
            M = _matrix(m.dx_px, -m.dy_px, m.rotation_deg, ((W - 1) / 2, (H - 1) / 2))[:2]
            src = imgs[k].astype(np.float32)
            if kind == "fourier":
                w = fourier_warp(src, M)
            else:
                flag = cv2.INTER_LANCZOS4 if kind == "lanczos" else cv2.INTER_CUBIC
                w = cv2.warpAffine(src, M, (W, H), flags=flag | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
            if sigma:
                w = cv2.GaussianBlur(w, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
            out[k] = w.reshape(out[k].shape)
        return out, valid
    return warp


# ----------------------------------------------------------------------------------- scoring
def _score(scene, name, mask, *, motions=None, warp=None, estimator=None):
    """Mean angular error (°) of the sequential set ``name`` reconstructed with ``align=True`` (the estimator's
    motion, ``estimator``'s, or ``motions``; ``warp_frames``, or ``warp``), and the alignment report's frames."""
    est = (lambda *a, **k: motions) if motions is not None else estimator or ESTIMATE
    with mock.patch.object(alignment, "estimate_motion", est), \
            mock.patch.object(alignment, "warp_frames", warp or alignment.warp_frames):
        rec = reconstruct(bench.acquisition(scene, name, False), ReconstructionSettings(align=True))
    return bench.score(scene, rec, mask)["angle"], rec.parameters["alignment"]["frames"]


def _true(poses, name):
    rows = poses.get(name, np.zeros((12, 3)))
    return tuple(FrameMotion(i, *map(float, r), 1.0, 0.0, 0) for i, r in enumerate(rows))


def _significant(z: float | None):
    """``estimate_motion`` whose frames moving less than ``z`` × (tile residual / √tiles) at the tiles' reach
    are left in place (None: all warped)."""
    def est(frames, **k):
        out = []
        for m in ESTIMATE(frames, **k):
            reach = np.hypot(m.dx_px, m.dy_px) + np.deg2rad(abs(m.rotation_deg)) * 0.35 * max(frames.shape[1:])
            keep = z is None or reach > z * m.residual_px / np.sqrt(max(m.tiles, 1))
            out.append(m if keep else dataclasses.replace(m, dx_px=0.0, dy_px=0.0, rotation_deg=0.0))
        return tuple(out)
    return est


def scene_mask_poses():
    """The Mitsuba motion scene, its mask eroded 12 px (every frame sees it) and the true poses of each set."""
    scene = bench.load_bench_scene(bench.PATH)
    mask = cv2.erode(scene.mask.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool)
    with np.load(bench.PATH) as z:
        poses = {k: z[f"poses_{k}"].astype(float) for k in SETS[1:]}
    return scene, mask, poses


def main() -> int:
    scene, mask, poses = scene_mask_poses()
    rows = [f"## 1. Warped by the TRUE motion (Mitsuba bench, {mask.sum()} px, mean over R, G, B)", "",
            "| warp | static (identity motion) | moving (model) | worst case (6 px / ±1°) |", "|---|---:|---:|---:|"]
    variants = [("bicubic (`warp_frames`)", None), ("Lanczos-4", _warp_variant("lanczos")),
                ("Fourier shift + three shears", _warp_variant("fourier"))]
    variants += [(f"bicubic + Gaussian σ {s} px on every frame", _warp_variant("cubic", s)) for s in (0.3, 0.5)]
    for label, warp in variants:
        errs = [_score(scene, name, mask, motions=_true(poses, name), warp=warp)[0] for name in SETS]
        rows.append(f"| {label} | " + " | ".join(f"{e:.2f}°" for e in errs) + " |")
        print(rows[-1], flush=True)
    rows += ["", "## 2. The estimated motion, and with a significance test (Mitsuba bench)", "",
             "| estimate | static | moving (model) | worst case | largest shift error px (static / model / worst) |",
             "|---|---:|---:|---:|---|"]
    for label, z in (("estimated (default)", None), ("estimated, frames < 3 σ left in place", 3.0)):
        errs, shifts = [], []
        for name in SETS:
            e, frames = _score(scene, name, mask, estimator=_significant(z))
            est = np.array([[f["dx_px"], f["dy_px"]] for f in frames])
            true = np.array([[m.dx_px, m.dy_px] for m in _true(poses, name)])
            errs.append(e)
            shifts.append(np.abs(est - true).max())
        rows.append(f"| {label} | " + " | ".join(f"{e:.2f}°" for e in errs) + " | "
                    + " / ".join(f"{s:.3f}" for s in shifts) + " |")
        print(rows[-1], flush=True)
    rows += ["", "## 3. Still real frames aligned (UW psmImages, grey PS against the static set's own PS)", "",
             "| object | largest spurious shift px | z-scores of the 11 frames (shift / (residual / √tiles)) | "
             "aligned, all warped | aligned, frames < 3 σ left in place |", "|---|---:|---|---:|---:|"]
    for obj in ("cat", "horse", "buddha"):
        acq = io.load_uw_psm(DATA / "uw_psmimages" / f"{obj}.txt")
        res, motions = {}, {}
        for z in (None, 3.0):
            with mock.patch.object(alignment, "estimate_motion", _significant(z)):
                aligned, result = alignment.align_acquisition(acq)
            res[z] = _ps_errors({"static": acq, "aligned": aligned}, {"s": "static"}, acq.mask & result.valid)
            motions[z] = result.motions
        zs = [np.hypot(m.dx_px, m.dy_px) / max(m.residual_px / np.sqrt(max(m.tiles, 1)), 1e-9)
              for m in motions[None][1:]]
        spurious = max(np.hypot(m.dx_px, m.dy_px) for m in motions[None])
        rows.append(f"| {obj} | {spurious:.2f} | {min(zs):.1f}–{max(zs):.1f} | {res[None][('aligned', 's')]:.2f}° | "
                    f"{res[3.0][('aligned', 's')]:.2f}° |")
        print(rows[-1], flush=True)
    write_results(HERE / "results" / "align_floor.md",
                  ["# What limits `--align` (`benchmarks/bench_align_floor.py`)", "", f"{machine()}.", "", *rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
