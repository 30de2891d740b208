"""Benchmark: near-light (LED) reconstruction against the directional one at 1000² (4 LEDs × R, G, B, DCT).

Target (issue 18): near-light ``reconstruct`` ≤ 3× the directional one. The acquisition is a 20 mm curved, wrinkled
patch rendered under 4 Lambertian LEDs at 40 mm (``synthetic/near_light``); the table also gives both methods'
mean angular error, so the speed is that of a reconstruction that works. Writes
``benchmarks/results/near_light.md`` (or ``--output``).

Run:  nice -n 10 python benchmarks/bench_near_light.py [--repeats 5] [--side 1000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import machine, write_results  # noqa: E402

from napari_skinps.reconstruction.near_light import led_ring  # noqa: E402
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, evaluate, reconstruct  # noqa: E402
from napari_skinps.synthetic.near_light import curved_wrinkled_patch, render_near_light  # noqa: E402

RGB = ("red", "green", "blue")


def timed(acq, settings, repeats):
    rec = reconstruct(acq, settings)  # warm-up: FFT plans, caches, page faults
    walls, steps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rec = reconstruct(acq, settings)
        walls.append(time.perf_counter() - t0)
        steps.append({k: sum(r.timings_s.get(k, 0.0) for r in rec.results.values())
                      for k in ("near_light_alternation", "photometric_stereo", "integration")})
    err = max(e["mean_angular_error_deg"] for e in evaluate(rec).values())
    return statistics.median(walls), min(walls), steps[walls.index(min(walls))], err


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--side", type=int, default=1000)
    ap.add_argument("--output", type=Path, default=Path(__file__).resolve().parent / "results" / "near_light.md")
    args = ap.parse_args(argv)
    side = args.side
    leds = led_ring(4, distance_mm=40.0, mu=1.0)
    acq = render_near_light(curved_wrinkled_patch(side), pixel_size_mm=20.0 / side, leds=leds, noise_sigma=0.001)
    directional = timed(acq, ReconstructionSettings(channels=RGB, integrator="dct"), args.repeats)
    near = timed(acq, ReconstructionSettings(channels=RGB, integrator="dct", near_light=leds), args.repeats)
    ratio_med, ratio_best = near[0] / directional[0], near[1] / directional[1]
    lines = [
        f"# Near-light reconstruction at {side}² (`benchmarks/bench_near_light.py`)", "",
        f"{machine()}. Command: `nice -n 10 python benchmarks/bench_near_light.py --repeats {args.repeats}`.", "",
        "| reconstruction (4 LEDs at 40 mm × R, G, B, DCT) | median ms | best ms | best: alternation / PS / "
        "integration ms | worst channel's mean angular error |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, r in (("directional (`near_light=None`)", directional), ("near light (`--near-light leds.txt`)", near)):
        s = r[2]
        lines.append(f"| {label} | {1e3 * r[0]:.0f} | {1e3 * r[1]:.0f} | {1e3 * s['near_light_alternation']:.0f} / "
                     f"{1e3 * (s['photometric_stereo'] - s['near_light_alternation']):.0f} / "
                     f"{1e3 * s['integration']:.0f} | {r[3]:.2f}° |")
    lines += ["", f"Near light / directional: **{ratio_med:.2f}× (median), {ratio_best:.2f}× (best)**; target ≤ 3×: "
              f"{'met' if ratio_med <= 3 else 'missed'}."]
    write_results(args.output, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
