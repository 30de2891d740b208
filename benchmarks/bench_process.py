"""Whole-process benchmark: what a user waits for when running ``skinps reconstruct`` (and ``measure``, ``correct``).

A 1000 × 1000, 4-light RGB acquisition (rendered once with :mod:`napari_skinps.synthetic.rendering`, 16 bits) is
written into a temporary folder as 4 colour PNGs (= 12 channel images; the image-folder importer takes one colour
PNG per light) + ``lights.txt``. Each command runs as a subprocess, the variants interleaved round by round so
that the machine's load falls on all alike:

(a) ``skinps reconstruct FOLDER -o OUT --pixel-size-mm P`` (default figures),
(b) the same with ``--no-figures``,
(c) a plain reference script written here: read the PNGs with cv2, least squares per channel with numpy, DCT
    Poisson integration with scipy.fft, write ``normals.npy`` and heights as float32 TIFF per channel.

Wall time (median of ``--repeats`` runs), peak resident memory of each run (``os.wait4`` rusage of that child),
the ratio (a)/(c), the output sizes, and the float32 TIFF encodings compared on the reconstruction's height.
With ``--extra``: ``skinps measure`` and ``skinps correct`` on the output of (b), whole process.
Writes ``benchmarks/results/process.md``.

Run:  .venv/bin/python benchmarks/bench_process.py [--repeats 5] [--size 1000] [--extra]
"""

from __future__ import annotations

import argparse
import os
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

RESULTS = Path(__file__).parent / "results" / "process.md"

REFERENCE = textwrap.dedent('''
    """Plain photometric stereo: PNGs -> least squares per channel -> DCT Poisson -> normals.npy + height.tif."""
    import sys
    from pathlib import Path

    import cv2
    import numpy as np
    import scipy.fft
    import tifffile

    folder, out, px = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])
    files = sorted(p for p in folder.glob("*.png") if "mask" not in p.name)
    L = np.loadtxt(folder / "lights.txt", ndmin=2)
    imgs = np.stack([cv2.imread(str(f), cv2.IMREAD_UNCHANGED)[..., ::-1] for f in files]).astype(np.float32)
    imgs /= 65535.0
    k, h, w, _ = imgs.shape
    pinv = np.linalg.pinv(L).astype(np.float32)  # (3, K)
    out.mkdir()
    for c, name in enumerate(("red", "green", "blue")):
        g = (pinv @ imgs[..., c].reshape(k, -1)).T.reshape(h, w, 3)  # albedo * normal
        rho = np.linalg.norm(g, axis=2)
        n = g / np.maximum(rho, 1e-8)[..., None]
        nz = np.maximum(n[..., 2], 1e-3)
        p, q = -n[..., 0] / nz, n[..., 1] / nz  # dz/dx (x right), dz/dy (image rows down, y up)
        # DCT Poisson (Neumann): divergence of the gradient field, solved in the cosine basis
        f = np.zeros((h, w), np.float64)
        f[:, 1:-1] += (p[:, 2:] - p[:, :-2]) / 2
        f[1:-1, :] += (q[2:, :] - q[:-2, :]) / 2
        fd = scipy.fft.dctn(f, norm="ortho")
        yy, xx = np.mgrid[:h, :w]
        den = 2 * np.cos(np.pi * xx / w) + 2 * np.cos(np.pi * yy / h) - 4
        den[0, 0] = 1
        fd /= den
        fd[0, 0] = 0
        z = (scipy.fft.idctn(fd, norm="ortho") * px).astype(np.float32)
        d = out / name
        d.mkdir()
        np.save(d / "normals.npy", n.astype(np.float32))
        tifffile.imwrite(d / "height.tif", z, resolution=(10 / px, 10 / px), resolutionunit="CENTIMETER")
''')


#: what ``skinps reconstruct`` does (load, reconstruct writing each channel as it is done, figures), by the library,
#: without the CLI parser
NO_PARSER = textwrap.dedent('''
    import sys
    from napari_skinps.io.native import load_acquisition
    from napari_skinps.reconstruction.pipeline import reconstruct_to_folder

    acq = load_acquisition(sys.argv[1]).with_pixel_size(float(sys.argv[3]))
    reconstruct_to_folder(acq, None, sys.argv[2], source=sys.argv[1], inputs=(sys.argv[1],))
''')

