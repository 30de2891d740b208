"""Benchmark: height profiles along lines (what the "Height profiles" dock computes on every edit).

Input: rendered skin height ``skin_surface_for(SkinSampleSettings(shape=(1000, 1000), pixel_size_mm=0.065))``
as three channel maps; lines of 10, 30 and 60 mm. Timed (best of ``--repeat``): :func:`sample_profile` of the
three channels along one line, :func:`profile_roughness` of each channel (auto ISO 4288 cut-off),
and one dock update for 5 lines × 3 channels (sampling + parameters, no drawing). Target: a dock update with
5 lines ≤ 0.1 s, so that dragging a line feels immediate. Writes benchmarks/results/profiles.md.

Run: ``.venv/bin/python benchmarks/bench_profiles.py [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from napari_skinps.roughness.profiles import profile_roughness, sample_profile
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

from _results import write_results  # benchmarks/_results.py (this folder is on sys.path)

OUT = Path(__file__).parent / "results" / "profiles.md"
PX = 0.065
TARGET_S = 0.1


def best(fn, repeat):
    out, times = fn(), []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(repeat: int) -> None:
    z = skin_surface_for(SkinSampleSettings(shape=(1000, 1000), pixel_size_mm=PX, seed=0)).height_mm
    maps = {"red": z, "green": z + 0.01, "blue": z - 0.01}
    rows = []
    for length_mm in (10.0, 30.0, 60.0):
        n = length_mm / PX / np.sqrt(2)  # diagonal line
        line = np.array([[100.0, 100.0], [100.0 + n, 100.0 + n]])
        t_sample, prof = best(lambda: sample_profile(maps, line, pixel_size_mm=PX), repeat)
        t_table, res = best(lambda: {ch: profile_roughness(h, spacing_mm=PX) for ch, h in prof.heights_mm.items()},
                            repeat)
        rows.append((length_mm, len(prof.distance_mm), t_sample, t_table, res["red"]["Ra"] * 1e3,
                     res["red"].settings["cutoff_mm"]))
    lines = [np.array([[50.0 + 150 * k, 50.0], [50.0 + 150 * k, 950.0]]) for k in range(5)]  # 5 × 58.5 mm

    def update():  # what ProfilesWidget.update_profiles computes (one height layer per channel)
        out = []
        for ln in lines:
            for z_ch in maps.values():
                prof = sample_profile(z_ch, ln, pixel_size_mm=PX)
                out.append(profile_roughness(prof.heights_mm["height"], spacing_mm=PX))
        return out

    t_update, _ = best(update, repeat)
    ok = t_update <= TARGET_S
    text = [
        "# Benchmark: height profiles (`benchmarks/bench_profiles.py`)", "",
        "Input: rendered skin height `skin_surface_for(SkinSampleSettings(shape=(1000, 1000), "
        f"pixel_size_mm={PX}, seed=0))` as three channel maps; diagonal lines; best of {repeat} runs.",
        f"Machine: {platform.machine()}, {os.cpu_count()} logical CPUs (shared with other jobs), "
        f"Python {platform.python_version()}, numpy {np.__version__}.", "",
        "| line (mm) | samples | sample 3 channels (ms) | parameters 3 channels (ms) | Ra red (µm) | λc (mm) |",
        "|---:|---:|---:|---:|---:|---:|",
        *[f"| {L:g} | {n} | {ts * 1e3:.2f} | {tt * 1e3:.2f} | {ra:.2f} | {lc:g} |"
          for L, n, ts, tt, ra, lc in rows],
        "",
        f"Dock update, 5 lines × 3 channels (58.5 mm each; sampling + ISO 4287 parameters): "
        f"**{t_update * 1e3:.1f} ms** (target ≤ {TARGET_S * 1e3:.0f} ms: {'met' if ok else 'NOT met'}).", "",
    ]
    write_results(OUT, text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    main(ap.parse_args().repeat)
