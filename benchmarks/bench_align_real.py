"""Evidence: motion compensation on real photometric-stereo frames moved by known motions (docs/motion.md).

Each real frame of UW psmImages (cat, buddha, horse, gray: 12 lights, 512×340, 8 bits) and DiLiGenT ball (96
lights, 612×512, 16 bits) is moved by a known Euclidean motion (frame 0 still, frames 1–4 at the corners ±6 px /
±1°, the others uniform within them, seed 0) with ``cv2.warpAffine`` (bicubic, rounded to the camera's integers),
then aligned with ``align_acquisition``. The table gives the motion error at the object's bounding-box corners and
at its centroid, and the mean angular error of grey least-squares PS against the static set's own PS (UW), the
fitted sphere (gray) and the true normals (ball): static, moved back by the TRUE motion (what interpolation
costs), aligned, not aligned. The helpers are the real-data test's (tests/test_alignment_real.py).

Run:  nice -n 10 python benchmarks/bench_align_real.py   (≈ 1 min; writes benchmarks/results/align_real.md)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

from _results import machine, write_results
from test_alignment_real import _motion_errors, _moved_and_aligned, _ps_errors

from napari_skinps.calibration.sphere import fit_sphere_mask, sphere_normals
from napari_skinps.io import native as io

DATA = HERE.parent.parent / "shared" / "data"


def main() -> int:
    rows = [("| object (frames) | measured: tiles / outline / left | motion error px: object corners / centroid | "
             "against | static | true motion back | **aligned** | not aligned | align s |"),
            "|---|---|---|---|---:|---:|---:|---:|---:|"]
    for obj in ("cat", "buddha", "horse", "gray", "ball"):
        acq = (io.load_diligent(DATA / "diligent_ball") if obj == "ball"
               else io.load_uw_psm(DATA / "uw_psmimages" / f"{obj}.txt"))
        t0 = time.perf_counter()
        track, result, sets = _moved_and_aligned(acq)
        seconds = time.perf_counter() - t0
        if obj == "ball":
            truths = {"true normals": acq.ground_truth.normals}
        elif obj == "gray":
            sphere = sphere_normals(fit_sphere_mask(acq.mask), acq.mask.shape)[0]
            truths = {"static PS": "static", "fitted sphere": sphere}
        else:
            truths = {"static PS": "static"}
        err = _ps_errors(sets, truths, acq.mask & result.valid)
        corner, centre = _motion_errors(result.motions, track, acq.mask)
        moved = result.motions[1:]
        counts = (sum(m.measured and m.method == "tiles" for m in moved),
                  sum(m.measured and m.method == "silhouette" for m in moved), sum(not m.measured for m in moved))
        for truth in truths:
            e = [err[(s, truth)] for s in ("static", "floor", "aligned", "unaligned")]
            rows.append(f"| {obj} ({acq.n_lights}) | {counts[0]} / {counts[1]} / {counts[2]} | {corner:.2f} / "
                        f"{centre:.2f} | {truth} | {e[0]:.2f}° | {e[1]:.2f}° | **{e[2]:.2f}°** | {e[3]:.2f}° "
                        f"| {seconds:.1f} |")
        print(rows[-1], flush=True)
    write_results(HERE / "results" / "align_real.md",
                  ["# Motion compensation on real frames moved by known motions (`benchmarks/bench_align_real.py`)", "",
                   f"{machine()}.", "", *rows])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