#: the in-memory API the dock and studies use: ``reconstruct`` (every channel held) then ``write_reconstruction``
IN_MEMORY = textwrap.dedent('''
    import sys
    from napari_skinps.io.figures import write_figures
    from napari_skinps.io.native import load_acquisition
    from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction

    acq = load_acquisition(sys.argv[1]).with_pixel_size(float(sys.argv[3]))
    write_reconstruction(reconstruct(acq), sys.argv[2], source=sys.argv[1], inputs=(sys.argv[1],),
                         figures=write_figures)
''')

#: peak of the allocations traced by tracemalloc (numpy reports to it) from before the input is read to the end:
#: NO_PARSER or IN_MEMORY (argv[4]); prints the peak in bytes. Deterministic, unlike the RSS (allocator, imports).
TRACED = textwrap.dedent('''
    import sys, tracemalloc
    import numpy, scipy.fft, cv2, tifffile  # imported before tracing, as in the interpreter baseline
    tracemalloc.start()
    exec(sys.argv[4])
    print(tracemalloc.get_traced_memory()[1])
''')


def skinps_command() -> list[str]:
    exe = Path(sys.executable).with_name("skinps")
    return [str(exe)] if exe.is_file() else [sys.executable, "-c", "from napari_skinps.cli.app import main; main()"]


def write_input(folder: Path, side: int) -> float:
    """Render the acquisition once and write it as 16-bit colour PNGs + lights.txt; returns the pixel size."""
    import cv2

    from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample

    px = 65.0 / side
    acq = render_skin_sample(SkinSampleSettings(shape=(side, side), pixel_size_mm=px, seed=0, bit_depth=16))
    imgs = acq.images
    if imgs.dtype != np.uint16:
        raise SystemExit(f"rendered {imgs.dtype}, need uint16")
    folder.mkdir(parents=True)
    for k in range(acq.n_lights):
        rgb = imgs[k][..., [acq.channels.index(c) for c in ("red", "green", "blue")]]
        cv2.imwrite(str(folder / f"light_{k:02d}.png"), np.ascontiguousarray(rgb[..., ::-1]))  # RGB -> BGR
    np.savetxt(folder / "lights.txt", acq.light_dirs, fmt="%.8f")
    return px


def run(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of one subprocess; raises if it fails."""
    return run_cpu(cmd)[:2]


def run_cpu(cmd: list[str]) -> tuple[float, float, float]:
    """Wall seconds, peak RSS (MiB) and CPU seconds (user + system) of one subprocess; raises if it fails. On a
    shared machine the CPU time is what the command costs whatever else runs; the wall time is what one waits."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err}")
    return wall, usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime  # ru_maxrss: KiB on Linux


