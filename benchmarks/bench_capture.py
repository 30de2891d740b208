"""Sequencing overhead of the capture with the simulated rig (not a test). Run:
``python benchmarks/bench_capture.py [--sizes 256 1000] [--repeats 5]``; writes ``benchmarks/results/capture.md``.

Definition (issue 5 §3: target ≤ 20 ms per frame). The simulated controller runs in real time
(``DeviceSimulator(time_scale=1)``: each ``TRIGGER`` holds for its exposure) behind a real byte stream (TCP
socket and pty, through pyserial); the camera is the simulated rig. For each frame k of a 4 LEDs × R, G, B capture

    overhead_k = frame_k − exposure_k − render_k

where ``frame_k`` is the wall time from the frame's first command to the end of its saturation/darkness checks
(``time.perf_counter``), ``exposure_k`` is the trigger pulse the device measured (``ACT=``; on hardware the sensor
integrates during it), and ``render_k`` is the simulated sensor's image formation (``SimulatedCamera.expose``:
radiance × exposure, shot/read noise, quantisation; on hardware that is the camera's own work). The overhead is
what the sequencing adds: the serial round trip of ``TRIGGER <led> <colour>`` (encode, CRC, write, the device's
200 µs settling, reply, decode), handing the frame from the camera, copying it into the acquisition, the checks
and the records. Writing the file happens once, after the last frame, and is reported separately.

Each size and link is also run multiplexed (``CapturePlan(multiplexed=True)``: 4 RGB frames, one ``MULTI`` each,
an RGB simulated camera); the table adds the rig's modelled capture time (``hardware.timing``), which is what
the hardware would take, unlike the simulator's wall time.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from napari_skinps.hardware.camera_sim import SimulatedCamera
from napari_skinps.hardware.capture_records import CapturePlan
from napari_skinps.hardware.led_controller import LedController
from napari_skinps.hardware.sequence import capture
from napari_skinps.hardware.sim_server import SimulatorServer
from napari_skinps.hardware.simulator import DeviceSimulator
from napari_skinps.synthetic.rendering import SkinSampleSettings

RESULTS = Path(__file__).resolve().parent / "results" / "capture.md"
TARGET_MS = 20.0


def run(size: int, transport: str, repeats: int, folder: Path, multiplexed: bool = False) -> dict:
    # Lambertian + shadows: the overhead does not depend on the scene, and the radiance cache renders fast
    settings = SkinSampleSettings(shape=(size, size), interreflection=False, subsurface=False, specular=False)
    overheads, frames, totals, saves = [], [], [], []
    with SimulatorServer(DeviceSimulator(time_scale=1.0), transport=transport) as server:
        with LedController.open(server.url) as ctl, SimulatedCamera(settings, device=server, bit_depth=12,
                                                                     full_scale_exposure_us=4000,
                                                                     sensor="rgb" if multiplexed else "mono") as cam:
            for r in range(repeats + 1):  # the first run warms up (imports, caches)
                result = capture(ctl, cam, CapturePlan(multiplexed=multiplexed),
                                 output=folder / f"{size}-{transport}-{r}-{multiplexed}",
                                 light_dirs=cam.light_dirs, pixel_size_mm=cam.pixel_size_mm)
                if r == 0:
                    continue
                overheads += [f.overhead_s for f in result.frames]
                frames += [f.frame_s for f in result.frames]
                totals.append(result.total_s)
                saves.append(result.save_s)
                modelled = result.acquisition.metadata.extra["capture"]["modelled_total_s"]
    ms = lambda a, f: 1e3 * float(f(a))  # noqa: E731
    return {"size": size, "transport": transport, "frames": len(overheads), "modelled": 1e3 * modelled,
            "mode": "multiplexed" if multiplexed else "sequential",
            "mean": ms(overheads, np.mean), "p95": ms(overheads, lambda a: np.percentile(a, 95)),
            "max": ms(overheads, np.max), "frame": ms(frames, np.mean), "total": ms(totals, np.mean),
            "save": ms(saves, np.mean)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 1000])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    transports = ["socket"] + (["pty"] if os.name == "posix" else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            for transport, multiplexed in [(t, m) for t in transports for m in (False, True)]:
                row = run(size, transport, args.repeats, Path(tmp), multiplexed)
                rows.append(row)
                print(f"{size:>5} px {transport:<6} {row['mode']:<11} overhead mean {row['mean']:.2f} ms  p95 {row['p95']:.2f}  "
                      f"max {row['max']:.2f}  (frame {row['frame']:.1f} ms, capture {row['total']:.0f} ms, "
                      f"save {row['save']:.0f} ms)", flush=True)
    worst = max(r["max"] for r in rows)
    lines = [
        "# Capture sequencing overhead (simulated rig)",
        "",
        f"`python benchmarks/bench_capture.py --sizes {' '.join(map(str, args.sizes))} --repeats {args.repeats}` "
        f"on {platform.machine()} {platform.system()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores (shared), {time.strftime('%Y-%m-%d')}.",
        "",
        "One capture = 4 LEDs × red, green, blue at 6 / 8 / 10 ms (96 ms of exposure). The simulated controller "
        "holds each trigger for its real exposure behind a real byte stream (pyserial over a TCP socket or a pty). "
        "Overhead per frame = frame wall time − trigger pulse measured by the device (`ACT=`) − the simulated "
        "sensor's image formation (see the script's docstring). Target: ≤ 20 ms per frame.",
        "",
        "| image | link | capture | frames | overhead mean (ms) | p95 (ms) | max (ms) | frame (ms) | capture (ms) "
        "| modelled rig time (ms) | save (ms) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        *(f"| {r['size']}×{r['size']} | {r['transport']} | {r['mode']} | {r['frames']} | {r['mean']:.2f} | "
          f"{r['p95']:.2f} | {r['max']:.2f} | {r['frame']:.1f} | {r['total']:.0f} | {r['modelled']:.0f} | "
          f"{r['save']:.0f} |" for r in rows),
        "",
        f"Worst frame: {worst:.2f} ms → target {'met' if worst <= TARGET_MS else 'NOT met'} "
        f"(≤ {TARGET_MS:.0f} ms/frame). The thesis rig took about 0.6 s for its 12 images (§4.5.1).",
        "",
    ]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {RESULTS}")
    return 0 if worst <= TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
