"""Regenerate README's screenshots: one per dock, in the state a user reaches on the bundled sample.

Each dock is opened the way a user opens it (*Plugins ▸ napari-skinps ▸ …*) in a 1920 × 1080 napari window on
the bundled forehead sample, its buttons pressed as a user would (defaults everywhere), and the whole window is
saved once its workers are done:

- ``reconstruction.png``     Run: the relief of the recommended channel, in mm; ``reconstruction-3d.png``: the
                              3D toggle (the Surface, tilted); ``docs/screenshot.png`` (README's first image) is
                              the latter;
- ``measurement.png``        Wrinkles & roughness: Detect wrinkles, then Measure (whole map);
- ``profiles.png``           Height profiles: one line drawn across the wrinkles;
- ``interreflection.png``    Interreflection correction: Run correction (its default method);
- ``validation.png``         Validation: the sample's true height as the reference, Register and compare;
- ``polarisation.png``, ``calibration.png``: the dock opened on the sample (their inputs — polarised pairs, a
                              chart photo — are not part of the forehead sample);
- ``capture.png``            Capture (last: it clears the viewer): the simulated rig connected, one capture of
                              subject "S017".

A dock that fails is reported and skipped; the others are still written. Run (on a machine with a display or
under Xvfb)::

    xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python scripts/screenshots.py [--only NAME ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SIZE = (1920, 1080)
TIMEOUT_S = 300.0


def _wait(app, predicate, timeout_s: float = TIMEOUT_S) -> None:
    end = time.perf_counter() + timeout_s
    while not predicate():
        app.processEvents()
        time.sleep(0.01)
        if time.perf_counter() > end:
            raise TimeoutError("the dock did not finish in time")


def _settle(app, seconds: float = 0.5) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        app.processEvents()
        time.sleep(0.01)


def _press(app, dock, button) -> None:
    """Click ``button`` (a magicgui PushButton) and wait for the dock's worker."""
    button.native.click()
    _wait(app, lambda: getattr(dock, "worker", None) is None)
    _settle(app)
    error = getattr(dock, "error", None)
    if error is not None and error.value:
        raise RuntimeError(f"{type(dock).__name__}: {error.value}")


class Session:
    """One napari window on the sample, reconstructed once; docks are added and removed one at a time."""

    def __init__(self):
        import napari
        from qtpy.QtWidgets import QApplication

        self.viewer = napari.Viewer(show=True, title="napari-skinps")
        self.viewer.window._qt_window.resize(*SIZE)
        self.viewer.open_sample("napari-skinps", "skin_forehead")
        self.app = QApplication.instance()
        self._recon_frame, self.recon = self.viewer.window.add_plugin_dock_widget("napari-skinps", "Reconstruction")
        _settle(self.app)

    def open(self, name: str):
        """Open dock ``name`` alone on the right: the Reconstruction dock is hidden meanwhile, so the shot shows
        the dock at the height a user gets, not squeezed to its minimum under another one."""
        self._recon_frame.hide()
        _, dock = self.viewer.window.add_plugin_dock_widget("napari-skinps", name)
        _settle(self.app, 0.3)
        return dock

    def close(self, dock) -> None:
        self.viewer.window.remove_dock_widget(dock)
        self._recon_frame.show()
        _settle(self.app, 0.2)

    def shot(self, path: Path) -> Path:
        from skimage.io import imsave

        _settle(self.app)
        image = self.viewer.screenshot(canvas_only=False, flash=False)
        path.parent.mkdir(parents=True, exist_ok=True)
        imsave(path, image, check_contrast=False)
        return path

    def reconstructed(self) -> None:
        if self.recon.reconstruction is None:
            _press(self.app, self.recon, self.recon.run_button)


# --------------------------------------------------------------------------------------------- per dock
def reconstruction(s: Session, out: Path) -> list[Path]:
    s.reconstructed()
    paths = [s.shot(out / "reconstruction.png")]
    s.viewer.dims.ndisplay = 3  # the dock's Surface, tilted
    _settle(s.app, 1.0)
    paths.append(s.shot(out / "reconstruction-3d.png"))
    if out.resolve() == (DOCS / "screenshots").resolve():
        paths.append(s.shot(DOCS / "screenshot.png"))
    s.viewer.dims.ndisplay = 2
    _settle(s.app)
    return paths


