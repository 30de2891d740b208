"""Evidence for the interreflection / subsurface corrections (issue 13); regenerate with

    .venv/bin/python scripts/evaluate_interreflection.py [--bench tests/data/physics] [--own-seeds 1 2 3]
        [-o docs/interreflection-evidence.md]

Two sources of truth, scored the same way:

* **the independent physics bench** (:mod:`napari_skinps.validation.bench`): Mitsuba 3 path-traced patches
  (Lambertian with interreflection at three albedo sets, a rough plastic, a subsurface slab under a rough
  dielectric interface with Jensen et al. 2001's Skin1 / Skin2, and a direct-light-only control), each with
  exact height; split "train" (where the methods' parameters and ``auto``'s thresholds were chosen) and "test"
  (held out: other geometry seeds, slants and light counts). The targets are judged on "test" only.
* **our own renderer** (:mod:`napari_skinps.synthetic.rendering`) with its defaults, whose subsurface spread is
  now derived from the same published optics (no longer chosen to give a sign).

Per scene: least-squares PS of red, green, blue (DCT integration); height RMS error (µm) inside the scene's
mask after removing offset and plane (a least-squares plane of the difference); wrinkle depth
(:func:`napari_skinps.validation.wrinkle_depth.compare_wrinkle_depths` on the scene's groove labels): the mean
ratio recovered/true and the mean absolute error (µm). Each method's RMS is also given as a ratio to the best
single channel of that scene (the channel with the lowest RMS, known only from the truth). The segmentation
method is given the true groove labels (the mask a user would draw).
"""

from __future__ import annotations

import argparse
import datetime
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from napari_skinps.interreflection.correction import (albedo_from_reconstruction, correct_interreflection,
                                                      gradients_from_reconstruction)
from napari_skinps.interreflection.workflow import align_outside_wrinkles
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths

CHANNELS = ("red", "green", "blue")
#: The methods scored: label → (method, params, given labels?).
METHODS = {
    "segmentation (true labels)": ("segmentation", None, True),
    "gradient_spread": ("gradient_spread", None, False),
    "albedo_extrapolation": ("albedo_extrapolation", None, False),
    "diffusion_deconvolution": ("diffusion_deconvolution", None, False),
    "nayar1991": ("nayar1991", None, False),
    "auto": ("auto", None, False),
}
#: Material → scene group of the summary (the issue's targets are per group).
GROUPS = {"lambert_skin": "interreflection", "lambert_pale": "interreflection", "lambert_dark": "interreflection",
          "sss_skin1": "subsurface", "sss_skin2": "subsurface", "roughplastic": "glossy",
          "lambert_direct": "control (direct light only)"}
TARGETS = {"interreflection": 0.5, "subsurface": 0.85, "glossy": 1.0, "control (direct light only)": 1.0}


def rms_plane_um(h, truth, mask) -> float:
    """RMS (µm) of ``h − truth`` on ``mask`` after removing a least-squares offset and plane."""
    d = (np.asarray(h, np.float64) - truth)[mask]
    r, c = np.nonzero(mask)
    A = np.c_[np.ones(r.size), r, c]
    return 1e3 * float(np.sqrt(np.mean((d - A @ np.linalg.lstsq(A, d, rcond=None)[0]) ** 2)))


def score(h, truth, mask, labels, ps) -> tuple[float, float, float]:
    """(RMS µm, depth ratio, mean |depth error| µm) of one height map."""
    cmp = compare_wrinkle_depths(h, truth, labels, pixel_size_mm=ps)
    return rms_plane_um(h, truth, mask), cmp.ratio, 1e3 * cmp.mean_abs_error_mm


def evaluate(rec, truth, mask, labels, ps) -> dict:
    """``{result: (rms, depth ratio, depth error)}`` for the channels and every method; ``"_auto"``: the choice."""
    g, valid, _ = gradients_from_reconstruction(rec)
    albedo = albedo_from_reconstruction(rec)
    m = mask & valid
    rows = {c: score(rec[c].height, truth, m, labels, ps) for c in CHANNELS}
    for name, (method, params, given) in METHODS.items():
        res = align_outside_wrinkles(correct_interreflection(g, method=method, pixel_size_mm=ps, mask=valid,
                                                             params=params, albedo=albedo,
                                                             labels=labels if given else None))
        rows[name] = score(res.height_mm, truth, m, labels, ps)
        if method == "auto":
            rows["_auto"] = res.params["auto"]
    return rows


