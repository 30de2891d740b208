"""Benchmark of the Foundation pipeline: 12 images (4 lights × R, G, B) → 3 normal maps + 3 heights (DCT).

Target: ≤ 0.25 s wall at 1000 × 1000 on the project's 2-core machine (the thesis's clinical target is 0.5 s).
Reports wall time (median and best of N runs after a warm-up), the time per step, the peak memory allocated
during one run (tracemalloc, which numpy reports to) and the scaling at 500², 1000², 2000². Writes the figures
to ``BENCHMARKS.md`` at the repository root (or ``--output``).

Run:  python benchmarks/bench_pipeline.py [--repeats 7] [--output BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

from napari_skinps import __version__
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, reconstruct
from napari_skinps.synthetic.sample import SAMPLE_PATH, load_sample

RGB = ("red", "green", "blue")


def resized(acq, side: int):
    """The sample resampled to side × side (bilinear), so each size has skin-like content."""
    if acq.shape == (side, side):
        return acq
    imgs = np.stack([np.stack([cv2.resize(np.ascontiguousarray(acq.images[k, ..., c]), (side, side),
                                          interpolation=cv2.INTER_LINEAR)
                               for c in range(acq.images.shape[3])], axis=-1) for k in range(acq.n_lights)])
    mask = None if acq.mask is None else cv2.resize(acq.mask.astype(np.uint8), (side, side)) > 0
    return acq.replace(images=imgs, mask=mask, ground_truth=None,
                       pixel_size_mm=acq.pixel_size_mm * acq.shape[1] / side)


def time_runs(acq, repeats: int, settings: ReconstructionSettings) -> dict:
    reconstruct(acq, settings)  # warm-up: FFT plans, caches, page faults
    walls, steps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rec = reconstruct(acq, settings)
        walls.append(time.perf_counter() - t0)
        steps.append({s: sum(r.timings_s[s] for r in rec.results.values())
                      for s in ("photometric_stereo", "integration")})
    tracemalloc.start()
    reconstruct(acq, settings)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    best = int(np.argmin(walls))
    return {"median": statistics.median(walls), "best": walls[best], "steps": steps[best], "peak_mib": peak / 2**20}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--output", type=Path, default=Path(__file__).resolve().parents[1] / "BENCHMARKS.md")
    args = ap.parse_args(argv)

    base = load_sample()
    base = base.replace(images=base.images[..., [base.channels.index(c) for c in RGB]], channels=RGB)
    rows = []
    for side in (500, 1000, 2000):
        acq = resized(base, side)
        r = time_runs(acq, args.repeats, ReconstructionSettings(channels=RGB, integrator="dct"))
        rows.append((side, r))
        print(f"{side}²: median {r['median'] * 1e3:.0f} ms, best {r['best'] * 1e3:.0f} ms, "
              f"peak {r['peak_mib']:.0f} MiB", flush=True)
    acq1k = resized(base, 1000)
    yy, xx = np.mgrid[:1000, :1000]
    disc = acq1k.replace(mask=(yy - 499.5) ** 2 + (xx - 499.5) ** 2 < 500**2)  # 79 % of the image
    variants = []
    for label, a, kw in (("lsq PS + fft", acq1k, {"integrator": "fft"}),
                         ("robust PS + dct", acq1k, {"integrator": "dct", "robust": True}),
                         ("lsq PS + masked lsq (disc mask, 79 % of pixels)", disc, {"integrator": "lsq"})):
        r = time_runs(a, max(2, args.repeats // 3), ReconstructionSettings(channels=RGB, **kw))
        variants.append((label, r))
        print(f"1000² {label}: median {r['median'] * 1e3:.0f} ms", flush=True)

    try:
        import threadpoolctl

        blas = "; ".join(f"{i['internal_api']} {i.get('architecture', '')} {i['num_threads']} threads"
                         for i in threadpoolctl.threadpool_info())
    except ImportError:
        blas = "threadpoolctl not installed"
    target = dict(rows)[1000]["median"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `python benchmarks/bench_pipeline.py` on {time.strftime('%Y-%m-%d')} — napari-skinps "
        f"{__version__}, Python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} cores "
        f"({platform.machine()}); BLAS: {blas}. Input: the bundled sample (`{SAMPLE_PATH.name}`, 8-bit, "
        f"4 lights × R, G, B) resampled to each size. Wall time of `reconstruction.pipeline.reconstruct` "
        f"(normalisation, shadow/saturation rejection, least-squares PS, gradients, DCT Poisson integration for "
        f"3 channels); "
        f"median and best of {args.repeats} runs after a warm-up. Peak memory: allocations traced by "
        f"tracemalloc during one run (the 12 input images are not counted).",
        "",
        "## 12 images → 3 normal maps + 3 heights (DCT)",
        "",
        "| size | median (ms) | best (ms) | PS (ms) | integration (ms) | peak memory (MiB) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for side, r in rows:
        lines.append(f"| {side} × {side} | {r['median'] * 1e3:.0f} | {r['best'] * 1e3:.0f} | "
                     f"{r['steps']['photometric_stereo'] * 1e3:.0f} | {r['steps']['integration'] * 1e3:.0f} | "
                     f"{r['peak_mib']:.0f} |")
    verdict = "meets" if target <= 0.25 else "misses"
    lines += ["", f"Target ≤ 250 ms at 1000 × 1000: **{verdict}** it ({target * 1e3:.0f} ms median; "
              "thesis clinical target 500 ms).", "", "## Other methods at 1000 × 1000 (3 channels)", "",
              "| method | median (ms) | peak memory (MiB) |", "| --- | ---: | ---: |"]
    for label, r in variants:
        lines.append(f"| {label} | {r['median'] * 1e3:.0f} | {r['peak_mib']:.0f} |")
    tmp = args.output.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, args.output)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
