"""Speed of the calibration steps at the thesis rig's size (not a test). Run:
``python benchmarks/bench_calibration.py [--size 1000] [--repeats 3]``; writes ``benchmarks/results/calibration.md``.

Each step is timed with ``time.perf_counter`` (best of ``repeats`` after one warm-up run) on synthetic inputs:
a size × size RGB chart image (rendered ColorChecker under a perspective), a 4-light × size × size × RGB
acquisition for the flat field, unmixing and :func:`apply_calibration`.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from napari_skinps.acquisition import Acquisition
from napari_skinps.calibration.exposure import crosstalk_matrix, unmix
from napari_skinps.calibration.file import Calibration, apply_calibration
from napari_skinps.calibration.flatfield import correct_flat_field, flat_field
from napari_skinps.calibration.colour_checker import detect_chart, patch_statistics, render_chart
from napari_skinps.calibration.colour_correction import apply_colour_correction, fit_colour_correction

from _results import write_results  # benchmarks/_results.py (this folder is on sys.path)

RESULTS = Path(__file__).resolve().parent / "results" / "calibration.md"


def best(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.size
    corners = np.array([[0.2, 0.15], [0.15, 0.85], [0.8, 0.88], [0.85, 0.1]]) * n
    chart = render_chart((n, n), corners, supersample=2)
    a = np.radians(8.0)  # the detector wants a chart seen nearly face-on (rotation is fine): docs/calibration.md
    upright = np.array([[-0.3, -0.45], [-0.3, 0.45], [0.3, 0.45], [0.3, -0.45]]) * n
    rotated = upright @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]).T + n / 2
    chart_rotated = render_chart((n, n), rotated, supersample=2)
    stats = patch_statistics(chart, corners)
    ccm = fit_colour_correction(stats)
    rng = np.random.default_rng(0)
    white = (0.5 + 0.05 * rng.random((4, n, n, 3))).astype(np.float32)
    ff = flat_field(white, degree=4)
    xt = crosstalk_matrix(np.array([[1.0, 0.1, 0.02], [0.08, 1.0, 0.1], [0.02, 0.1, 1.0]]))
    acq = Acquisition((white * 40000).astype(np.uint16), ("red", "green", "blue"),
                      np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1.0]]))
    cal = Calibration(crosstalk=xt, flat_field=ff, channels=("red", "green", "blue"))
    steps = [
        ("detect_chart (colour-checker-detection)", lambda: detect_chart(chart_rotated)),
        ("patch_statistics (warp + medians)", lambda: patch_statistics(chart, corners)),
        ("fit_colour_correction (3 × 3 + ΔE2000)", lambda: fit_colour_correction(stats)),
        ("apply_colour_correction (image)", lambda: apply_colour_correction(chart, ccm)),
        ("flat_field (4 lights × RGB, degree 4)", lambda: flat_field(white, degree=4)),
        ("correct_flat_field (4 × RGB)", lambda: correct_flat_field(white, ff)),
        ("unmix (4 × RGB)", lambda: unmix(white, xt)),
        ("apply_calibration (crosstalk + flat field, uint16)", lambda: apply_calibration(acq, cal)),
    ]
    rows = [(name, best(fn, args.repeats)) for name, fn in steps]
    lines = [f"# Calibration steps at {n} × {n} px", "",
             f"`python benchmarks/bench_calibration.py --size {n} --repeats {args.repeats}` — best of "
             f"{args.repeats}; {platform.processor() or platform.machine()}, {os.cpu_count()} CPU(s) shared with "
             f"other jobs (load average {', '.join(f'{x:.1f}' for x in os.getloadavg())} at the end), "
             f"Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}.", "",
             "| step | time (s) |", "|---|---:|"]
    lines += [f"| {name} | {t:.3f} |" for name, t in rows]
    write_results(RESULTS, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