def bench_rows(folder) -> tuple[list[tuple], list[tuple]]:
    """``(scene, rows)`` for every non-polarised bench scene, and ``(scene, reconstruction)`` of the train
    subsurface scenes (for :func:`blur_grid`)."""
    from napari_skinps.validation.bench import bench_scenes

    out, train_sss = [], []
    for s in bench_scenes(folder, polarised=False):
        rec = reconstruct(s.acquisition(), channels=CHANNELS, integrator="dct")
        out.append((s, evaluate(rec, s.height_mm, s.mask, s.wrinkle_labels, s.pixel_size_mm)))
        if s.split == "train" and GROUPS.get(s.material) == "subsurface":
            train_sss.append((s, rec))
        print(f"{s.name} ({s.split}): auto → {out[-1][1]['_auto']['chosen']}", flush=True)
    return out, train_sss


#: The grid on which diffusion_deconvolution's albedo exponent β and gain cap were chosen (train scenes only).
BLUR_GRID = {"albedo_power": (1.5, 2.0, 2.5, 3.0, 3.5), "max_gain": (2.0, 4.0, 8.0)}


def blur_grid(train_sss) -> str:
    """Markdown table: per (β, max_gain) the train subsurface scenes' RMS / best channel, worst and mean; the
    chosen pair (least worst case, then least mean) against the method's defaults."""
    from napari_skinps.interreflection.diffusion_deconvolution import DiffusionDeconvolutionParams

    data = []
    for s, rec in train_sss:
        g, valid, _ = gradients_from_reconstruction(rec)
        best = min(rms_plane_um(rec[c].height, s.height_mm, s.mask & valid) for c in CHANNELS)
        data.append((s, g, valid, albedo_from_reconstruction(rec), best))
    rows = []
    for beta in BLUR_GRID["albedo_power"]:
        for gain in BLUR_GRID["max_gain"]:
            params = {"albedo_power": beta, "max_gain": gain}
            r = [rms_plane_um(correct_interreflection(g, method="diffusion_deconvolution", mask=valid, albedo=alb,
                                                      pixel_size_mm=s.pixel_size_mm, params=params).height_mm,
                              s.height_mm, s.mask & valid) / best for s, g, valid, alb, best in data]
            rows.append((beta, gain, max(r), float(np.mean(r))))
    chosen = min(rows, key=lambda x: (round(x[2], 2), x[3]))
    d = DiffusionDeconvolutionParams()
    lines = [f"| {b} | {m} | {w:.2f} | {mu:.2f} | {'**chosen**' if (b, m) == chosen[:2] else ''} |"
             for b, m, w, mu in rows]
    verdict = ("the defaults" if (d.albedo_power, d.max_gain) == chosen[:2] else
               f"**not the defaults** (β {d.albedo_power}, max_gain {d.max_gain})")
    return (f"On the {len(data)} train subsurface scenes, RMS / best channel per (β, max_gain); chosen: least "
            f"worst case, then least mean → β {chosen[0]}, max_gain {chosen[1]}: {verdict}.\n\n"
            "| albedo_power β | max_gain | worst | mean | |\n|---:|---:|---:|---:|---|\n" + "\n".join(lines) + "\n")


def own_rows(seeds, size) -> list[tuple]:
    """``(seed, rows)`` on our renderer's defaults (cast shadows, interreflection, subsurface, specular, noise)."""
    from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

    out = []
    for seed in seeds:
        st = SkinSampleSettings(shape=(size, size), seed=seed, channels=CHANNELS)
        surf = skin_surface_for(st)
        rec = reconstruct(render_skin_sample(st), channels=CHANNELS, integrator="dct")
        out.append((seed, evaluate(rec, surf.height_mm, np.ones(surf.height_mm.shape, bool), surf.wrinkle_labels,
                                   st.pixel_size_mm)))
        print(f"own renderer seed {seed}: auto → {out[-1][1]['_auto']['chosen']}", flush=True)
    return out


def _best(rows) -> tuple[str, float]:
    c = min(CHANNELS, key=lambda c: rows[c][0])
    return c, rows[c][0]


def _scene_table(items, label) -> str:
    names = [*CHANNELS, *METHODS]
    head = (f"| {label} | split | " + " | ".join(names) + " | auto chose |\n|---|---|"
            + "---:|" * len(names) + "---|\n")
    lines = []
    for key, split, rows in items:
        _, best = _best(rows)
        cells = []
        for n in names:
            rms, ratio, err = rows[n]
            rel = "" if n in CHANNELS else f" (**{rms / best:.2f}×**)"
            cells.append(f"{rms:.2f}{rel} / {ratio:.2f} / {err:.1f}")
        lines.append(f"| {key} | {split} | " + " | ".join(cells) + f" | {rows['_auto']['chosen']} |")
    return head + "\n".join(lines) + "\n"


