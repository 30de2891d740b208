"""The rig rows of the "Calibration" dock: crosstalk and flat field (a part of that dock, not a dock).

Crosstalk takes three RGB image layers (the white target under the red, green, blue LED alone); the flat field
takes a flat white target under every light, as an acquisition file or a layer opened by the plugin's reader
(:class:`~._calibration_inputs.StackInput`), and runs in the dock's thread worker. Results go into the dock's
:class:`~napari_skinps.calibration.file.Calibration`.
"""

from __future__ import annotations

import warnings

import numpy as np
from magicgui.widgets import ComboBox, Label, PushButton, SpinBox

from ._calibration_inputs import StackInput, gather

__all__ = ["RigSteps"]

RGB = ("red", "green", "blue")


def _flat_job(spec, degree):
    from ..calibration.flatfield import flat_field

    g = gather(spec)
    acq = g.acquisition
    if acq is None:
        raise ValueError(f"{g.name}: the flat field needs an acquisition (a file, or a layer the napari-skinps "
                         "reader opened) so that its channels are known")
    return g, flat_field(acq.images, mask=g.mask, degree=degree), acq.channels


class RigSteps:
    """Crosstalk and flat-field widgets of a :class:`~._widgets.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        self.white_layers = [ComboBox(label=f"white target, {c} LED", choices=dock._image_choices, nullable=True)
                             for c in RGB]
        self.crosstalk_button = PushButton(text="4. Crosstalk from the three layers")
        self.crosstalk_result = Label(value="")
        self.white = StackInput(dock, "flat white target")
        self.degree = SpinBox(label="flat-field degree", value=4, min=0, max=8)
        self.flat_button = PushButton(text="6. Flat field")
        self.result = Label(value="")
        for label in (self.result, self.crosstalk_result):
            label.native.setWordWrap(True)
        self.buttons = (self.flat_button,)
        self.crosstalk_widgets = [*self.white_layers, self.crosstalk_button, self.crosstalk_result]
        self.flat_widgets = [*self.white.widgets, self.degree, self.flat_button, self.result]
        self.crosstalk_button.changed.connect(self.crosstalk)
        self.flat_button.changed.connect(self.flat)

    def reset_choices(self):
        for box in self.white_layers:
            box.reset_choices()
        self.white.reset_choices()

    def crosstalk(self, *_):
        """Mixing matrix from the three white-target layers; an ill-conditioned matrix is reported."""
        from ..calibration.exposure import crosstalk_matrix

        layers = [box.value for box in self.white_layers]
        if any(layer is None for layer in layers):
            self.dock._show_error("choose the white-target layer for each LED colour")
            return
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                xt = crosstalk_matrix(np.stack([np.asarray(layer.data)[..., :3] for layer in layers]))
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        self.dock.calibration = self.dock.calibration.updated(
            "crosstalk", {"from": [layer.name for layer in layers]}, crosstalk=xt)
        note = f" — {caught[0].message}" if caught else ""
        self.crosstalk_result.value = f"crosstalk: condition number {xt.condition:.2f}{note}"
        self.dock.error.value = ""

    def flat(self, *_):
        """Flat field from the white-target acquisition (thread worker)."""
        degree = self.degree.value
        self.white.run(_flat_job, degree, on_returned=lambda res: self._on_flat(res, degree),
                       message="fitting the flat field…")

    def _on_flat(self, result, degree):
        g, ff, channels = result
        cal = self.dock.calibration
        if cal.channels is not None and tuple(cal.channels) != tuple(channels):
            self.dock._show_error(f"flat-field channels {tuple(channels)} differ from the calibration's "
                                  f"{tuple(cal.channels)} (light intensities); flat field not stored")
            return
        self.dock.calibration = cal.updated(
            "flat_field", {"from": g.name, "method": "polynomial", "degree": degree}, flat_field=ff,
            channels=tuple(channels))
        self.result.value = (f"flat field {tuple(ff.gain.shape)}: gain {ff.gain.min():.3f}–{ff.gain.max():.3f}, "
                             f"residual {100 * ff.residual.mean():.2f} %")
        self.dock.status.value = "flat field fitted"