def _pressing(name: str, file: str, *buttons: str):
    """A dock opened after the reconstruction, its ``buttons`` (attribute names) pressed in turn."""
    def shoot(s: Session, out: Path) -> list[Path]:
        s.reconstructed()
        dock = s.open(name)
        try:
            for button in buttons:
                _press(s.app, dock, getattr(dock, button))
            return [s.shot(out / file)]
        finally:
            s.close(dock)
    return shoot


def profiles(s: Session, out: Path) -> list[Path]:
    s.reconstructed()
    dock = s.open("Height profiles")
    try:
        dock.add_button.native.click()
        _settle(s.app)
        layer = s.viewer.layers.selection.active  # the new profile Shapes layer (in mm, like the heights)
        h, w = np.asarray(s.viewer.layers["albedo"].data).shape[:2]
        layer.add_lines(np.array([[0.15 * h, 0.5 * w], [0.85 * h, 0.55 * w]]))  # pixels: down across the wrinkles
        _settle(s.app, 1.5)  # the dock's debounce, then its plot
        return [s.shot(out / "profiles.png")]
    finally:
        s.close(dock)


def validation(s: Session, out: Path) -> list[Path]:
    from napari_skinps.io.native import write_height_tiff

    s.reconstructed()
    dock = s.open("Validation")
    try:
        acq = s.recon.reconstruction.acquisition
        with tempfile.TemporaryDirectory() as tmp:  # the sample's true height stands for a reference device
            ref = write_height_tiff(Path(tmp) / "reference.tif", acq.ground_truth.height_mm.astype(np.float32),
                                    pixel_size_mm=acq.pixel_size_mm)
            dock.load(ref)
            _wait(s.app, lambda: dock.worker is None)
            _press(s.app, dock, dock.run_button)
        return [s.shot(out / "validation.png")]
    finally:
        s.close(dock)


def capture(s: Session, out: Path) -> list[Path]:
    s.viewer.layers.clear()  # a capture starts a new acquisition (so it runs last)
    dock = s.open("Capture")
    try:
        _press(s.app, dock, dock.connect_button)  # the simulated rig is the default controller and camera
        dock.subject_id.value = "S017"  # a pseudonymous code, as the dock asks
        with tempfile.TemporaryDirectory() as tmp:
            dock.output.value = Path(tmp) / "S017.skinps.tif"
            _press(s.app, dock, dock.capture_button)
            _wait(s.app, lambda: dock.worker is None)
            s.viewer.reset_view()
            return [s.shot(out / "capture.png")]
    finally:
        dock.close()
        s.close(dock)


def _opened(name: str, file: str):
    def shoot(s: Session, out: Path) -> list[Path]:
        dock = s.open(name)
        try:
            return [s.shot(out / file)]
        finally:
            s.close(dock)
    return shoot


DOCKS = {"reconstruction": reconstruction,
         "measurement": _pressing("Wrinkles & roughness", "measurement.png", "detect_button", "measure_button"),
         "profiles": profiles,
         "interreflection": _pressing("Interreflection correction", "interreflection.png", "run_button"),
         "validation": validation,
         "polarisation": _opened("Polarisation", "polarisation.png"),
         "calibration": _opened("Calibration", "calibration.png"), "capture": capture}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(DOCKS), help="these docks only")
    parser.add_argument("--out", type=Path, default=DOCS / "screenshots", help="folder (default docs/screenshots)")
    args = parser.parse_args(argv)
    session = Session()
    failed = []
    for name in args.only or DOCKS:
        t = time.perf_counter()
        try:
            for path in DOCKS[name](session, args.out):
                print(f"{name}: wrote {path} ({time.perf_counter() - t:.1f} s)")
        except Exception:  # noqa: BLE001 (one dock's failure must not stop the others)
            failed.append(name)
            print(f"{name}: FAILED\n{traceback.format_exc()}", file=sys.stderr)
    session.viewer.close()
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
