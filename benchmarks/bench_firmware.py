"""Timing of the reference firmware built for the host, and of the simulator (not a test). Run:
``python benchmarks/bench_firmware.py [--repeats 10]``; writes ``benchmarks/results/firmware.md``.

The tests check only what cannot fail under load (a trigger pulse lasts at least its exposure, an analyser
change is acknowledged only after its settle time); how much longer they take depends on the machine's load,
so it is measured here instead. The firmware (``firmware/skinps_led`` with the host shims, built by g++ as the
tests do, ``tests/hardware/firmware_host.py``) runs as a process on a pty behind the real driver. Quantities:

- trigger overshoot = ``ACT=`` (pulse width the firmware measured with ``micros()``) − commanded exposure, over
  a 4 LEDs × R, G, B sequence at 3000 / 2500 / 1500 µs; the old unit test required < 5000 µs;
- trigger round trip = host wall time from sending ``TRIGGER`` to its reply − commanded exposure;
- the same overshoot for ``DeviceSimulator(time_scale=1)`` at 40 ms (the old test required < 20 000 µs);
- ``POL`` reply time for a change (servo build, 80 ms settle; the old test required < settle + 200 ms) and for
  a repeat (no move; the old test required < settle).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from napari_skinps.hardware import DeviceSimulator, LedController, SimulatorServer

from _results import machine, write_results  # benchmarks/_results.py (this folder is on sys.path)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "hardware"))
import firmware_host  # noqa: E402  (tests/hardware/firmware_host.py: the tests' build and pty helpers)

RESULTS = Path(__file__).resolve().parent / "results" / "firmware.md"
EXPOSURES_US = {"red": 3000, "green": 2500, "blue": 1500}
SETTLE_MS = 80
LINK = {"timeout_s": 1.0, "retries": 2, "reconnect_timeout_s": 2.0, "open_timeout_s": 2.0}


def _sequence(ctl: LedController) -> tuple[list[float], list[float]]:
    """One 12-trigger sequence: (overshoot µs, round trip − exposure µs) per trigger."""
    over, trip = [], []
    for colour, us in EXPOSURES_US.items():
        ctl.set_exposure(colour, us)
    for index in range(4):
        for colour, us in EXPOSURES_US.items():
            r = ctl.trigger(index, colour)
            over.append(r.actual_us - us)
            trip.append((r.t_done_s - r.t_sent_s) * 1e6 - us)
    ctl.all_off()
    return over, trip


@contextlib.contextmanager
def _driver(binary: Path):
    """The real driver talking to the firmware process over its pty."""
    proc, master, slave = firmware_host.start(binary)
    try:
        with LedController.open(os.ttyname(slave), **LINK) as ctl:
            yield ctl
    finally:
        firmware_host.stop(proc, master, slave)


def firmware_triggers(binary: Path, repeats: int) -> tuple[list[float], list[float]]:
    over, trip = [], []
    with _driver(binary) as ctl:
        _sequence(ctl)  # warm-up
        for _ in range(repeats):
            o, t = _sequence(ctl)
            over += o
            trip += t
    return over, trip


def firmware_pol(binary: Path, repeats: int) -> tuple[list[float], list[float]]:
    """(change, repeat) reply times of ``POL``, ms."""
    moved, repeated = [], []
    with _driver(binary) as ctl:
        for state in ["parallel", "crossed"] * repeats:
            for sink in (moved, repeated):  # a change, then the same state again
                t0 = time.perf_counter()
                ctl.set_analyser(state)
                sink.append((time.perf_counter() - t0) * 1e3)
    return moved, repeated


def simulator_triggers(repeats: int) -> list[float]:
    over = []
    with SimulatorServer(DeviceSimulator(time_scale=1.0), transport="pty" if os.name == "posix" else "socket") as srv:
        with LedController.open(srv.url, **LINK) as ctl:
            ctl.set_exposure("red", 40_000)
            for _ in range(repeats):
                over.append(ctl.trigger(0, "red").actual_us - 40_000)
    return over


def _row(name: str, values, unit: str, old: str) -> str:
    v, f = np.asarray(values, float), ".1f" if unit == "ms" else ".0f"
    return (f"| {name} | {v.size} | {np.median(v):{f}} | {np.percentile(v, 95):{f}} | {v.max():{f}} | {unit} "
            f"| {old} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    if firmware_host.compiler() is None:
        print("needs a POSIX host with g++ (scripts/install.sh installs it)", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "plain").mkdir()
        (Path(tmp) / "servo").mkdir()
        plain = firmware_host.build(Path(tmp) / "plain")
        servo = firmware_host.build(Path(tmp) / "servo", "HAVE_ANALYSER=1", f"ANALYSER_SETTLE_MS={SETTLE_MS}")
        over, trip = firmware_triggers(plain, args.repeats)
        moved, repeated = firmware_pol(servo, args.repeats)
    sim = simulator_triggers(args.repeats)
    rows = [_row("firmware trigger overshoot (`ACT=` − exposure)", over, "µs", "< 5000 µs"),
            _row("firmware trigger round trip − exposure", trip, "µs", "—"),
            _row("simulator trigger overshoot, 40 ms, time_scale=1", sim, "µs", "< 20 000 µs"),
            _row(f"firmware `POL` change ({SETTLE_MS} ms settle)", moved, "ms", f"< {SETTLE_MS + 200} ms"),
            _row("firmware `POL` repeat (no move)", repeated, "ms", f"< {SETTLE_MS} ms")]
    lines = ["# Firmware and simulator timing (host build on a pty)", "",
             f"`python benchmarks/bench_firmware.py --repeats {args.repeats}` on {machine()}. The host process "
             "shares the CPU, so the tails measure the machine's load as much as the firmware.", "",
             "| quantity | n | median | p95 | max | unit | old unit-test bound |",
             "|---|---:|---:|---:|---:|---|---|", *rows, ""]
    write_results(RESULTS, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
