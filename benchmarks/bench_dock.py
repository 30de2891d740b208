"""The Reconstruction dock's wall time: from pressing Run to the new layers drawn, beside the computation it reports.

A real napari viewer (shown; run under Xvfb at 1920 × 1080) opens the bundled sample (1000 × 1000, 4 lights ×
red, green, blue, white), docks the Reconstruction widget and presses Run ``--repeats`` times (the first run
creates the layers, later ones update them in place; both are reported). Per run:

- **wall**: from the button press to the first canvas draw after the layers were added (a handler on the vispy
  canvas' draw event, so the time includes napari's layer creation, slicing, thumbnails and the texture
  upload — what the user waits for);
- **dock's wall**: what the dock itself reports (Run → its timer after adding the layers), to check it;
- **reconstruction**: ``Reconstruction.timings_s["total"]`` (what the summary used to report alone);
- **worker**: the job off the GUI thread up to the layers (reconstruction + layer data);
- **GUI**: adding the layers on the GUI thread.
The evaluation against the ground truth runs after the draw and is not part of the wait.

With ``--profile`` the GUI-thread part of the last run is profiled (cProfile, top entries printed).
Writes ``benchmarks/results/dock.md``.

Run:  xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python benchmarks/bench_dock.py [--repeats 5] [--profile first|last]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import sys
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
        times["added"] = time.perf_counter()

    def on_draw(_event=None):
        if "added" in times and "drawn" not in times:
            times["drawn"] = time.perf_counter()
            if profiler is not None:
                profiler.disable()

    dock._on_layers = timed_callback
    canvas.events.draw.connect(on_draw)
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", choices=("first", "last"), help="profile the GUI thread of that run")
    args = parser.parse_args(argv)

    import napari
    from qtpy.QtWidgets import QApplication

    from napari_skinps._widgets.reconstruction import ReconstructionWidget

    viewer = napari.Viewer(show=True)
    viewer.window._qt_window.resize(1920, 1080)
    viewer.open_sample("napari-skinps", "skin_forehead")
    dock = ReconstructionWidget(viewer)
    viewer.window.add_dock_widget(dock, name="Reconstruction", area="right")
    app = QApplication.instance()
    _wait(app, lambda: dock.acquisition.value is not None)
    runs = []
    for i in range(args.repeats + 1):  # run 0 creates the layers; the others update them
        runs.append(run_once(app, viewer, dock, profile=i == {"first": 0, "last": args.repeats}.get(args.profile)))
        r = runs[-1]
        print(f"run {i}: wall {r['wall']:.2f} s (dock {r['dock_wall']:.2f} s), reconstruction "
              f"{r['reconstruction']:.2f} s, worker {r['worker']:.2f} s, GUI {r['gui']:.2f} s", file=sys.stderr)
    summary = dock.results.value
    viewer.close()

    def med(key, rs):
        return statistics.median(r[key] for r in rs)

    later = runs[1:]
    lines = ["# Reconstruction dock: wall time vs computation", "",
             f"{machine()}; napari {napari.__version__}; the bundled sample (1000 × 1000, 4 lights × 4 channels, "
             f"all ticked by default); {args.repeats} update runs after the first. Command: "
             "`xvfb-run -a -s \"-screen 0 1920x1080x24\" .venv/bin/python benchmarks/bench_dock.py`.", "",
             "| run | wall (s) | dock's wall (s) | reconstruction (s) | worker (s) | GUI thread (s) | "
             "wall / reconstruction | wall / worker |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for label, rs in (("first (layers created)", runs[:1]), (f"update (median of {len(later)})", later)):
        w, d, r, k, g = (med(key, rs) for key in ("wall", "dock_wall", "reconstruction", "worker", "gui"))
        lines.append(f"| {label} | {w:.2f} | {d:.2f} | {r:.2f} | {k:.2f} | {g:.2f} | {w / r:.2f} | {w / k:.2f} |")
    lines += ["", "The dock's summary after the last run:", "", "```text", summary, "```"]
    if args.profile:
        run = runs[0] if args.profile == "first" else runs[-1]
        lines += ["", f"GUI-thread profile of the {args.profile} run (cProfile, cumulative):", "", "```text",
                  run["profile"].strip(), "```"]
    write_results(RESULTS, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
