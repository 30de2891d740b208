"""The rig rows of the "Calibration" dock: crosstalk and flat field (a part of that dock, not a dock).

Crosstalk takes three RGB image layers (the white target under the red, green, blue LED alone); the flat field
takes a flat white target under every light, as an acquisition file or a layer opened by the plugin's reader
(:class:`~._calibration_inputs.StackInput`), and runs in the dock's thread worker. Both are
:mod:`napari_skinps.calibration.workflow` steps (as ``skinps calibrate crosstalk`` / ``flatfield``); results go
into the dock's :class:`~napari_skinps.calibration.file.Calibration`.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, FloatSpinBox, Label, PushButton, SpinBox

from ..calibration.exposure import DEFAULT_CHANNELS
from ..calibration.flatfield import FLATFIELD_METHODS
from ..calibration.workflow import run_crosstalk
from ..calibration.workflow_stacks import FlatFieldSettings
from ._calibration_inputs import StackInput
from ._calibration_jobs import flat_job

__all__ = ["RigSteps"]


class RigSteps:
    """Crosstalk and flat-field widgets of a :class:`~.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        d = FlatFieldSettings()
        self.white_layers = [ComboBox(label=f"white target, {c} LED", choices=dock._image_choices, nullable=True)
                             for c in DEFAULT_CHANNELS]
        self.crosstalk_button = PushButton(text="4. Crosstalk from the three layers")
        self.crosstalk_result = Label(value="")
        self.white = StackInput(dock, "flat white target")
        self.method = ComboBox(label="flat-field method", choices=sorted(FLATFIELD_METHODS), value=d.method)
        self.degree = SpinBox(label="polynomial degree", value=d.degree, min=0, max=8)
        self.sigma_mm = FloatSpinBox(label="gaussian σ (mm)", value=d.sigma_mm or 0.0, min=0.0, max=1e3, step=0.5,
                                     tooltip="needs a pixel size (the white target's, or the scale step's)")
        self.flat_button = PushButton(text="6. Flat field")
        self.result = Label(value="")
        for label in (self.result, self.crosstalk_result):
            label.native.setWordWrap(True)
        self.buttons = (self.crosstalk_button, self.flat_button)
        self.crosstalk_widgets = [*self.white_layers, self.crosstalk_button, self.crosstalk_result]
        self.flat_widgets = [*self.white.widgets, self.method, self.degree, self.sigma_mm, self.flat_button,
                             self.result]
        self.crosstalk_button.changed.connect(self.crosstalk)
        self.flat_button.changed.connect(self.flat)

    def reset_choices(self):
        for box in self.white_layers:
            box.reset_choices()
        self.white.reset_choices()

    def crosstalk(self, *_):
        """Mixing matrix from the three white-target layers; an ill-conditioned matrix is reported."""
        layers = [box.value for box in self.white_layers]
        if any(layer is None for layer in layers):
            self.dock._show_error("choose the white-target layer for each LED colour")
            return
        try:
            res = run_crosstalk([np.asarray(layer.data) for layer in layers], calibration=self.dock.calibration,
                                names=[layer.name for layer in layers])
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        self.dock.store(res, self.crosstalk_result, "crosstalk measured")

    def settings(self) -> FlatFieldSettings:
        return FlatFieldSettings(method=self.method.value, degree=self.degree.value,
                                 sigma_mm=self.sigma_mm.value or None)

    def flat(self, *_):
        """Flat field from the white-target acquisition (thread worker)."""
        self.white.run(flat_job, self.settings(), self.dock.calibration,
                       on_returned=lambda res: self.dock.store(res, self.result, "flat field fitted"),
                       message="fitting the flat field…")
