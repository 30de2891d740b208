"""Score per-channel ``reconstruct`` on every committed physics-bench scene; write the tables of the README.

Usage: ``python benchmarks/physics/evaluate.py`` (numpy only: reads ``tests/data/physics``; no Mitsuba).
Rewrites the block between ``<!-- results:start -->`` and ``<!-- results:end -->`` of
``benchmarks/physics/README.md``: the scene table (family, material, parameters, lights, size, split, spp,
render time) and, per channel, the wrinkle depth ratio (measured / true) and the height RMS after removing
offset and plane (µm) of least-squares PS + the default integrator.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.bench import BENCH_FOLDER, bench_scenes
from napari_skinps.validation.metrics import angular_error_deg

README = Path(__file__).resolve().parent / "README.md"
CH = ("red", "green", "blue")


def _params(s) -> str:
    m = s.meta
    if m["kind"] == "subsurface":
        return f"{m['optics']}: ℓd {'/'.join(f'{v:.2f}' for v in m['diffusion_length_mm'])} mm + gloss α {m['alpha']}"
    a = "/".join(f"{v:g}" for v in m["albedo"])
    return f"albedo {a}" + (f", GGX α {m['alpha']} η {m['eta']}" if m["kind"] == "roughplastic" else "") + (
        ", direct only" if m.get("max_depth") == 2 else "")


def rows():
    out = []
    for s in bench_scenes(BENCH_FOLDER, polarised=False):
        rec = reconstruct(s.acquisition())
        scores = [s.score(rec[c].height) for c in CH]
        ang = [float(np.nanmean(angular_error_deg(rec[c].normals, s.normals, s.mask))) for c in CH]
        out.append((s, scores, ang))
    return out


def table(results) -> str:
    lines = [("| scene | family | material | parameters (R/G/B) | lights | size | split | spp | render s | "
              "depth ratio R / G / B | height RMS µm R / G / B | normal error ° R / G / B |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, sc, ang in results:
        m = s.meta
        h = s.height_mm.shape[0]
        lines.append(
            f"| {s.name} | {s.family} | {s.material} | {_params(s)} | {len(s.lights)} × {m['light_slant_deg']:g}° "
            f"| {h}² × {s.pixel_size_mm:g} mm | {s.split} | {m['spp']} | {m['render_seconds']:g} | "
            + " / ".join(f"{x.depth_ratio:.2f}" for x in sc) + " | "
            + " / ".join(f"{1000 * x.height_rms_mm:.1f}" for x in sc) + " | "
            + " / ".join(f"{a:.2f}" for a in ang) + " |")
    return "\n".join(lines)


def summary(results) -> str:
    """Mean per material over its scenes (train and test alike: no parameter is chosen here)."""
    lines = ["| material | scenes | mean depth ratio R / G / B | mean height RMS µm R / G / B |", "|---|---|---|---|"]
    order = ["lambert_direct", "lambert_dark", "lambert_skin", "lambert_pale", "roughplastic", "sss_skin1", "sss_skin2"]
    mats = sorted({s.material for s, _, _ in results}, key=lambda m: (order + [m]).index(m))
    for mat in mats:
        sc = [x for s, x, _ in results if s.material == mat]
        r = np.mean([[y.depth_ratio for y in x] for x in sc], axis=0)
        h = np.mean([[1000 * y.height_rms_mm for y in x] for x in sc], axis=0)
        lines.append(f"| {mat} | {len(sc)} | " + " / ".join(f"{v:.2f}" for v in r) + " | "
                     + " / ".join(f"{v:.1f}" for v in h) + " |")
    return "\n".join(lines)


def main() -> int:
    res = rows()
    block = summary(res) + "\n\n" + table(res)
    total = sum(p.stat().st_size for p in BENCH_FOLDER.glob("*.npz")) / 1e6
    block += f"\n\n{len(res)} scenes, {total:.1f} MB in `tests/data/physics`; render seconds on this 2-core machine " \
             "shared with other jobs (load 4–10), Mitsuba llvm_ad_rgb."
    text = README.read_text()
    new = re.sub(r"(<!-- results:start -->\n).*?(<!-- results:end -->)", lambda m: m.group(1) + block + "\n" + m.group(2),
                 text, flags=re.DOTALL)
    README.write_text(new)
    print(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
