"""The Reconstruction dock's wall time: from pressing Run to the new layers drawn, beside the computation it reports.

A real napari viewer (shown; run under Xvfb at 1920 × 1080) opens the bundled sample (1000 × 1000, 4 lights ×
red, green, blue, white), docks the Reconstruction widget and presses Run ``--repeats`` times (the first run
creates the layers, later ones update them in place; both are reported). Per run:

- **wall**: from the button press to the end of the first canvas draw after the first batch of layers (the
  picture) was added (a handler run last on the vispy canvas' draw event, so the time includes napari's layer
  creation, slicing, thumbnails and the texture upload — what the user waits for);
- **dock's wall**: what the dock itself reports (Run → its timer after adding the layers), to check it;
- **all layers**: Run → the last batch (the hidden layers) added, as the dock reports it;
- **reconstruction**: ``Reconstruction.timings_s["total"]`` (what the summary used to report alone);
- **worker**: the job off the GUI thread up to the layers (reconstruction + layer data);
- **GUI**: adding the layers on the GUI thread.
The evaluation against the ground truth runs after the draw and is not part of the wait. Each first run is made
in a fresh process (``--fresh`` of them; the first process then makes the ``--repeats`` updates), and the time
to open the dock (build it, dock it, the canvas drawn again) is reported beside it.

With ``--profile`` the GUI-thread part of the last run is profiled (cProfile, top entries printed).
Writes ``benchmarks/results/dock.md``.

Run:  xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python benchmarks/bench_dock.py [--repeats 5] [--fresh 5]
      [--profile first|last]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import machine, write_results  # benchmarks/_results.py (this folder is on sys.path)

RESULTS = Path(__file__).parent / "results" / "dock.md"


def _wait(app, predicate, timeout_s: float = 300.0) -> None:
    end = time.perf_counter() + timeout_s
    while not predicate():
        app.processEvents()
        time.sleep(0.001)
        if time.perf_counter() > end:
            raise TimeoutError("the dock did not finish")


def run_once(app, viewer, dock, *, profile: bool = False) -> dict:
    """Press Run, wait until the layers are drawn and the evaluation is done; the times of that run (s)."""
    canvas = viewer.window._qt_viewer.canvas._scene_canvas  # the vispy canvas: its draw event is "drawn"
    times: dict = {}
    callback = dock._on_layers
    profiler = cProfile.Profile() if profile else None

    def timed_callback(result):
        if profiler is not None:
            profiler.enable()
        callback(result)  # the profiler runs on until the draw
        times.setdefault("added", time.perf_counter())  # the first batch: what makes the picture

    def on_draw(_event=None):
        if "added" in times and "drawn" not in times:
            times["drawn"] = time.perf_counter()
            if profiler is not None:
                profiler.disable()

    dock._on_layers = timed_callback
    canvas.events.draw.connect(on_draw, position="last")  # after the scene was drawn (texture upload included)
    try:
        t0 = time.perf_counter()
        dock.run()
        _wait(app, lambda: dock.worker is None and "drawn" in times)
    finally:
        canvas.events.draw.disconnect(on_draw)
        del dock._on_layers  # back to the method
    if dock.error.value:
        raise RuntimeError(dock.error.value)
    times.update(dock.timings)  # reconstruction, worker, gui and the dock's own wall
    times["dock_wall"] = times.pop("wall")
    times["wall"] = times["drawn"] - t0
    if profiler is not None:
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats("cumulative").print_stats(25)
        times["profile"] = out.getvalue()
    return times


def session(repeats: int, profile: str | None) -> tuple[list, str, str]:
    """One viewer (a fresh process): its first run and ``repeats`` updates; ``(runs, summary, napari version)``."""
    import napari
    from qtpy.QtWidgets import QApplication

    from napari_skinps._widgets.reconstruction import ReconstructionWidget

    viewer = napari.Viewer(show=True)
    viewer.window._qt_window.resize(1920, 1080)
    viewer.open_sample("napari-skinps", "skin_forehead")
    app = QApplication.instance()
    canvas, drawn = viewer.window._qt_viewer.canvas._scene_canvas, []

    def on_draw(_event=None):
        drawn.append(time.perf_counter())

    for _ in range(50):  # the sample drawn, the event loop idle
        app.processEvents()
        time.sleep(0.01)
    t_open = time.perf_counter()  # opening the dock: until the canvas is drawn again beside it
    dock = ReconstructionWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Reconstruction", area="right")
    _wait(app, lambda: dock.acquisition.value is not None)
    canvas.events.draw.connect(on_draw, position="last")
    drawn.clear()
    canvas.update()
    _wait(app, lambda: drawn)
    canvas.events.draw.disconnect(on_draw)
    open_s = drawn[0] - t_open
    runs = []
    for i in range(repeats + 1):  # run 0 creates the layers; the others update them
        runs.append(run_once(app, viewer, dock, profile=i == {"first": 0, "last": repeats}.get(profile)))
        r = runs[-1]
        print(f"run {i}: wall {r['wall']:.2f} s (dock {r['dock_wall']:.2f} s), reconstruction "
              f"{r['reconstruction']:.2f} s, worker {r['worker']:.2f} s, GUI {r['gui']:.2f} s", file=sys.stderr)
    runs[0]["open"] = open_s
    summary = dock.results.value
    viewer.close()
    return runs, summary, napari.__version__


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="update runs after the first (first process)")
    parser.add_argument("--fresh", type=int, default=5, help="first runs, each in a fresh process and viewer")
    parser.add_argument("--profile", choices=("first", "last"), help="profile the GUI thread of that run")
    parser.add_argument("--child", help=argparse.SUPPRESS)  # JSON file a child process writes its runs to
    args = parser.parse_args(argv)
    if args.child:
        Path(args.child).write_text(json.dumps(session(args.repeats, args.profile)), encoding="utf-8")
        return 0

    # every first run in its own process: a second viewer in one process would find napari's and vispy's
    # one-time work (imports, shaders, layer-control classes) done and under-state what a user waits for
    firsts, later, summary, version, profiled = [], [], "", "", None
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.fresh):
            out = Path(tmp) / f"{i}.json"
            cmd = [sys.executable, __file__, "--child", str(out), "--repeats", str(args.repeats if i == 0 else 0)]
            if i == 0 and args.profile:
                cmd += ["--profile", args.profile]
            subprocess.run(cmd, check=True)
            runs, text, version = json.loads(out.read_text(encoding="utf-8"))
            firsts.append(runs[0])
            if i == 0:
                later, summary = runs[1:], text
                profiled = runs[0] if args.profile == "first" else runs[-1]

    def med(key, rs):
        return statistics.median(r[key] for r in rs)

    lines = ["# Reconstruction dock: wall time vs computation", "",
             f"{machine()}; napari {version}; the bundled sample (1000 × 1000, 4 lights × 4 channels, "
             f"all ticked by default); {len(firsts)} first runs, each in a fresh process and viewer, and "
             f"{len(later)} update runs after the first one. \"all layers\": Run → the hidden layers (normals, "
             "other heights) added too. Command: "
             "`xvfb-run -a -s \"-screen 0 1920x1080x24\" .venv/bin/python benchmarks/bench_dock.py`.", "",
             "| run | wall (s) | dock's wall (s) | all layers (s) | reconstruction (s) | worker (s) | GUI thread (s) | "
             "wall / reconstruction | wall / worker |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for label, rs in ((f"first (layers created; median of {len(firsts)})", firsts),
                      (f"update (median of {len(later)})", later)):
        if not rs:
            continue
        w, d, a, r, k, g = (med(key, rs) for key in ("wall", "dock_wall", "all", "reconstruction", "worker", "gui"))
        lines.append(f"| {label} | {w:.2f} | {d:.2f} | {a:.2f} | {r:.2f} | {k:.2f} | {g:.2f} | {w / r:.2f} | "
                     f"{w / k:.2f} |")
    lines += ["", "First runs, one per process (wall / reconstruction): "
              + ", ".join(f"{r['wall']:.2f} / {r['reconstruction']:.2f}" for r in firsts) + " s. Opening the dock "
              f"(its widget built and docked, the canvas drawn beside it): median {med('open', firsts):.2f} s.",
              "", "The dock's summary after the last run:", "", "```text", summary, "```"]
    if args.profile:
        lines += ["", f"GUI-thread profile of the {args.profile} run (cProfile, cumulative):", "", "```text",
                  profiled["profile"].strip(), "```"]
    write_results(RESULTS, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
