"""Benchmark: ``run_pigmentation`` at 1000² (layered model, ICA, fixed vectors) beside a plain numpy reference.

Target (issue 20): 1000² ≤ 0.5 s. The input is an in-memory reconstruction (R, G, B) of a 1000² pigmented render
(``synthetic/chromophores``; 4 lights, 16-bit, specular and noise on). The reference is the least a script must
do: ``−ln ρ`` of the three albedo maps and the projection on fixed vectors (no masks' bookkeeping, no
statistics, no ICA), in the same run, so the ratio says what the stage adds. Writes
``benchmarks/results/pigmentation.md`` (or ``--output``).

Run:  nice -n 10 python benchmarks/bench_pigmentation.py [--repeats 5] [--side 1000]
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

from napari_skinps.pigmentation import PigmentationSettings, run_pigmentation  # noqa: E402
from napari_skinps.pigmentation.vectors import plane_basis, published_vectors  # noqa: E402
from napari_skinps.reconstruction.pipeline import reconstruct  # noqa: E402
from napari_skinps.synthetic.chromophores import chromophore_maps, render_pigmented_skin  # noqa: E402
from napari_skinps.synthetic.rendering import light_ring  # noqa: E402
from napari_skinps.synthetic.skin_surface import skin_height_field  # noqa: E402

RGB = ("red", "green", "blue")


def reference(rec) -> np.ndarray:
    """Plain numpy: OD of the stacked albedo, projected on the fixed vectors' plane directions."""
    rho = np.stack([rec[c].albedo for c in RGB], axis=-1)
    mask = np.logical_and.reduce([rec[c].mask for c in RGB]) & (rho > 0).all(axis=-1)
    od = -np.log(np.where(mask[..., None], rho, 1.0))
    basis = plane_basis()
    v = published_vectors()
    mixing = np.stack([basis @ v["melanin"], basis @ v["haemoglobin"]], axis=1)
    mixing /= np.linalg.norm(mixing, axis=0)
    coords = od @ (np.linalg.inv(mixing) @ basis).T
    return np.where(mask[..., None], coords, np.nan)


def timed(fn, repeats):
    fn()  # warm-up: imports (scikit-learn), caches
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--side", type=int, default=1000)
    ap.add_argument("--output", type=Path, default=Path(__file__).resolve().parent / "results" / "pigmentation.md")
    args = ap.parse_args(argv)
    side, ps = args.side, 0.065
    surf = skin_height_field((side, side), pixel_size_mm=ps, seed=1)
    maps = chromophore_maps((side, side), pixel_size_mm=ps, seed=1, variation=0.5, n_nevi=40, n_erythema=60)
    sk = render_pigmented_skin(surf.height_mm, pixel_size_mm=ps, light_dirs=light_ring(4, 40, 45), maps=maps,
                               seed=1, shadows=False, interreflection=False, subsurface=False, bit_depth=16)
    rec = reconstruct(sk.acquisition, channels=RGB, integrator="dct")
    rows = []
    for label, fn in (("plain numpy reference (OD + fixed-vector projection)", lambda: reference(rec)),
                      ("`run_pigmentation`, method fixed", lambda: run_pigmentation(rec, PigmentationSettings(
                          method="fixed"))),
                      (("`run_pigmentation`, method layered (default: 1 px low-pass, interreflection direction "
                        "left out)"), lambda: run_pigmentation(rec)),
                      ("`run_pigmentation`, method ica (1 px low-pass, interreflection correction)",
                       lambda: run_pigmentation(rec, PigmentationSettings(method="ica"))),
                      ("`run_pigmentation`, plain ica (`smoothing_px=0, interreflection_correction=False`)",
                       lambda: run_pigmentation(rec, PigmentationSettings(method="ica", smoothing_px=0,
                                                                          interreflection_correction=False)))):
        rows.append((label, *timed(fn, args.repeats)))
    res = run_pigmentation(rec, PigmentationSettings(method="ica"))  # this render is ICA's Beer-Lambert model
    ok = res.mask
    r_m = np.corrcoef(res.melanin[ok], maps.melanin[ok])[0, 1]
    r_h = np.corrcoef(res.haemoglobin[ok], maps.haemoglobin[ok])[0, 1]
    steps = ", ".join(f"{k} {1e3 * v:.0f} ms" for k, v in res.timings_s.items())
    lines = [f"# Pigmentation maps at {side}² (`benchmarks/bench_pigmentation.py`)", "",
             f"{machine()}. Command: `nice -n 10 python benchmarks/bench_pigmentation.py --repeats {args.repeats}`.",
             "", "| run (R, G, B albedo of an in-memory reconstruction) | median ms | best ms | / reference (median) |",
             "|---|---:|---:|---:|"]
    ref = rows[0][1]
    for label, med, best in rows:
        lines.append(f"| {label} | {1e3 * med:.0f} | {1e3 * best:.0f} | {med / ref:.2f}× |")
    default, ica = rows[2][1], rows[3][1]
    lines += ["", f"ICA steps (last run): {steps}; maps vs truth r = {r_m:.3f} (melanin), {r_h:.3f} (haemoglobin).",
              "", f"Target ≤ 0.5 s: **{'met' if max(default, ica) <= 0.5 else 'missed'}** ({1e3 * default:.0f} ms "
              f"median, layered default; {1e3 * ica:.0f} ms, ICA). The layered model's tables (built once per "
              "process, ~0.7 s) are in the warm-up run."]
    write_results(args.output, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
