"""The near-LED rows of the "Calibration" dock: LED positions from a chrome sphere at two known positions, and
direction, µ, intensity from a flat diffuse target (a part of that dock, not a dock).

The button runs :func:`~napari_skinps.calibration.workflow_leds.run_leds` (as ``skinps calibrate leds``) in the
dock's thread worker (:func:`leds_job`, Qt-free). Inputs are :class:`~._calibration_inputs.StackInput` s (a
stack layer with a mask layer, or a file); the sphere's centres are typed as ``x, y, z`` (mm, camera frame). The
LEDs are listed in a table (position, distance, µ, residuals) and kept in the dock's calibration for "Save".
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import FloatSpinBox, Label, LineEdit, PushButton, Table

from ..calibration.leds import PlaneTarget, SpherePose
from ..calibration.workflow_leds import LEDSettings, run_leds
from ..errors import UsageError
from ._calibration_inputs import StackInput
from ._calibration_jobs import gather
from ._worker import disconnect_quietly

__all__ = ["LEDSteps", "led_rows", "leds_job"]

LED_COLUMNS = ("x (mm)", "y (mm)", "z (mm)", "distance (mm)", "µ", "ray miss (mm)", "shading rms (%)")


def leds_job(spheres, plane, settings, calibration):
    """``run_leds`` on the gathered inputs: ``spheres`` [(spec, SpherePose)], ``plane`` (spec, PlaneTarget) or None."""
    return run_leds([(gather(spec), pose) for spec, pose in spheres],
                    [] if plane is None else [(gather(plane[0]), plane[1])], settings, calibration)


def led_rows(result) -> list[list[str]]:
    """Table rows of a :class:`~napari_skinps.calibration.leds.LEDCalibration`."""
    rows = []
    for k, led in enumerate(result.leds):
        p = np.asarray(led.position_mm)
        miss = "" if result.ray_miss_mm is None else f"{result.ray_miss_mm[k].max():.3f}"
        rms = "" if result.shading_rms is None else f"{100 * result.shading_rms[k]:.2f}"
        rows.append([f"{p[0]:+.2f}", f"{p[1]:+.2f}", f"{p[2]:+.2f}", f"{np.linalg.norm(p):.1f}", f"{led.mu:.2f}",
                     miss, rms])
    return rows


def _xyz(text: str, what: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in str(text).replace(",", " ").split())
    except ValueError:
        raise UsageError(f"{what}: type three numbers 'x, y, z' (mm), got {text!r}") from None
    return x, y, z


class LEDSteps:
    """Chrome sphere (2 positions) and plane widgets of a :class:`~.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        d = LEDSettings()
        self.spheres = [StackInput(dock, f"sphere position {i}") for i in (1, 2)]
        self.centres = [LineEdit(label=f"sphere position {i} centre (mm)", value="0, 0, 0",
                                 tooltip="x, y, z of the sphere's centre, camera frame, origin at the image centre "
                                         "on the working plane") for i in (1, 2)]
        self.radius = FloatSpinBox(label="sphere radius (mm)", value=6.35, min=0.1, max=100.0, step=0.01)
        self.plane = StackInput(dock, "flat target")
        self.plane_height = FloatSpinBox(label="flat target height (mm)", value=PlaneTarget.height_mm, min=-100.0,
                                         max=100.0, step=0.1)
        self.plane_normal = LineEdit(label="flat target normal", value="0, 0, 1")
        self.pixel_size = FloatSpinBox(label="pixel size (mm, 0: the inputs')", value=d.pixel_size_mm or 0.0,
                                       min=0.0, max=10.0, step=0.001)
        self.button = PushButton(text="6. LEDs from the spheres and / or the flat target")
        self.result = Label(value="")
        self.result.native.setWordWrap(True)
        self.table = Table(value={"data": [], "index": [], "columns": list(LED_COLUMNS)}, visible=False)
        self.buttons = (self.button,)
        self.widgets = [*self.spheres[0].widgets, self.centres[0], *self.spheres[1].widgets, self.centres[1],
                        self.radius, *self.plane.widgets, self.plane_height, self.plane_normal, self.pixel_size,
                        self.button, self.result, self.table]
        self.button.changed.connect(self.run)
        self._events = (dock.viewer.layers.events.inserted, dock.viewer.layers.events.removed)
        for ev in self._events:  # its own layer choices: the dock's refresh does not know this part
            ev.connect(self.reset_choices)
        dock.destroyed.connect(self._teardown)

    def _teardown(self, *_):
        for ev in self._events:
            disconnect_quietly(ev, self.reset_choices)

    def reset_choices(self, *_):
        for inp in (*self.spheres, self.plane):
            inp.reset_choices()

    def _given(self, inp: StackInput) -> bool:
        f = inp.file.value
        return inp.layer.value is not None or (f is not None and str(f) not in ("", "."))

    def run(self, *_):
        """The LED step on the inputs given (thread worker); typing errors are shown at once."""
        if self.dock.worker is not None:
            return
        try:
            spheres = [(inp.spec(), SpherePose(_xyz(c.value, c.label), self.radius.value))
                       for inp, c in zip(self.spheres, self.centres) if self._given(inp)]
            plane = None
            if self._given(self.plane):
                plane = (self.plane.spec(), PlaneTarget(self.plane_height.value,
                                                        _xyz(self.plane_normal.value, self.plane_normal.label)))
            if len(spheres) == 1 or not (spheres or plane):
                raise UsageError("LEDs: choose the chrome sphere at both positions and / or the flat target")
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        from napari.qt.threading import create_worker

        settings = LEDSettings(pixel_size_mm=self.pixel_size.value or None)
        self.dock._start(create_worker(leds_job, spheres, plane, settings, self.dock.calibration,
                                       _ignore_errors=True), self._on_done, "calibrating the LEDs…")
        self.button.enabled = False
        self.dock.worker.finished.connect(lambda: setattr(self.button, "enabled", True))

    def _on_done(self, res):
        self.dock.store(res, self.result, "LEDs calibrated: check the residuals")
        self.table.value = {"data": led_rows(res.result), "index": [f"LED {i}" for i in range(len(res.result.leds))],
                            "columns": list(LED_COLUMNS)}
        self.table.visible = True
        self.table.native.resizeColumnsToContents()
        self.table.native.setMinimumHeight(min(60 + 24 * len(res.result.leds), 320))
