"""Benchmark: motion compensation of 12 frames at 1000² beside the plain reconstruction, in the same run.

Target (issue 19): alignment of 12 frames at 1000² ≤ 1 s. The acquisition is a 65 mm skin patch (the bundled
sample's surface generator, 0.065 mm pixels) rendered under a ring of 12 lights, each frame from the surface moved
by ``synthetic.motion.MotionModel`` (drift 4 px/s, tremor 0.3 px, breathing 2 px, sway 0.5°) over a 0.6 s sequence
(cast shadows and noise on; interreflection and subsurface off to keep the render short). The table gives the
alignment's steps (registration images, motion estimation, warping), the plain reconstruction (R, G, B, DCT) and
the reconstruction with ``align=True``, and the accuracy: the largest error of the estimated motion at the frame's
corners and the mean angular error with and without alignment. Writes ``benchmarks/results/align.md``.

Run:  nice -n 10 python benchmarks/bench_align.py [--repeats 5] [--side 1000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import machine, write_results  # noqa: E402

from napari_skinps.reconstruction.alignment import estimate_motion, registration_frames, warp_frames  # noqa: E402
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, evaluate, reconstruct  # noqa: E402
from napari_skinps.synthetic.motion import MotionModel, motion_track, relative_motion, render_moving  # noqa: E402
from napari_skinps.synthetic.rendering import light_ring  # noqa: E402
from napari_skinps.synthetic.skin_surface import skin_height_field  # noqa: E402

MODEL = MotionModel(drift_px_per_s=4.0, tremor_px=0.3, breathing_px=2.0, rotation_deg=0.5, seed=4)


def corner_error(motions, truth, side) -> float:
    """Largest distance (px) between estimated and true positions of the frame corners."""
    c = (side - 1) / 2
    pts = np.array([[-c, -c], [c, -c], [-c, c], [c, c]])

    def place(row):
        a = np.deg2rad(row[2])
        return pts @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]).T + row[:2]
    return max(float(np.abs(place([m.dx_px, m.dy_px, m.rotation_deg]) - place(t)).max())
               for m, t in zip(motions, truth))


def best_and_median(fn, repeats):
    fn()  # warm-up: FFT plans, caches, page faults
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--side", type=int, default=1000)
    ap.add_argument("--output", type=Path, default=Path(__file__).resolve().parent / "results" / "align.md")
    args = ap.parse_args(argv)
    side, margin, k = args.side, 24, 12
    ps = 65.0 / side
    track = motion_track(np.linspace(0.0, 0.6, k), MODEL)
    surf = skin_height_field((side + 2 * margin,) * 2, pixel_size_mm=ps, seed=1)
    acq = render_moving(surf.height_mm, track, pixel_size_mm=ps, light_dirs=light_ring(k, 40), margin_px=margin,
                        channels=("red", "green", "blue"), interreflection=False, subsurface=False)
    frames = registration_frames(acq)
    t_frames = best_and_median(lambda: registration_frames(acq), args.repeats)
    t_est = best_and_median(lambda: estimate_motion(frames), args.repeats)
    motions = t_est[2]
    t_warp = best_and_median(lambda: warp_frames(acq.images, motions), args.repeats)
    plain = best_and_median(lambda: reconstruct(acq, ReconstructionSettings(integrator="dct")), args.repeats)
    aligned = best_and_median(lambda: reconstruct(acq, ReconstructionSettings(integrator="dct", align=True)),
                              args.repeats)
    err = [max(e["mean_angular_error_deg"] for e in evaluate(r[2]).values()) for r in (plain, aligned)]
    align_med = t_frames[0] + t_est[0] + t_warp[0]
    align_best = t_frames[1] + t_est[1] + t_warp[1]
    truth = relative_motion(track)
    lines = [
        f"# Motion compensation at {side}² × {k} frames (`benchmarks/bench_align.py`)", "",
        f"{machine()}. Command: `nice -n 10 python benchmarks/bench_align.py --repeats {args.repeats}`.", "",
        f"Motion (`{MODEL}`): largest shift {np.hypot(*truth[:, :2].T).max():.1f} px, largest rotation "
        f"{np.abs(truth[:, 2]).max():.2f}° relative to frame 0.", "",
        "| step | median ms | best ms |", "|---|---:|---:|",
        f"| registration images (channels summed) | {1e3 * t_frames[0]:.0f} | {1e3 * t_frames[1]:.0f} |",
        f"| motion estimation (11 frames) | {1e3 * t_est[0]:.0f} | {1e3 * t_est[1]:.0f} |",
        f"| warping (12 × R, G, B, bicubic) | {1e3 * t_warp[0]:.0f} | {1e3 * t_warp[1]:.0f} |",
        f"| **alignment** (the three) | **{1e3 * align_med:.0f}** | **{1e3 * align_best:.0f}** |",
        f"| plain reconstruction (R, G, B, DCT) | {1e3 * plain[0]:.0f} | {1e3 * plain[1]:.0f} |",
        f"| reconstruction with `align=True` | {1e3 * aligned[0]:.0f} | {1e3 * aligned[1]:.0f} |", "",
        f"Largest error of the estimated motion at the frame corners: {corner_error(motions, truth, side):.3f} px. "
        f"Worst channel's mean angular error: {err[0]:.2f}° without alignment, {err[1]:.2f}° with.", "",
        f"Alignment of {k} frames: **{align_med:.2f} s (median), {align_best:.2f} s (best)**; target ≤ 1 s: "
        f"{'met' if align_med <= 1.0 else 'missed'}.",
    ]
    write_results(args.output, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
