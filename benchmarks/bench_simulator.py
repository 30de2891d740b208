"""Timing of the simulated rig's camera and controller link (not a test). Run:
``python benchmarks/bench_simulator.py [--repeats 30]``; writes ``benchmarks/results/simulator.md``.

The unit tests check only what cannot fail under load (a grab is deterministic, a persistent fault raises the
named error, an analyser change is acknowledged no earlier than its settle time); how long these take depends on
the machine's load, so it is measured here. Quantities, with the bound the unit test used to assert:

- ``SimulatedCamera.grab`` of a 128 × 128 scene at 3000 µs (the tests' ``SMALL`` scene; old bound: median
  < 10 ms);
- time until ``LedController.status()`` gives up on a controller that never answers correctly (persistent
  ``no_reply`` / ``garbled_reply`` fault, 0.1 s reply timeout, 2 retries; old bound: < 2 s);
- ``set_analyser`` reply time on ``DeviceSimulator(time_scale=1)`` with a 250 ms settle (old bound: < 0.6 s).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from napari_skinps.hardware import DeviceSimulator, LedController, SimulatorServer
from napari_skinps.hardware.camera_sim import SimulatedCamera
from napari_skinps.synthetic.rendering import SkinSampleSettings

from _results import machine, write_results  # benchmarks/_results.py (this folder is on sys.path)

RESULTS = Path(__file__).resolve().parent / "results" / "simulator.md"
TRANSPORT = "pty" if os.name == "posix" else "socket"
FAST = {"timeout_s": 0.1, "retries": 2, "reconnect_timeout_s": 1.0, "open_timeout_s": 1.0}  # the tests' link
SMALL = SkinSampleSettings(shape=(128, 128))  # the camera tests' scene
SETTLE_US = 250_000


def _timed(call, repeats: int) -> list[float]:
    """Wall times of ``call()`` in ms."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def camera_grab(repeats: int) -> list[float]:
    with SimulatedCamera(SMALL, seed=5) as cam:
        cam.lit = {(0, "red")}
        cam.grab(3000)  # warm-up: the radiance cache
        return _timed(lambda: cam.grab(3000), repeats)


def give_up(fault: str, repeats: int) -> list[float]:
    """Time until ``status()`` raises under a persistent ``fault``."""
    with SimulatorServer(DeviceSimulator(time_scale=0), transport=TRANSPORT) as srv:
        with LedController.open(srv.url, **FAST) as ctl:
            srv.inject(fault, count=None)

            def status():
                try:
                    ctl.status()
                except Exception:  # noqa: BLE001  (the error itself is the unit tests' business)
                    return
                raise RuntimeError(f"{fault}: status() did not fail")
            return _timed(status, repeats)


def analyser_settle(repeats: int) -> list[float]:
    device = DeviceSimulator(time_scale=1, analyser=True, analyser_settle_us=SETTLE_US)
    times = []
    with SimulatorServer(device, transport=TRANSPORT) as srv, LedController.open(srv.url, **FAST) as ctl:
        for state in ["crossed", "parallel"] * max(1, repeats // 2):
            times += _timed(lambda: ctl.set_analyser(state), 1)
    return times


def _row(name: str, values, old: str) -> str:
    v = np.asarray(values, float)
    return f"| {name} | {v.size} | {np.median(v):.1f} | {np.percentile(v, 95):.1f} | {v.max():.1f} | {old} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args(argv)
    n = args.repeats
    rows = [_row("`SimulatedCamera.grab`, 128², 3000 µs", camera_grab(n), "median < 10 ms"),
            _row("`status()` gives up, persistent `no_reply`", give_up("no_reply", max(3, n // 5)), "< 2000 ms"),
            _row("`status()` gives up, persistent `garbled_reply`", give_up("garbled_reply", max(3, n // 5)),
                 "< 2000 ms"),
            _row(f"`set_analyser` change, {SETTLE_US // 1000} ms settle, time_scale=1",
                 analyser_settle(max(2, n // 5)), "< 600 ms")]
    lines = ["# Simulated camera and controller link timing", "",
             f"`python benchmarks/bench_simulator.py --repeats {n}` on {machine()}, link over a {TRANSPORT} with a "
             "0.1 s reply timeout and 2 retries. Times in ms.", "",
             "| quantity | n | median | p95 | max | old unit-test bound |",
             "|---|---:|---:|---:|---:|---|", *rows, ""]
    write_results(RESULTS, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
