"""The lights rows of the "Calibration" dock: directions from a chrome sphere, relative intensities from a matte
sphere (a part of that dock, not a dock).

Each button runs :func:`~napari_skinps.calibration.workflow_stacks.run_lights` (as ``skinps calibrate lights``)
in the dock's thread worker, through :mod:`._calibration_jobs`. Inputs are :class:`~._calibration_inputs.StackInput`
s (a stack layer with a mask layer, or a file).
"""

from __future__ import annotations

from magicgui.widgets import Label, PushButton

from ..calibration.workflow_stacks import LightsSettings
from ._calibration_inputs import StackInput
from ._calibration_jobs import chrome_job, matte_job

__all__ = ["LightSteps"]


class LightSteps:
    """Chrome- and matte-sphere widgets of a :class:`~.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        self.chrome = StackInput(dock, "chrome sphere")
        self.chrome_button = PushButton(text="5a. Light directions from the chrome sphere")
        self.matte = StackInput(dock, "matte sphere")
        self.matte_button = PushButton(text="5b. Light intensities from the matte sphere")
        self.result = Label(value="")
        self.result.native.setWordWrap(True)
        self.buttons = (self.chrome_button, self.matte_button)
        self.widgets = [*self.chrome.widgets, self.chrome_button, *self.matte.widgets, self.matte_button,
                        self.result]
        self.chrome_button.changed.connect(self.lights)
        self.matte_button.changed.connect(self.intensities)

    def reset_choices(self):
        self.chrome.reset_choices()
        self.matte.reset_choices()

    def lights(self, *_):
        """Light directions from the chrome sphere (thread worker); they replace older intensities."""
        self.chrome.run(chrome_job, LightsSettings(), self.dock.calibration,
                        on_returned=lambda res: self.dock.store(res, self.result, "light directions measured"),
                        message="finding the highlights on the chrome sphere…")

    def intensities(self, *_):
        """Relative light intensities from the matte sphere with the measured directions (thread worker)."""
        self.matte.run(matte_job, LightsSettings(), self.dock.calibration,
                       on_returned=lambda res: self.dock.store(res, self.result, "light intensities measured"),
                       message="fitting the light intensities on the matte sphere…")
