"""Benchmark: measure() on a 1000 × 1000 rendered skin height map (target ≤ 1 s for areal parameters +
segmentation + wrinkle metrics). Writes benchmarks/results/measure.md.

Run: ``.venv/bin/python benchmarks/bench_measure.py [--repeat 3]``. Each stage is timed on its own (best of
``--repeat``) and the whole :func:`napari_skinps.roughness.measurement.measure` call end to end.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from napari_skinps.roughness.filters import areal_filter, remove_form
from napari_skinps.roughness.fractal import fractal_dimension
from napari_skinps.roughness.measurement import MeasurementSettings, measure
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.roughness.areal import AREAL_FAMILIES, areal_parameters
from napari_skinps.wrinkles.segmentation import segment_wrinkles
from napari_skinps.wrinkles.metrics import measure_wrinkles

from _results import write_results  # benchmarks/_results.py (this folder is on sys.path)

OUT = Path(__file__).parent / "results" / "measure.md"


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--size", type=int, default=1000)
    args = ap.parse_args(argv)
    n, dx = args.size, 65.0 / args.size
    surf = skin_surface_for(SkinSampleSettings(shape=(n, n), pixel_size_mm=dx, seed=0))
    z = surf.height_mm
    lc, ls = 2.5, 0.13
    rows = []
    t_form, zf = best(lambda: remove_form(z, method="plane"), args.repeat)
    rows.append(("form removal (plane)", t_form))
    t_filt, sl = best(lambda: areal_filter(zf, cutoff_mm=lc, short_cutoff_mm=ls, kind="bandpass",
                                           pixel_size_mm=dx), args.repeat)
    rows.append((f"S-L band-pass λs {ls} mm, λc {lc} mm", t_filt))
    t_areal = 0.0
    for fam in AREAL_FAMILIES:
        t, _ = best(lambda: areal_parameters(sl, pixel_size_mm=dx, families=[fam]), args.repeat)
        rows.append((f"areal family {fam}", t))
        t_areal += t
    t_seg, labels = best(lambda: segment_wrinkles(z, pixel_size_mm=dx, method="watershed"), args.repeat)
    rows.append(("segmentation (watershed)", t_seg))
    t_wr, table = best(lambda: measure_wrinkles(z, labels, pixel_size_mm=dx), args.repeat)
    rows.append((f"wrinkle metrics ({len(table['label'])} wrinkles)", t_wr))
    t_frac = 0.0
    for m in ("power_spectrum", "cube_counting"):
        t, _ = best(lambda: fractal_dimension(sl, pixel_size_mm=dx, method=m), args.repeat)
        rows.append((f"fractal dimension ({m})", t))
        t_frac += t
    settings = MeasurementSettings(short_cutoff_mm=ls, cutoff_mm=lc, fractal_methods=())
    t_all, rep = best(lambda: measure(z, pixel_size_mm=dx, settings=settings), args.repeat)
    full = MeasurementSettings(short_cutoff_mm=ls, cutoff_mm=lc)
    t_full, _ = best(lambda: measure(z, pixel_size_mm=dx, settings=full), args.repeat)
    r = rep.rois[0]
    target_part = t_areal + t_seg + t_wr
    slowest = max(rows, key=lambda row: row[1])
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        "# Benchmark: per-ROI measurement (`benchmarks/bench_measure.py`)",
        "",
        f"Input: rendered skin height `skin_surface_for(SkinSampleSettings(shape=({n}, {n}), pixel_size_mm={dx:.4g}, "
        f"seed=0))`, {n} × {n} px over 65 mm; one whole-map ROI; best of {args.repeat} runs.",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs "
        f"(shared with other jobs; load average {load} at the end of the run), Python "
        f"{platform.python_version()}, numpy {np.__version__}. A load above the CPU count inflates every time.",
        "",
        "| stage | time (s) |",
        "|---|---:|",
        *[f"| {name} | {t:.3f} |" for name, t in rows],
        f"| **all areal parameters + segmentation + wrinkle metrics** (target ≤ 1 s) | **{target_part:.3f}** |",
        f"| `measure()` end to end without fractal (form + filter + all above) | {t_all:.3f} |",
        f"| `measure()` end to end with both fractal methods | {t_full:.3f} |",
        "",
        f"Result: {int(r['wrinkle_count'])} wrinkles found (ground truth {int(surf.wrinkle_labels.max())}), "
        f"area fraction {r['wrinkle_area_fraction']:.2f} % (truth {100 * surf.wrinkle_mask.mean():.2f} %), "
        f"Sa {1000 * r['Sa']:.2f} µm, Sq {1000 * r['Sq']:.2f} µm.",
        "",
        f"Target ≤ 1 s for areal parameters + segmentation + wrinkle metrics: "
        f"{'met' if target_part <= 1.0 else 'NOT met'} ({target_part:.2f} s). Slowest stage: {slowest[0]} "
        f"({slowest[1]:.2f} s).",
    ]
    write_results(OUT, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
