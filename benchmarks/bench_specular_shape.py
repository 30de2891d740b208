"""Timings of shape from specular and of the polarisation separation (not a test).

Run: ``python benchmarks/bench_specular_shape.py [--repeat R] [sizes...]`` (default 256 512 1000, R = 5). Renders a
synthetic skin patch with parallel/crossed images (4 lights, 16 bit), separates it and times
``separate_acquisition`` and ``shape_from_specular`` for the red channel: the default (Torrance–Sparrow, all
lights, 3 × 3 grid + the diffuse normal, 3 Levenberg–Marquardt steps on the tabulated model), the thesis mode
(brightest light only, 9 × 9 grid, no refinement) and ``fit_scale=True`` (what the CLI and the dock use without a
calibrated lobe: 4 scale/normal alternations, timed once). The machine may be shared: each setting is run R times
and the median and the best are reported with the load average. Writes ``benchmarks/results/specular_shape.md``.
The issue's target is ≤ 1 s at 1000 × 1000 with 4 lights.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

from napari_skinps.io.native import atomic_write
from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import SkinSampleSettings, light_ring, skin_surface_for
from napari_skinps.synthetic.rendering_polarised import render_polarised, specular_polarisation
from napari_skinps.polarisation.specular_shape import shape_from_specular

TARGET_S = 1.0  # issue 7: 1000 × 1000 px, 4 lights


def timed(fn, repeat: int) -> tuple[float, float, float]:
    """(median, best) wall time and median process CPU time (all threads) of ``repeat`` calls, seconds."""
    wall, cpu = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), min(wall), statistics.median(cpu)


def run(n: int, repeat: int) -> dict:
    ps = 65.0 / 1000
    h = skin_surface_for(SkinSampleSettings(shape=(n, n), pixel_size_mm=ps, seed=0)).height_mm
    L = light_ring(4, 40, 45)
    ts = TorranceSparrowParams()
    r = render_polarised(h, pixel_size_mm=ps, light_dirs=L, specular=ts, bit_depth=16, exposure=1.5, seed=0)
    out = {"n": n, "load_before": os.getloadavg()[0]}
    out["separate"] = timed(lambda: separate_acquisition(r.acquisition), repeat)
    sep = separate_acquisition(r.acquisition)
    c = sep.channels.index("red")
    S, D = sep.specular[..., c] / (65535 * 1.5), sep.diffuse[..., c] / (65535 * 1.5)
    f_par, f_cr = specular_polarisation(L)
    gain = f_par - f_cr
    out["default"] = timed(lambda: shape_from_specular(S, D, L, params=ts, light_gain=gain), repeat)
    out["thesis"] = timed(lambda: shape_from_specular(S, D, L, params=ts, light_gain=gain, lights="max", refine=0),
                          repeat)
    out["fit_scale"] = timed(lambda: shape_from_specular(S, D, L, params=ts, light_gain=gain, fit_scale=True), 1)
    out["load_after"] = os.getloadavg()[0]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[256, 512, 1000])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    rows = []
    for n in args.sizes:
        res = run(n, args.repeat)
        rows.append(res)
        print(res, flush=True)
    lines = ["# Shape from specular: speed", "",
             f"`python benchmarks/bench_specular_shape.py --repeat {args.repeat} {' '.join(map(str, args.sizes))}` "
             f"on {platform.machine()}, {os.cpu_count()} cores shared with other jobs (1-min load average shown "
             "before/after each size). Synthetic skin, 4 lights at 40°, red channel; wall times, median and best "
             f"of {args.repeat} runs (`fit_scale` once).", "",
             "| size | load | separation (3 channels) | shape from specular, default: wall median / best | CPU "
             "(all threads) | wall per pixel | thesis mode: max light, 9×9 grid | `fit_scale=True` (CLI, dock) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d = r["default"]
        lines.append(f"| {r['n']}×{r['n']} | {r['load_before']:.1f}/{r['load_after']:.1f} | "
                     f"{r['separate'][0]:.3f} s | {d[0]:.2f} / {d[1]:.2f} s | {d[2]:.2f} s | "
                     f"{1e6 * d[0] / r['n'] ** 2:.2f} µs | "
                     f"{r['thesis'][0]:.2f} / {r['thesis'][1]:.2f} s | {r['fit_scale'][0]:.2f} s |")
    big = [r for r in rows if r["n"] >= 1000]
    if big:
        med, best, cpu = big[-1]["default"]
        verdict = "met" if med <= TARGET_S else ("met by the best run only" if best <= TARGET_S else "**not met**")
        lines += ["", f"Target (issue 7): ≤ {TARGET_S:g} s at 1000 × 1000 with 4 lights — {verdict} in wall time "
                      f"(median {med:.2f} s, best {best:.2f} s, at the load shown); the CPU time, {cpu:.2f} s summed "
                      "over both threads, is what an unloaded machine needs at most (one core)."]
    lines.append("")
    out = Path(__file__).resolve().parent / "results" / "specular_shape.md"
    out.parent.mkdir(exist_ok=True)
    with atomic_write(out, overwrite=True) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
