"""Timings of the interreflection corrections (not a test); targets: gradient spread of a 1000 × 1000 patch
≤ 0.15 s (issue 4 §6), ``--method auto`` ≤ 1 s (issue 13). Run: ``python benchmarks/bench_interreflection.py
[size]``; writes ``benchmarks/results/interreflection.md``.

Input: the gradients of a synthetic skin surface (``skin_surface_for``, 0.065 mm/px) as three channels that
differ like PS channels do (red smoothed over 0.4 mm, green exact, blue 1.1 × steeper), so the solver sees
realistic spreads. Timed: :func:`~napari_skinps.interreflection.correction.correct_interreflection` end to end (gradients
in, corrected height out, including integrating the red and the corrected field with DCT), and, for the
gradient spread, the gradient-space optimisation alone (``timings_s["correction"]`` minus its integration);
and the calibration of the segmentation weight against a reference on our grid (21 weights, given labels).
``auto`` and the methods it chooses from get PS albedo maps 0.6 / 0.4 / 0.3 and, besides the channels above
(on which ``auto`` keeps a single channel: blue steeper than green by a factor unrelated to the albedos),
channels blurred by a transfer ``exp(−ρ_c (0.3 mm · k)²)`` (a bias that grows with albedo, on which it
extrapolates): the decision alone, and the decision plus the method it runs.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench_integration import timed  # same folder: median/best of repeats after a warm-up

from napari_skinps.interreflection.correction import correct_interreflection
from napari_skinps.interreflection.weight_calibration import calibrate_weight
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

PS = 0.065
TARGET_S = 0.15
RUNS = 7


def channels(n: int) -> tuple[dict, np.ndarray]:
    surf = skin_surface_for(SkinSampleSettings(shape=(n, n), pixel_size_mm=PS, seed=1))
    z = surf.height_mm.astype(np.float64)

    def grad(h):
        d_row, d_col = np.gradient(h, PS)
        return d_col.astype(np.float32), (-d_row).astype(np.float32)

    return {"red": grad(ndimage.gaussian_filter(z, 0.4 / PS)), "green": grad(z), "blue": grad(1.1 * z)}, \
        surf.wrinkle_labels, surf.height_mm


ALBEDO = {"red": 0.6, "green": 0.4, "blue": 0.3}


def blurred_channels(truth: np.ndarray) -> dict:
    """Gradients of the truth blurred by ``exp(−ρ_c (0.3 mm · k)²)`` per channel (a blur growing with albedo)."""
    import scipy.fft

    H, W = truth.shape
    k = np.hypot(*np.meshgrid(np.pi * np.arange(H) / (H * PS), np.pi * np.arange(W) / (W * PS), indexing="ij"))
    Z = scipy.fft.dctn(truth.astype(np.float64), norm="ortho")
    out = {}
    for c, rho in ALBEDO.items():
        d_row, d_col = np.gradient(scipy.fft.idctn(Z * np.exp(-rho * (0.3 * k) ** 2), norm="ortho"), PS)
        out[c] = (d_col.astype(np.float32), (-d_row).astype(np.float32))
    return out


def main(n: int = 1000) -> str:
    g, labels, truth = channels(n)
    albedo = {c: np.full((n, n), v, np.float32) for c, v in ALBEDO.items()}
    blurred = blurred_channels(truth)
    cases = [("gradient_spread", {}, None), ("gradient_spread", {"cg_maxiter": 4}, None),
             ("gradient_spread", {"path": "quadratic", "cg_maxiter": 4}, None), ("segmentation", {}, labels)]
    rows = []
    load_start = os.getloadavg()[0]
    for method, params, lab in cases:
        med, best, res = timed(lambda: correct_interreflection(g, method=method, pixel_size_mm=PS, labels=lab,
                                                               params=params), RUNS)
        label = {"segmentation": "segmentation (given labels)"}.get(
            method, "gradient_spread (" + ", ".join([params.get("path", "linear")] +
                                                    [f"{k}={v}" for k, v in params.items() if k != "path"]
                                                    + ([] if params else ["default: t ≡ t0"])) + ")")
        opt = res.diagnostics["timings_s"]["correction"]
        rows.append(f"| {label} | {n}×{n} | {1e3 * med:.0f} | {1e3 * best:.0f} | {1e3 * opt:.0f} | "
                    f"{res.diagnostics.get('cg_iterations', '–')} |")
        print(rows[-1], flush=True)
    for label, grads, method in (("auto, channels red smoothed / green / blue 1.1×", g, "auto"),
                                 ("auto, channels blurred with albedo (decision + deconvolution, its slowest path)", blurred, "auto"),
                                 ("albedo_extrapolation", blurred, "albedo_extrapolation"),
                                 ("diffusion_deconvolution", blurred, "diffusion_deconvolution")):
        med, best, res = timed(lambda: correct_interreflection(grads, method=method, pixel_size_mm=PS,
                                                               albedo=albedo), RUNS)
        chosen = res.diagnostics.get("auto", {}).get("chosen", "–")
        rows.append(f"| {label} | {n}×{n} | {1e3 * med:.0f} | {1e3 * best:.0f} | "
                    f"{1e3 * res.diagnostics['timings_s']['correction']:.0f} | chose {chosen} |")
        print(rows[-1], flush=True)
    med, best, cal = timed(lambda: calibrate_weight(g, truth, pixel_size_mm=PS, labels=labels), 3)
    rows.append(f"| weight calibration (segmentation, {cal.weights.size} weights, given labels) | {n}×{n} | "
                f"{1e3 * med:.0f} | {1e3 * best:.0f} | – | – |")
    print(rows[-1], flush=True)
    ok = "meets" if float(rows[0].split("|")[3]) / 1e3 <= TARGET_S else "misses"
    load_end = os.getloadavg()
    md = "\n".join([
        "# Interreflection correction benchmark", "",
        f"`{Path(__file__).name}` on {platform.machine()} ({os.cpu_count()} cores, shared), "
        f"Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}. {RUNS} runs after a warm-up; "
        "end-to-end = gradients in → corrected height out (includes integrating red and the result, DCT); "
        "'method' = the method's own step (for gradient spread: filters, CG if any, the final integration).", "",
        "| method | size | end-to-end median ms | best ms | method ms (last run) | CG iterations |",
        "|---|---|---:|---:|---:|---|", *rows, "",
        f"Target (issue 4 §6): gradient spread at 1000 × 1000 ≤ {1e3 * TARGET_S:.0f} ms — the default (t ≡ t0, "
        f"no integrability optimisation) {ok} it (median). `cg_maxiter=4` runs the integrability optimisation "
        "(4 CG iterations per Gauss–Newton step). The machine is shared by several developers: load average "
        f"{load_start:.2f} at the start, {load_end[0]:.2f} (1 min) / {load_end[1]:.2f} (5 min) at the end, on "
        f"{os.cpu_count()} cores. Target (issue 13): `--method auto` at 1000 × 1000 ≤ 1 s, end to end; the "
        "CG-iterations column gives auto's choice for the auto rows.", ""])
    out = Path(__file__).parent / "results" / "interreflection.md"
    out.parent.mkdir(exist_ok=True)
    out.write_text(md)
    print(f"wrote {out}")
    return md


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