def folder_mib(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 2**20


def encodings(path: Path, repeats: int = 3) -> list[tuple[str, float, float, float]]:
    """(label, write ms, read ms, size MiB) of lossless float32 TIFF encodings of the height map in ``path``."""
    import tifffile

    from napari_skinps.io.native import read_height_tiff

    height = read_height_tiff(path)[0]
    rows = []
    for label, kw in (("uncompressed", {}),
                      ("zlib level 6 (the old default)", {"compression": "zlib"}),
                      ("zlib level 1", {"compression": "zlib", "compressionargs": {"level": 1}}),
                      ("zlib level 1 + floating-point predictor",
                       {"compression": "zlib", "compressionargs": {"level": 1}, "predictor": 3}),
                      ("zstd level 1 + floating-point predictor",
                       {"compression": "zstd", "compressionargs": {"level": 1}, "predictor": 3}),
                      ("lzw + floating-point predictor", {"compression": "lzw", "predictor": 3})):
        out = path.with_name("enc.tif")
        try:
            tw, tr = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                tifffile.imwrite(out, height, photometric="minisblack", **kw)
                tw.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                back = tifffile.imread(out)
                tr.append(time.perf_counter() - t0)
            if not np.array_equal(back, height, equal_nan=True):
                raise ValueError("not lossless")
        except Exception as exc:  # a codec missing from this tifffile/imagecodecs build
            print(f"encoding {label}: {exc}", file=sys.stderr)
            continue
        rows.append((label, 1e3 * min(tw), 1e3 * min(tr), out.stat().st_size / 2**20))
    return rows


def child_encodings(path: Path, codecs_path: Path | None) -> list[tuple]:
    """:func:`encodings` in a child process, with ``codecs_path`` (a folder holding imagecodecs) on its path."""
    import json

    env = dict(os.environ)
    if codecs_path:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, (str(codecs_path), env.get("PYTHONPATH"))))
    code = (f"import sys, json; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_process as b; "
            f"print(json.dumps(b.encodings(b.Path({str(path)!r}))))")
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    sys.stderr.write(out.stderr)
    return json.loads(out.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--extra", action="store_true", help="also skinps measure and skinps correct")
    ap.add_argument("--output", type=Path, default=RESULTS)
    ap.add_argument("--codecs-path", type=Path, default=None,
                    help="folder holding imagecodecs (pip install --target DIR imagecodecs) for the encoding table "
                         "only; the commands run without it")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="skinps-bench-process-"))
    try:
        t0 = time.perf_counter()
        # rendered in a child: a forked child's peak RSS counts its parent's, so the parent stays small
        px = float(subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
                                   f"import bench_process as b; print(b.write_input(b.Path({str(work / 'acq')!r}), "
                                   f"{args.size}))"], check=True, capture_output=True, text=True).stdout)
        print(f"rendered and wrote the input in {time.perf_counter() - t0:.1f} s", flush=True)
        (work / "reference.py").write_text(REFERENCE)
        skinps = skinps_command()
        acq = str(work / "acq")
        variants = {
            "(a) skinps reconstruct (figures on, default)":
                lambda o: [*skinps, "reconstruct", acq, "-o", o, "--pixel-size-mm", f"{px}", "-q"],
            "(b) skinps reconstruct --no-figures":
                lambda o: [*skinps, "reconstruct", acq, "-o", o, "--pixel-size-mm", f"{px}", "-q", "--no-figures"],
            "(c) plain reference script (cv2, numpy, scipy.fft, tifffile)":
                lambda o: [sys.executable, str(work / "reference.py"), acq, o, f"{px}"],
            "(a) by the library, without the CLI parser and its command-module imports (diagnostic)":
                lambda o: [sys.executable, "-c", NO_PARSER, acq, o, f"{px}"],
            "(d) in memory: `reconstruct()` then `write_reconstruction()` with figures (the dock's and studies' API)":
                lambda o: [sys.executable, "-c", IN_MEMORY, acq, o, f"{px}"],
            "python + numpy, scipy.fft, cv2, tifffile imported (no work)":
                lambda o: [sys.executable, "-c", "import numpy, scipy.fft, cv2, tifffile"],
        }
        if args.extra:
            rec_dir = str(work / "rec")
            subprocess.run(variants["(b) skinps reconstruct --no-figures"](rec_dir), check=True,
                           stdout=subprocess.DEVNULL)
            variants["skinps measure (defaults, segmentation on, the recommended blue channel)"] = \
                lambda o: [*skinps, "measure", rec_dir, "-o", str(Path(o) / "m.csv")]
            variants["skinps correct --method gradient_spread"] = \
                lambda o: [*skinps, "correct", rec_dir, "--method", "gradient_spread", "-o", o, "-q"]
        times = {k: [] for k in variants}
        rss = {k: [] for k in variants}
        cpu = {k: [] for k in variants}
        for i in range(args.repeats):
            for j, (label, cmd) in enumerate(variants.items()):
                out = work / f"out_{i}_{j}"
                if "measure" in label:
                    out.mkdir()
                wall, peak, used = run_cpu(cmd(str(out)))
                times[label].append(wall)
                rss[label].append(peak)
                cpu[label].append(used)
                if i == 0 and out.exists():
                    size = folder_mib(out)
                    print(f"  {label}: output {size:.1f} MiB", flush=True)
                    rss.setdefault(("size", label), size)
            print(f"round {i + 1}/{args.repeats}: " + ", ".join(f"{t[-1]:.2f} s" for t in times.values()),
                  flush=True)
        traced = {}  # MiB; one run each (deterministic)
        for label, code in (("(a) `skinps reconstruct` (by the library, channel by channel)", NO_PARSER),
                            ("(d) in memory, then written", IN_MEMORY)):
            out = subprocess.run([sys.executable, "-c", TRACED, acq, str(work / f"traced_{len(traced)}"), f"{px}",
                                  code], check=True, capture_output=True, text=True).stdout
            traced[label] = int(out.split()[-1]) / 2**20
        height_file = work / "out_0_0" / "red" / "height.tif"
        enc = [("this environment", *row) for row in child_encodings(height_file, None)]
        if args.codecs_path:
            enc += [("+ imagecodecs", *row) for row in child_encodings(height_file, args.codecs_path)]
        figs = sorted(p.name for p in (work / "out_0_0").glob("*.png"))
        fig_kib = sum((work / "out_0_0" / f).stat().st_size for f in figs) / 1024
    finally:
        shutil.rmtree(work, ignore_errors=True)

    med = {k: statistics.median(v) for k, v in times.items()}
    keys = list(variants)
    ratio_a, ratio_b = med[keys[0]] / med[keys[2]], med[keys[1]] / med[keys[2]]
    mcpu = {k: statistics.median(v) for k, v in cpu.items()}
    load = os.getloadavg()
    in_mib = 4 * args.size**2 * 3 * 2 / 2**20
    lines = [
        "# Whole-process benchmark: `skinps reconstruct` vs a plain reference script",
        "",
        f"Written by `python benchmarks/bench_process.py --repeats {args.repeats}"
        f"{' --extra' if args.extra else ''}{' --codecs-path DIR' if args.codecs_path else ''}` — {machine()}, "
        f"numpy {np.__version__}.",
        "",
        f"Input: {args.size} × {args.size} px, 4 lights × R, G, B, 16 bits ({in_mib:.0f} MiB as uint16), "
        f"rendered once by `synthetic.rendering` and written as 4 colour PNGs + `lights.txt`. Each command is a "
        f"subprocess; the variants run interleaved, {args.repeats} rounds. Wall time from start to exit; peak "
        f"memory = the child's peak resident set and CPU = its user + system time (`os.wait4` rusage): on this "
        f"shared machine (load average {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f} at the end) the CPU time is "
        f"what a command costs whatever else runs, the wall time what one waits.",
        "",
        "| command | median wall (s) | min – max (s) | median CPU (s) | peak RSS median (MiB) | output (MiB) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for k in keys:
        size = rss.get(("size", k))
        lines.append(f"| {k} | {med[k]:.2f} | {min(times[k]):.2f} – {max(times[k]):.2f} | {mcpu[k]:.2f} | "
                     f"{statistics.median(rss[k]):.0f} | {'—' if size is None else f'{size:.1f}'} |")
    base_rss = statistics.median(rss[keys[5]])
    peak_a, peak_d = statistics.median(rss[keys[0]]), statistics.median(rss[keys[4]])
    lines += [
        "",
        f"Ratio (a)/(c) = **{ratio_a:.2f}×** wall, **{mcpu[keys[0]] / mcpu[keys[2]]:.2f}×** CPU (target ≤ 1.0×, "
        f"goal 0.5×); (b)/(c) = {ratio_b:.2f}× wall, {mcpu[keys[1]] / mcpu[keys[2]]:.2f}× CPU; (a) without "
        f"the parser's imports / (c) = {med[keys[3]] / med[keys[2]]:.2f}×. "
        f"Peak memory of (a): {peak_a:.0f} MiB = {peak_a / in_mib:.1f}× the uint16 input, "
        f"{(peak_a - base_rss) / in_mib:.1f}× above the {base_rss:.0f} MiB of an interpreter that only imports "
        f"numpy, scipy.fft, cv2 and tifffile (target ≤ 4×); (d), every channel held in memory: {peak_d:.0f} MiB = "
        f"{(peak_d - base_rss) / in_mib:.1f}× above that interpreter.",
        "",
        "Traced allocations (tracemalloc started after importing numpy, scipy.fft, cv2, tifffile, before reading the "
        "input, so the input and our own imports count; one run each):",
        "",
        "| path | traced peak (MiB) | × the uint16 input |",
        "| --- | ---: | ---: |",
        *[f"| {k} | {v:.1f} | {v / in_mib:.2f}× |" for k, v in traced.items()],
        "",
        f"Figures written by (a): {', '.join(figs)} ({fig_kib:.0f} KiB in all). Outputs of (a) and (c) differ: "
        "(a) also writes albedo, lights used, mask, report and figures.",
        "",
        "## float32 height TIFF encodings (the red height of (a), NaN outside the mask; best of 3)",
        "",
        "Without imagecodecs (not a dependency) tifffile compresses zlib with Python's zlib module and has no "
        "floating-point predictor; the second set runs with imagecodecs on the path (`--codecs-path`).",
        "",
        "| tifffile codecs | encoding | write (ms) | read (ms) | size (MiB) |",
        "| --- | --- | ---: | ---: | ---: |",
        *[f"| {env} | {lab} | {w:.0f} | {r:.0f} | {s:.2f} |" for env, lab, w, r, s in enc],
    ]
    write_results(args.output, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