def _summary(scenes) -> str:
    """Per group and split: best channel RMS (mean) and each method's RMS / best channel (mean, worst)."""
    by = defaultdict(list)
    for s, rows in scenes:
        group = GROUPS.get(s.material, s.material)
        by[(group, "all", s.split)].append(rows)
        if group == "interreflection":      # the albedo set and the geometry matter: one row per family, and dark
            by[(group, s.family + (" dark" if s.material == "lambert_dark" else " skin/pale"), s.split)].append(rows)
    head = ("| group | family | split | scenes | best channel RMS µm (mean) | "
            + " | ".join(f"{n}: ratio mean (worst)" for n in METHODS) + " | target (test) |\n|---|---|---|---:|---:|"
            + "---:|" * len(METHODS) + "---|\n")
    lines = []
    for (group, family, split), rs in sorted(by.items()):
        best = [_best(r)[1] for r in rs]
        cells = []
        for n in METHODS:
            ratios = [r[n][0] / b for r, b in zip(rs, best)]
            cells.append(f"{np.mean(ratios):.2f} ({max(ratios):.2f})")
        t = TARGETS.get(group)
        if split == "test" and t is not None:
            auto = max(r["auto"][0] / b for r, b in zip(rs, best))
            best_m = min(max(r[n][0] / b for r, b in zip(rs, best)) for n in METHODS if n != "auto")
            verdict = (f"≤ {t}×: auto worst {auto:.2f}× {'met' if auto <= t + 0.005 else '**missed**'}; best "
                       f"method worst {best_m:.2f}×")
        else:
            verdict = "–"
        lines.append(f"| {group} | {family} | {split} | {len(rs)} | {np.mean(best):.2f} | " + " | ".join(cells)
                     + f" | {verdict} |")
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", default=None, help="folder of bench npz files (default tests/data/physics)")
    ap.add_argument("--own-seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--own-size", type=int, default=384)
    ap.add_argument("-o", "--output", default="docs/interreflection-evidence.md")
    a = ap.parse_args(argv)
    scenes, train_sss = bench_rows(a.bench)
    own = own_rows(a.own_seeds, a.own_size) if a.own_seeds else []
    cmd = (f"scripts/evaluate_interreflection.py{' --bench ' + a.bench if a.bench else ''} --own-seeds "
           f"{' '.join(map(str, a.own_seeds))} --own-size {a.own_size}")
    md = ["# Interreflection and subsurface correction: evidence\n",
          f"Generated by `{cmd}` on {datetime.date.today().isoformat()}. Cells: **height RMS error µm** (offset and "
          "plane removed; in brackets the ratio to the scene's best single channel) / **wrinkle depth ratio** "
          "(recovered / true) / **mean absolute wrinkle depth error µm**. Least-squares PS, DCT integration; "
          "segmentation with the true groove labels; every corrected height aligned to red outside the acted "
          "pixels. `auto`'s thresholds and every method parameter were chosen on the \"train\" scenes only.\n",
          "## Summary on the independent bench (RMS ratio to the best single channel, per scene)\n",
          _summary(scenes)]
    by_group = defaultdict(list)
    for s, rows in scenes:
        by_group[GROUPS.get(s.material, s.material)].append((s.name, s.split, rows))
    for group, items in sorted(by_group.items()):
        md += [f"## Bench: {group}\n", _scene_table(items, "scene")]
    if train_sss:
        md += ["## diffusion_deconvolution: the albedo exponent and gain cap, chosen on the train scenes\n",
               blur_grid(train_sss)]
    md += ["## Why auto chose what it chose (bench)\n",
           "| scene | split | chosen | reason |\n|---|---|---|---|\n"
           + "\n".join(f"| {s.name} | {s.split} | {r['_auto']['chosen']} | {r['_auto']['reason']} |"
                       for s, r in scenes) + "\n"]
    if own:
        from napari_skinps.synthetic.light_transport import DIFFUSION_LENGTH_MM, SUBSURFACE_FRACTION

        md += [f"## Our own renderer, defaults ({a.own_size}² at 0.065 mm/px; subsurface: diffusion length "
               f"{DIFFUSION_LENGTH_MM} mm, fraction {SUBSURFACE_FRACTION}, from Jensen et al. 2001 Skin1)\n",
               _scene_table([(f"seed {k}", "–", r) for k, r in own], "render")]
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(md))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
