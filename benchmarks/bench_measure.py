"""Benchmark: the measurement stage at 1000², in memory and as the whole ``skinps measure`` process.

A 1000 × 1000, 4-light RGB acquisition is rendered (``bench_process.write_input``) and reconstructed once with
``skinps reconstruct --no-figures``. Then, interleaved round by round so the machine's load falls on both alike:

(a) ``skinps measure REC -o m.csv`` with every default (λc 8 mm, plane form, watershed segmentation, wrinkle
    metrics, both fractal estimators; the recommended channel, blue) as a subprocess;
(b) a plain script doing the same steps with numpy / scipy / scikit-image (:data:`REFERENCE`): read the height
    TIFF and mask, plane fit, masked Gaussian λc high-pass, the ISO 25178-2 height / hybrid / spatial / functional
    parameters, PSD and cube-counting D, valley depth + hysteresis + watershed segmentation (two passes),
    skeleton lengths and per-wrinkle sums, CSV.

Wall time (median of ``--repeats``) and peak RSS of each child, then :func:`~napari_skinps.roughness.measurement.
measure` in memory on the same height (median of ``--repeats``), its stages one by one, and a cProfile of one call
(where the time goes). Writes ``benchmarks/results/measure.md``.

Run: ``.venv/bin/python benchmarks/bench_measure.py [--repeats 5] [--size 1000]``
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from _results import machine, write_results  # benchmarks/_results.py (this folder is on sys.path)
from bench_process import run_cpu, skinps_command

OUT = Path(__file__).parent / "results" / "measure.md"

REFERENCE = textwrap.dedent('''
    """Plain measurement: height TIFF -> plane, λc high-pass, ISO 25178-2, D, wrinkles -> CSV (no napari-skinps)."""
    import csv
    import sys
    import warnings

    warnings.simplefilter("ignore")  # scikit-image deprecation notes, NaN means of an empty ACF ring

    import cv2
    import numpy as np
    import tifffile
    from scipy import fft, ndimage
    from skimage import filters, measure, morphology, segmentation

    np.seterr(all="ignore")
    rec, out, dx = sys.argv[1], sys.argv[2], float(sys.argv[3])
    z = tifffile.imread(f"{rec}/blue/height.tif").astype(np.float64)
    ok = (cv2.imread(f"{rec}/blue/mask.png", cv2.IMREAD_UNCHANGED) > 0) & np.isfinite(z)
    h, w = z.shape
    r, c = np.indices(z.shape)
    a = np.column_stack([np.ones(ok.sum()), c[ok], r[ok]])
    coef = np.linalg.lstsq(a, z[ok], rcond=None)[0]
    z = z - (coef[0] + coef[1] * c + coef[2] * r)

    def lowpass(x, keep, lc):  # masked ISO 16610-61 Gaussian: sigma = alpha lc / sqrt(2 pi)
        s = np.sqrt(np.log(2) / np.pi) * lc / np.sqrt(2 * np.pi) / dx
        num = ndimage.gaussian_filter(np.where(keep, x, 0.0), s, mode="constant", truncate=2.5)
        den = ndimage.gaussian_filter(keep.astype(np.float64), s, mode="constant", truncate=2.5)
        return num / np.maximum(den, 1e-9)

    zs = np.where(ok, z - lowpass(z, ok, 8.0), np.nan)
    v = zs[ok] - zs[ok].mean()
    zs = zs - zs[ok].mean()
    out_rows = {"Sa": np.mean(np.abs(v)), "Sq": np.sqrt(np.mean(v ** 2)), "Sp": v.max(), "Sv": -v.min()}
    out_rows.update(Ssk=np.mean(v ** 3) / out_rows["Sq"] ** 3, Sku=np.mean(v ** 4) / out_rows["Sq"] ** 4,
                    Sz=v.max() - v.min())
    gy, gx = np.gradient(np.nan_to_num(zs), dx)
    g2 = (gx ** 2 + gy ** 2)[ok]
    out_rows.update(Sdq=np.sqrt(g2.mean()), Sdr=100 * np.mean(np.sqrt(1 + g2) - 1))
    shape = (fft.next_fast_len(2 * h), fft.next_fast_len(2 * w))
    zf = fft.rfft2(np.nan_to_num(zs), shape)
    wf = fft.rfft2(ok.astype(float), shape)
    acf = fft.fftshift(fft.irfft2(zf * zf.conj(), shape) / np.maximum(fft.irfft2(wf * wf.conj(), shape), 1))
    acf /= acf.max()
    cy, cx = shape[0] // 2, shape[1] // 2
    th = np.radians(np.arange(0, 180, 0.5))
    rad = np.arange(0, min(h, w) // 2)
    ring = ndimage.map_coordinates(acf, [cy - np.outer(np.sin(th), rad), cx + np.outer(np.cos(th), rad)], order=1)
    first = np.argmax(ring < 0.2, axis=1).astype(float)
    first[~(ring < 0.2).any(axis=1)] = np.nan
    out_rows.update(Sal=np.nanmin(first) * dx, Str=np.nanmin(first) / np.nanmax(first))
    spec = np.abs(fft.fftshift(fft.fft2(np.nan_to_num(zs) * np.outer(np.hanning(h), np.hanning(w))))) ** 2
    fy, fx = np.indices(spec.shape)
    ang = np.degrees(np.arctan2(-(fy - h // 2), fx - w // 2)) % 180
    aps = np.bincount((ang * 2).astype(int).ravel() % 360, weights=spec.ravel(), minlength=360)
    out_rows["Std"] = (np.argmax(aps) / 2 + 90) % 180
    hs = np.sort(v)[::-1]
    n = hs.size
    mr = np.linspace(0, 100, 10001)
    hc = np.interp(mr / 100 * (n - 1), np.arange(n), hs)
    k = 4000  # 40 % window, 0.01 % steps
    slope = (hc[k:] - hc[:-k])
    i = int(np.argmax(slope))
    b = slope[i] / 40.0
    c0 = hc[i] - b * mr[i]
    up, lo = c0, c0 + b * 100
    out_rows.update(Sk=up - lo, Smr1=float(np.mean(v > up) * 100), Smr2=float(np.mean(v > lo) * 100))
    for name, m in (("Vmp", 10), ("Vvv", 80)):
        level = np.interp(m / 100 * (n - 1), np.arange(n), hs)
        out_rows[name] = np.mean(np.maximum(v - level, 0)) if name == "Vmp" else np.mean(np.maximum(level - v, 0))
    p = np.abs(fft.rfft2(np.nan_to_num(zs) * np.outer(np.hanning(h), np.hanning(w)))) ** 2
    fr = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.rfftfreq(w)[None, :]) / dx
    edges = np.geomspace(1 / (min(h, w) * dx / 4), 1 / (4 * dx), 31)
    idx = np.digitize(fr.ravel(), edges) - 1
    sel = (idx >= 0) & (idx < 30)
    cnt = np.bincount(idx[sel], minlength=30)
    ps = np.bincount(idx[sel], weights=p.ravel()[sel], minlength=30) / np.maximum(cnt, 1)
    fm = np.bincount(idx[sel], weights=fr.ravel()[sel], minlength=30) / np.maximum(cnt, 1)
    out_rows["D_power_spectrum"] = (8 + np.polyfit(np.log(fm[cnt > 0]), np.log(ps[cnt > 0]), 1)[0]) / 2
    zz = np.nan_to_num(zs - np.nanmin(zs))
    counts, sizes = [], [2 ** j for j in range(1, 7)]
    for s in sizes:
        blk = np.lib.stride_tricks.sliding_window_view(zz, (s + 1, s + 1))[::s, ::s]
        e = s * dx
        counts.append(np.sum(np.floor(blk.max(axis=(2, 3)) / e) - np.floor(blk.min(axis=(2, 3)) / e) + 1))
    out_rows["D_cube_counting"] = -np.polyfit(np.log(np.array(sizes) * dx), np.log(counts), 1)[0]

    # wrinkles: depth below a 5 mm reference, λs 0.6 mm, hysteresis 30 / 22.5 µm, watershed, bridged second pass
    def depth(keep):
        return lowpass(z, keep, 5.0) - z

    d = depth(ok)
    for _ in range(2):
        ds = np.where(ok, lowpass(d, ok, 0.6), 0)
        cores = filters.apply_hysteresis_threshold(ds, 0.75 * 0.03, 0.03)
        cores = morphology.remove_small_objects(cores, int(0.5 / dx ** 2))
        d = depth(ok & ~ndimage.binary_dilation(cores, iterations=int(0.6 / dx)))
    markers = measure.label(cores)
    near = ndimage.binary_dilation(cores, iterations=int(0.75 / dx))
    labels = segmentation.watershed(-d, markers, mask=near & (d > 0) & ok)
    skel = morphology.skeletonize(labels > 0) * labels
    nl = int(labels.max()) + 1
    length = np.bincount(skel.ravel(), minlength=nl) * dx
    area = np.bincount(labels.ravel(), minlength=nl) * dx * dx
    vol = np.bincount(labels.ravel(), weights=np.maximum(d, 0).ravel(), minlength=nl) * dx * dx
    dmax = ndimage.maximum(d, labels, index=np.arange(nl))
    props = {p.label: p.orientation for p in measure.regionprops(labels)}
    with open(out, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["parameter", "value"])
        wr.writerows(out_rows.items())
        wr.writerow(["wrinkle_count", nl - 1])
        for i in range(1, nl):
            wr.writerow([f"wrinkle_{i}", length[i], area[i], vol[i], dmax[i], props.get(i)])
''')


def _median(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def in_memory(rec: Path, repeats: int) -> tuple[list, list, str, object]:
    """measure() on the reconstruction's recommended channel: total, stages, profile."""
    from napari_skinps.roughness.areal import AREAL_FAMILIES, areal_parameters
    from napari_skinps.roughness.filters import areal_filter, remove_form
    from napari_skinps.roughness.fractal import fractal_dimension
    from napari_skinps.roughness.measurement import MeasurementSettings, measure
    from napari_skinps.roughness.workflow import load_height_source
    from napari_skinps.wrinkles.metrics import measure_wrinkles
    from napari_skinps.wrinkles.segmentation import segment_wrinkles

    src = load_height_source(rec)
    z, dx, mask = src.height, src.pixel_size_mm, src.mask
    defaults = MeasurementSettings()
    measure(z, pixel_size_mm=dx, mask=mask)  # warm-up (imports, FFT plans)
    total, rep = _median(lambda: measure(z, pixel_size_mm=dx, mask=mask), repeats)
    cpu = []
    for _ in range(repeats):  # CPU seconds of this process: what the work costs, whatever else loads the machine
        c = time.process_time()
        measure(z, pixel_size_mm=dx, mask=mask)
        cpu.append(time.process_time() - c)
    rows = []
    t, zf = _median(lambda: remove_form(np.where(mask, z, np.nan), method="plane", mask=mask), repeats)
    rows.append(("form removal (plane)", t))
    t, sl = _median(lambda: areal_filter(zf, cutoff_mm=defaults.cutoff_mm, kind="highpass", pixel_size_mm=dx,
                                         mask=mask), repeats)
    rows.append((f"L-filter λc {defaults.cutoff_mm:g} mm (high-pass)", t))
    for fam in AREAL_FAMILIES:
        t, _ = _median(lambda: areal_parameters(sl, pixel_size_mm=dx, mask=mask, families=[fam]), repeats)
        rows.append((f"areal family {fam}", t))
    for m in ("power_spectrum", "cube_counting"):
        t, _ = _median(lambda: fractal_dimension(sl, pixel_size_mm=dx, method=m, mask=mask), repeats)
        rows.append((f"fractal dimension ({m})", t))
    t, labels = _median(lambda: segment_wrinkles(np.where(mask, z, np.nan), pixel_size_mm=dx, mask=mask), repeats)
    rows.append(("segmentation (watershed)", t))
    t, table = _median(lambda: measure_wrinkles(np.where(mask, z, np.nan), labels, pixel_size_mm=dx, mask=mask),
                       repeats)
    rows.append((f"wrinkle metrics ({len(table['label'])} wrinkles)", t))
    prof = cProfile.Profile()
    prof.enable()
    measure(z, pixel_size_mm=dx, mask=mask)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(8)
    top = [ln for ln in buf.getvalue().splitlines() if ln.strip() and ln.strip()[0].isdigit()][:8]
    return ([("`measure()` with every default, wall", total),
             ("`measure()` with every default, CPU time of the process", statistics.median(cpu))],
            rows, "\n".join(top), rep)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=1000)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="skinps-bench-measure-"))
    try:
        here = str(Path(__file__).parent)
        px = float(subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {here!r}); import "
                                   f"bench_process as b; print(b.write_input(b.Path({str(work / 'acq')!r}), "
                                   f"{args.size}))"], check=True, capture_output=True, text=True).stdout)
        skinps = skinps_command()
        rec = work / "rec"
        subprocess.run([*skinps, "reconstruct", str(work / "acq"), "-o", str(rec), "--pixel-size-mm", f"{px}", "-q",
                        "--no-figures"], check=True, stdout=subprocess.DEVNULL)
        (work / "reference.py").write_text(REFERENCE)
        variants = {
            "(a) `skinps measure REC -o m.csv` (every default)":
                lambda o: [*skinps, "measure", str(rec), "-o", str(o / "m.csv")],
            "(b) plain numpy / scipy / scikit-image script, same steps":
                lambda o: [sys.executable, str(work / "reference.py"), str(rec), str(o / "m.csv"), f"{px}"],
        }
        walls = {k: [] for k in variants}
        rss = {k: [] for k in variants}
        cpus = {k: [] for k in variants}
        for i in range(args.repeats):
            for j, (label, cmd) in enumerate(variants.items()):
                out = work / f"out_{i}_{j}"
                out.mkdir()
                wall, peak, used = run_cpu(cmd(out))
                walls[label].append(wall)
                rss[label].append(peak)
                cpus[label].append(used)
            print(f"round {i + 1}: " + ", ".join(f"{walls[k][-1]:.2f} s" for k in variants), flush=True)
        totals, stages, top, rep = in_memory(rec, args.repeats)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    (a, b) = variants
    ratio = statistics.median(walls[a]) / statistics.median(walls[b])
    r = rep.rois[0]
    lines = [
        "# Benchmark: the measurement stage (`benchmarks/bench_measure.py`)",
        "",
        f"Input: a {args.size} × {args.size} rendered 4-light RGB acquisition (65 mm, {px:.4g} mm/px), reconstructed "
        f"once with `skinps reconstruct --no-figures`; measured on its recommended channel (blue) with every "
        f"default (λc {rep.settings.cutoff_mm:g} mm, plane form, watershed segmentation, both fractal methods). "
        f"{args.repeats} interleaved rounds. Machine: {machine()}.",
        "",
        "## Whole process",
        "",
        "| command | median wall (s) | runs (s) | median CPU (s) | peak RSS (MiB) |",
        "| --- | ---: | --- | ---: | ---: |",
        *[f"| {k} | {statistics.median(walls[k]):.2f} | {', '.join(f'{x:.2f}' for x in walls[k])} | "
          f"{statistics.median(cpus[k]):.2f} | {statistics.median(rss[k]):.0f} |" for k in variants],
        "",
        f"Ratio (a)/(b): **{ratio:.2f}×** wall, **{statistics.median(cpus[a]) / statistics.median(cpus[b]):.2f}×** "
        f"CPU (target ≤ 1.0×). Load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}.",
        "",
        "## In memory",
        "",
        "| stage | median (s) |",
        "| --- | ---: |",
        *[f"| **{name}** (target ≤ 1 s) | **{t:.3f}** |" for name, t in totals],
        *[f"| {name} | {t:.3f} |" for name, t in stages],
        "",
        f"Result: {int(r['wrinkle_count'])} wrinkles, Sa {1000 * r['Sa']:.2f} µm, Sq {1000 * r['Sq']:.2f} µm, "
        f"D (power spectrum) {r['D_power_spectrum']:.3f}; warnings: {'; '.join(rep.warnings) or 'none'}.",
        "",
        "cProfile of one `measure()` call, the 8 functions with the most own time:",
        "",
        "```text",
        top,
        "```",
    ]
    write_results(OUT, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
