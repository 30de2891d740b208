"""Evidence for the interreflection corrections on rendered skin (issue 4 §4); rerun with

    .venv/bin/python scripts/evaluate_interreflection.py [--seeds 1 2 3 4 5] [--size 384] [--extra-size 512
        --extra-pixel-size-mm 0.04] [-o docs/interreflection-evidence.md]

Renders random wrinkle fields with the project's renderer (cast shadows, interreflection, subsurface
scattering, Torrance–Sparrow specular, camera noise: the defaults of ``SkinSampleSettings``) at the rig's
0.065 mm/px, reconstructs red, green, blue and white (least-squares PS, DCT integration), applies both
corrections and reports against the renderer's ground truth:

* RMS height error (µm, mean removed) over the whole patch;
* wrinkle depth (:func:`napari_skinps.validation.wrinkle_depth.wrinkle_depths`): per wrinkle, median height
  of a ring 2–6 px outside its FWHM mask minus the 5th percentile inside, on the relief (σ = 2 mm Gaussian
  form removed) of both the result and the truth; reported as the ratio recovered/true (1 = exact, < 1 too
  shallow) and the mean absolute depth error (µm);
* the segmentation method with its weight calibrated (:func:`napari_skinps.interreflection.weight_calibration.
  calibrate_weight`, truth as the reference) on a separate field, seed ``CALIBRATION_SEED``, never on an
  evaluated one;
* the same with one subsurface fraction for every channel (the renderer's default until 2026-12-15), a sweep
  of the green/blue fraction, a second render size and pixel size, and an integrability ablation with noise
  added to the green and blue gradients;
* a physics table: the depth ratio per channel with each light-transport effect switched off in turn.

The segmentation method is run with the renderer's true wrinkle mask (the labels a user would draw) and,
when :mod:`napari_skinps.wrinkles.segmentation` is available, with its automatic segmentation.
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

import numpy as np

from napari_skinps.interreflection.correction import correct_interreflection, gradients_from_reconstruction
from napari_skinps.interreflection.weight_calibration import calibrate_weight
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.light_transport import SUBSURFACE_FRACTION
from napari_skinps.synthetic.rendering import SkinSampleSettings, SubsurfaceParams, render_skin_sample, skin_surface_for
from napari_skinps.validation.wrinkle_depth import wrinkle_depths

CHANNELS = ("red", "green", "blue", "white")
#: One subsurface fraction for every channel: the renderer's default until 2026-12-15.
UNIFORM_FRACTIONS = {"red": 0.5, "green": 0.5, "blue": 0.5}
#: Green/blue subsurface fractions of the sweep (red stays at the default's).
SWEEP_GB = (0.05, 0.1, 0.2, 0.3, 0.5)
#: The field the segmentation weight is calibrated on (not among the evaluated seeds).
CALIBRATION_SEED = 0
CALIBRATED = "segmentation, auto (γ = 1), w calibrated on seed 0"
METHODS = {
    "segmentation, true mask, as written (γ = 0)": ("segmentation", {"mask_growth": 0.0}, "truth"),
    "segmentation, true mask (γ = 1, default)": ("segmentation", {}, "truth"),
    "segmentation, auto, as written (γ = 0)": ("segmentation", {"mask_growth": 0.0}, "auto"),
    "segmentation, auto (γ = 1, default)": ("segmentation", {}, "auto"),
    CALIBRATED: ("segmentation", {"weight": None}, "auto"),   # weight filled in by calibrated_weight()
    "gradient spread, linear, t ≡ t0 (default)": ("gradient_spread", {}, None),
    "gradient spread, linear, optimised t (4 CG)": ("gradient_spread", {"cg_maxiter": 4}, None),
    "gradient spread, quadratic, optimised t (4 CG)": ("gradient_spread", {"path": "quadratic", "cg_maxiter": 4},
                                                       None),
}
#: Integrability ablation: methods run after adding Gaussian noise (SD, dimensionless gradient) to the green and
#: blue gradients, the case where the integrability term should matter (non-integrable channel differences).
NOISE_METHODS = {k: v for k, v in METHODS.items() if k.startswith("gradient spread, linear")}
NOISE_SD = (0.0, 0.1, 0.2)


def rms_um(h, truth):
    h = h.astype(np.float64) - np.nanmean(h)
    t = truth.astype(np.float64) - truth.mean()
    return 1e3 * float(np.sqrt(np.nanmean((h - t) ** 2)))


def _render(seed, size, ps, fractions=None, **effects):
    if fractions is not None:
        effects = dict(effects, subsurface=SubsurfaceParams(fraction=dict(fractions)))
    s = SkinSampleSettings(shape=(size, size), pixel_size_mm=ps, seed=seed, channels=CHANNELS, **effects)
    return skin_surface_for(s), reconstruct(render_skin_sample(s), channels=CHANNELS, integrator="dct")


def calibrated_weight(size, ps, fractions=None) -> float:
    """The segmentation weight calibrated on field ``CALIBRATION_SEED`` against its true height (auto
    segmentation, default mask growth), as a laboratory would with a reference device."""
    surf, rec = _render(CALIBRATION_SEED, size, ps, fractions)
    g, mask, _ = gradients_from_reconstruction(rec)
    return calibrate_weight(g, surf.height_mm, pixel_size_mm=ps, mask=mask).weight


def evaluate_seed(seed, size, ps, methods=METHODS, fractions=None, gradient_noise=0.0, weight=None, **effects):
    """Rows ``{result: (RMS µm, depth ratio, |depth error| µm)}`` and the true wrinkle depths (mm) of one seed.

    ``fractions``: per channel subsurface fraction (``SubsurfaceParams(fraction={...})``; white = mean of red,
    green, blue), else the renderer default. ``gradient_noise``: SD of Gaussian noise added to the green and
    blue gradients before the corrections (integrability ablation). ``weight``: the calibrated segmentation
    weight (methods whose weight is None are skipped without it).
    """
    surf, rec = _render(seed, size, ps, fractions, **effects)
    depths = lambda h: wrinkle_depths(h, surf.wrinkle_labels, pixel_size_mm=ps,  # noqa: E731
                                      n_wrinkles=surf.n_wrinkles)
    true_d = depths(surf.height_mm)
    heights = {c: rec[c].height for c in CHANNELS}
    if methods:
        g, mask, _ = gradients_from_reconstruction(rec)
        if gradient_noise:
            rng = np.random.default_rng(seed)
            g = {c: tuple(a + np.float32(gradient_noise) * rng.standard_normal(a.shape, dtype=np.float32) * mask
                          if c != "red" else a for a in pq) for c, pq in g.items()}
        for name, (method, params, labels) in methods.items():
            if labels == "auto":
                try:
                    import napari_skinps.wrinkles.segmentation  # noqa: F401
                except ImportError:
                    continue
            if "weight" in params and params["weight"] is None:
                if weight is None:
                    continue
                params = dict(params, weight=weight)
            lab = surf.wrinkle_labels if labels == "truth" else None
            heights[name] = correct_interreflection(g, method=method, pixel_size_mm=ps, mask=mask, labels=lab,
                                                    params=params).height_mm
    rows = {}
    for name, h in heights.items():
        d = depths(h)
        rows[name] = (rms_um(h, surf.height_mm), float(np.nanmean(d / true_d)),
                      1e3 * float(np.nanmean(np.abs(d - true_d))))
    return rows, true_d


def _table(per_seed, seeds, col, fmt):
    names = list(per_seed[seeds[0]])
    head = "| result | " + " | ".join(f"seed {s}" for s in seeds) + " | mean |\n"
    head += "|---|" + "---:|" * (len(seeds) + 1) + "\n"
    lines = []
    for n in names:
        vals = [per_seed[s][n][col] for s in seeds if n in per_seed[s]]
        lines.append(f"| {n} | " + " | ".join(fmt.format(v) for v in vals) + f" | **{fmt.format(np.mean(vals))}** |")
    return head + "\n".join(lines) + "\n"


def _three_tables(per_seed, seeds) -> list[str]:
    return ["### RMS height error (µm, mean removed; lower is better)\n", _table(per_seed, seeds, 0, "{:.2f}"),
            "### Wrinkle depth recovered / true (1 = exact)\n", _table(per_seed, seeds, 1, "{:.3f}"),
            "### Mean absolute wrinkle depth error (µm)\n", _table(per_seed, seeds, 2, "{:.1f}")]


def _means(rows_per_seed):
    names = list(rows_per_seed[0])
    return {n: tuple(np.mean([r[n][k] for r in rows_per_seed]) for k in range(3)) for n in names}


def _means_table(cols: dict) -> str:
    """``cols``: {column label: {result: (rms, ratio, err)}} → one Markdown table of the three measures."""
    labels = list(cols)
    names = list(cols[labels[0]])
    head = "| result | " + " | ".join(f"{c}: RMS µm | {c}: depth ratio | {c}: depth err µm" for c in labels) + " |\n"
    head += "|---|" + "---:|---:|---:|" * len(labels) + "\n"
    lines = [f"| {n} | " + " | ".join(f"{cols[c][n][0]:.2f} | {cols[c][n][1]:.3f} | {cols[c][n][2]:.1f}"
                                        for c in labels) + " |" for n in names]
    return head + "\n".join(lines) + "\n"


def _best_channel(rows: dict, col: int) -> tuple[str, float]:
    c = min(("red", "green", "blue", "white"), key=lambda c: rows[c][col])
    return c, rows[c][col]


def _verdict(means: dict) -> str:
    """One line per method family: does it beat the best single channel on RMS and on wrinkle depth error?"""
    out = []
    for col, what in ((0, "RMS height error"), (2, "wrinkle depth error")):
        ch, best = _best_channel(means, col)
        for name in ("segmentation, auto (γ = 1, default)", CALIBRATED, "gradient spread, linear, t ≡ t0 (default)"):
            if name in means:
                v = means[name][col]
                out.append(f"| {what} | {name} | {v:.2f} | {ch} {best:.2f} | {'yes' if v < best else '**no**'} |")
    return ("| measure | method | method's value | best single channel | beats it |\n|---|---|---:|---:|---|\n"
            + "\n".join(out) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--size", type=int, default=384)
    ap.add_argument("--pixel-size-mm", type=float, default=0.065)
    ap.add_argument("--extra-size", type=int, default=512, help="second render size (0: none)")
    ap.add_argument("--extra-pixel-size-mm", type=float, default=0.04)
    ap.add_argument("-o", "--output", default="docs/interreflection-evidence.md")
    a = ap.parse_args(argv)
    if CALIBRATION_SEED in a.seeds:
        ap.error(f"seed {CALIBRATION_SEED} is the calibration field; evaluate other seeds")
    seeds = a.seeds
    w_def = calibrated_weight(a.size, a.pixel_size_mm)
    w_uni = calibrated_weight(a.size, a.pixel_size_mm, UNIFORM_FRACTIONS)
    print(f"calibrated weights: default {w_def}, uniform {w_uni}", flush=True)
    per_seed, depths, uniform = {}, {}, {}
    for s in seeds:
        per_seed[s], depths[s] = evaluate_seed(s, a.size, a.pixel_size_mm, weight=w_def)
        print(f"seed {s}: " + ", ".join(f"{k} {v[0]:.1f} µm" for k, v in per_seed[s].items()), flush=True)
        uniform[s], _ = evaluate_seed(s, a.size, a.pixel_size_mm, fractions=UNIFORM_FRACTIONS, weight=w_uni)
    sweep = {}
    for f in SWEEP_GB:
        fr = {"red": SUBSURFACE_FRACTION["red"], "green": f, "blue": f}
        w = calibrated_weight(a.size, a.pixel_size_mm, fr)
        sweep[f] = (w, _means([evaluate_seed(s, a.size, a.pixel_size_mm, fractions=fr, weight=w)[0]
                               for s in seeds[:3]]))
        print(f"sweep green/blue fraction {f}: w {w}", flush=True)
    extra = {}
    if a.extra_size:
        for label, fr in (("default", None), ("uniform 0.5", UNIFORM_FRACTIONS)):
            w = calibrated_weight(a.extra_size, a.extra_pixel_size_mm, fr)
            extra[f"{label} (w {w:.2f})"] = _means([evaluate_seed(s, a.extra_size, a.extra_pixel_size_mm,
                                                                  fractions=fr, weight=w)[0] for s in seeds])
            print(f"extra size {label} done", flush=True)
    noise = {sd: _means([evaluate_seed(s, a.size, a.pixel_size_mm, methods=NOISE_METHODS, gradient_noise=sd)[0]
                         for s in seeds[:3]]) for sd in NOISE_SD}
    physics = {}
    for label, eff in [("all on", {}), ("no specular", {"specular": False}),
                       ("no subsurface", {"subsurface": False}), ("no interreflection", {"interreflection": False}),
                       ("no subsurface, no interreflection", {"subsurface": False, "interreflection": False})]:
        rows = [evaluate_seed(s, a.size, a.pixel_size_mm, methods={}, **eff)[0] for s in seeds[:2]]
        physics[label] = {c: (np.mean([r[c][1] for r in rows]), np.mean([r[c][0] for r in rows]))
                          for c in ("red", "green", "blue")}
    cmd = (f"scripts/evaluate_interreflection.py --seeds {' '.join(map(str, seeds))} --size {a.size} "
           f"--pixel-size-mm {a.pixel_size_mm} --extra-size {a.extra_size} "
           f"--extra-pixel-size-mm {a.extra_pixel_size_mm}")
    md = ["# Interreflection correction: evidence on rendered skin\n",
          f"Generated by `{cmd}` on {datetime.date.today().isoformat()}: {a.size}×{a.size} px at {a.pixel_size_mm} "
          "mm/px, renderer defaults (cast shadows, 2-bounce interreflection, subsurface scattering with the "
          f"per-channel fraction {SUBSURFACE_FRACTION}, Torrance–Sparrow specular, noise, 8 bit), least-squares "
          "PS, DCT integration. Truth: the renderer's height field. Wrinkle depths (µm) per seed: "
          + "; ".join(f"{s}: " + ", ".join(f"{1e3 * d:.0f}" for d in depths[s]) for s in seeds)
          + ". γ = `mask_growth`, w = `weight` of the segmentation method (½ in the thesis's pseudo-code); "
          f"'w calibrated' = chosen by `calibrate_weight` on field {CALIBRATION_SEED} (not evaluated) against its "
          "true height; 'optimised t' = the integrability term on (`cg_maxiter=4`), 't ≡ t0' = off (the "
          "default).\n",
          "## Summary: does each method beat the best single channel? (means over the seeds)\n",
          _verdict(_means([per_seed[s] for s in seeds])),
          f"## Renderer defaults (w calibrated = {w_def:.2f})\n",
          *_three_tables(per_seed, seeds),
          f"## One subsurface fraction 0.5 for every channel (the default until 2026-12-15; w calibrated = "
          f"{w_uni:.2f})\n",
          "Here green and blue are too shallow as well (less so than red), contrary to the thesis's measurements "
          "(§4.5, green/blue too deep): both methods can then only move the depth towards green/blue, and none "
          "beats blue's depth error; the RMS error still drops below red's.\n",
          _verdict(_means([uniform[s] for s in seeds])),
          *_three_tables(uniform, seeds),
          f"## Sweep of the green/blue subsurface fraction (red {SUBSURFACE_FRACTION['red']}; means over seeds "
          f"{', '.join(map(str, seeds[:3]))}; w calibrated on field {CALIBRATION_SEED} of each)\n",
          "How the conclusions depend on the renderer's least certain parameter. Columns: RMS height error µm / "
          "mean absolute wrinkle depth error µm.\n",
          "| green/blue fraction | best channel RMS | best channel depth | segmentation w ½ | segmentation "
          "w calibrated | w | gradient spread |\n|---:|---|---|---|---|---:|---|"]
    for f, (w, m) in sweep.items():
        (cr, br), (cd, bd) = _best_channel(m, 0), _best_channel(m, 2)
        cell = lambda n: f"{m[n][0]:.2f} / {m[n][2]:.1f}" if n in m else "–"  # noqa: E731
        md[-1] += (f"\n| {f} | {cr} {br:.2f} | {cd} {bd:.1f} | {cell('segmentation, auto (γ = 1, default)')} | "
                   f"{cell(CALIBRATED)} | {w:.2f} | {cell('gradient spread, linear, t ≡ t0 (default)')} |")
    md[-1] += "\n"
    if extra:
        md += [f"## Other render size and pixel size: {a.extra_size}×{a.extra_size} px at {a.extra_pixel_size_mm} "
               f"mm/px (means over seeds {', '.join(map(str, seeds))}; w calibrated at this size)\n",
               _means_table(extra)]
    md += [f"## Integrability ablation: noise added to the green and blue gradients (means over seeds "
           f"{', '.join(map(str, seeds[:3]))})\n",
           "Gaussian noise of SD σ (dimensionless gradient; the gradients of the wrinkles reach ~0.5) is added to "
           "the green and blue gradients only, so the channel differences are partly non-integrable, the case the "
           "integrability term is meant for.\n",
           _means_table({f"σ = {sd}": v for sd, v in noise.items()}),
           f"## Physics check: depth ratio (RMS height error µm) per channel, renderer defaults, seeds {seeds[:2]}\n",
           "| renderer effects | red | green | blue |\n|---|---:|---:|---:|"]
    for label, v in physics.items():
        md[-1] += (f"\n| {label} | " + " | ".join(f"{v[c][0]:.3f} ({v[c][1]:.1f})" for c in ("red", "green", "blue"))
                   + " |")
    md[-1] += "\n"
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(md))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
