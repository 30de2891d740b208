"""Registration + metrics against a PRIMOS-like reference (not a test). Run:
``python benchmarks/bench_validation.py [--repeats N]``; writes ``benchmarks/results/validation.md``.

Our map: the synthetic skin surface, 1000 × 1000 px at 0.065 mm (the thesis rig, 65 × 65 mm), as four
"channels" (the true height scaled by 0.85, 1.0, 1.15, 1.3: the timing does not depend on what the heights are).
Reference: the true height resampled at 0.028 mm (PRIMOS 4's lateral resolution), 600 × 600 px (16.8 mm),
rotated 23°, shifted, scaled 1.01, tilted, with 2 µm noise. Timed: ``validate_against_reference`` (coarse
log-polar + NCC, point-to-plane ICP with scale, resampling and metrics of all four channels). Target ≤ 2 s.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from napari_skinps.validation.reference import simulate_reference, validate_against_reference
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

from _results import write_results  # benchmarks/_results.py (this folder is on sys.path)

OUT = Path(__file__).resolve().parent / "results" / "validation.md"
TARGET_S = 2.0


def case(rotation_deg=23.0, scale=1.01):
    ps, rps, rshape = 0.065, 0.028, (600, 600)
    h = skin_surface_for(SkinSampleSettings(shape=(1000, 1000), pixel_size_mm=ps, seed=5)).height_mm
    t = np.radians(rotation_deg)
    R = scale * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    centre_ref = np.array([(rshape[1] - 1) * rps / 2, -(rshape[0] - 1) * rps / 2])
    origin = np.array([30.0, -36.0]) - R @ centre_ref
    ref, M = simulate_reference(h, pixel_size_mm=ps, reference_pixel_size_mm=rps, shape=rshape,
                                rotation_deg=rotation_deg, origin_mm=origin, scale=scale, tilt=(0.01, -0.015),
                                piston_mm=0.2, noise_mm=0.002, seed=1)
    heights = {"ps": {ch: (k * h).astype(np.float32) for ch, k in
                      (("red", 1.0), ("green", 1.15), ("blue", 1.3), ("white", 0.85))}}
    return heights, ref, ps, rps, M


def main(repeats: int) -> None:
    heights, ref, ps, rps, M = case()
    times, cpu, res = [], [], None
    for _ in range(repeats + 1):  # first run warms caches and imports
        t0, c0 = time.perf_counter(), time.process_time()
        res = validate_against_reference(heights, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    times, cpu = times[1:], cpu[1:]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    reg = res.registration
    rows, cols = np.indices(ref.shape)
    X = np.stack([cols.ravel() * rps, -rows.ravel() * rps, np.zeros(rows.size)], axis=1)
    err_px = np.abs(reg.apply(X)[:, :2] - (X[:, :2] @ M[:2, :2].T + M[:2, 2])).max() / ps
    red = res.comparisons[("ps", "red")]
    lines = [
        "# Validation against a reference: registration + metrics",
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; "
        f"`python benchmarks/bench_validation.py --repeats {repeats}`.",
        "",
        "Our map 1000 × 1000 px (0.065 mm), reference 600 × 600 px (0.028 mm, rotated 23°, scale 1.01, tilt, "
        "2 µm noise); four channels compared.",
        "",
        f"{os.cpu_count()} cores, load average {load:.1f} while measuring (wall times grow with the load; the "
        "CPU time of the process does not).",
        "",
        "| step | median wall s | best wall s | median CPU s | target s |",
        "|---|---:|---:|---:|---:|",
        f"| register + resample + metrics (4 channels) | {np.median(times):.2f} | {np.min(times):.2f} | "
        f"{np.median(cpu):.2f} | ≤ {TARGET_S:.1f} |",
        "",
        f"Recovered: rotation {reg.rotation_deg:.3f}° (true 23°), scale {reg.scale:.4f} (true 1.01); "
        f"max position error over the reference field {err_px:.3f} px of ours; ICP {reg.iterations} iterations, "
        f"RMS {reg.rms_mm * 1000:.2f} µm, converged {reg.converged}.",
        f"Red (= true height) against the reference: RMS {red.rms_height_mm * 1000:.2f} µm (noise 2 µm), "
        f"l2-norm normal error {red.l2_normal_error:.4f}.",
        "",
    ]
    write_results(OUT, lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    main(ap.parse_args().repeats)
