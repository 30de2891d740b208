"""Timings of the normal integrators (not a test). Run: ``python benchmarks/bench_integration.py [sizes...]``.

Prints the median and best wall time of ``integrate`` per method and size (square images, a smooth random
surface; for "lsq" also with a circular mask), and the RMS error after piston removal relative to the height
range. Defaults: 500, 1000, 2000 pixels; fft and lsq are run fewer times at large sizes.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from scipy import ndimage

from napari_skinps.reconstruction.integration import integrate


def surface(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth random height (pixels) and its gradients p = dz/dx, q = dz/dy (y up), float32."""
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.standard_normal((n, n)), n / 40, mode="reflect") * n / 4
    d_row, d_col = np.gradient(z)
    return z.astype(np.float32), d_col.astype(np.float32), (-d_row).astype(np.float32)


def timed(fn, repeats: int) -> tuple[float, float, np.ndarray]:
    out = fn()  # warm-up (caches, FFT plans)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(np.min(times)), out


def rms_rel(h: np.ndarray, z: np.ndarray, mask: np.ndarray | None = None) -> float:
    m = np.ones(z.shape, bool) if mask is None else mask
    d = h[m] - (z[m] - z[m].mean())
    return float(np.sqrt(np.mean(d**2)) / np.ptp(z[m]))


def main(sizes: list[int]) -> None:
    print(f"{'size':>6} {'method':<14} {'median ms':>10} {'best ms':>9} {'rms/range':>10}")
    for n in sizes:
        z, p, q = surface(n)
        rr, cc = np.mgrid[:n, :n]
        disk = (rr - n / 2) ** 2 + (cc - n / 2) ** 2 < (0.45 * n) ** 2
        cases = [
            ("dct", {}, None, 20),
            ("fft", {}, None, 5 if n <= 1000 else 2),
            ("fft periodic", {"boundary": "periodic"}, None, 5),
            ("lsq", {}, None, 2 if n <= 1000 else 1),
            ("lsq disk", {}, disk, 2 if n <= 1000 else 1),
        ]
        for label, opts, mask, reps in cases:
            method = label.split()[0]
            med, best, h = timed(lambda: integrate(p, q, method=method, mask=mask, **opts), reps)
            print(f"{n:>6} {label:<14} {med * 1e3:>10.1f} {best * 1e3:>9.1f} {rms_rel(h, z, mask):>10.2e}")
    n = 1000
    z, p, q = surface(n)
    t0 = time.perf_counter()
    for _ in range(3):
        integrate(p, q, method="dct")
    print(f"3 x dct at {n}^2 (pipeline budget share): {(time.perf_counter() - t0) * 1e3:.1f} ms")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [500, 1000, 2000])
