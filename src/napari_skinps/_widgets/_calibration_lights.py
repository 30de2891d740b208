"""The lights rows of the "Calibration" dock: directions from a chrome sphere, relative intensities from a matte
sphere (a part of that dock, not a dock).

Thin views over :func:`~napari_skinps.calibration.lights.lights_from_chrome_sphere` and
:func:`~napari_skinps.calibration.lights.light_intensities_from_matte_sphere`; both run in the dock's thread
worker. Inputs are :class:`~._calibration_inputs.StackInput` s (a stack layer with a mask layer, or a file).
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import Label, PushButton

from ._calibration_inputs import StackInput, gather

__all__ = ["LightSteps"]

DEFAULT_CHANNELS = ("red", "green", "blue")


def _chrome_job(spec):
    from ..calibration.lights import lights_from_chrome_sphere

    g = gather(spec)
    if g.mask is None:
        raise ValueError(f"{g.name}: choose a mask (Labels layer) of the chrome sphere; the input has none")
    return g, lights_from_chrome_sphere(g.stack, g.mask)


def _matte_job(spec, light_dirs, channels):
    """Intensities (K, C): per stored channel of an acquisition (as ``skinps calibrate lights --matte``), else the
    one stack's intensities for every channel in ``channels``."""
    from ..calibration.lights import light_intensities_from_matte_sphere

    g = gather(spec)
    if g.mask is None:
        raise ValueError(f"{g.name}: choose a mask (Labels layer) of the matte sphere; the input has none")
    if light_dirs is None:
        if g.acquisition is None:
            raise ValueError("matte sphere: measure the light directions first (chrome sphere), or use an "
                             "acquisition that carries them")
        light_dirs = g.acquisition.light_dirs
    acq = g.acquisition
    if acq is not None:
        cols = [light_intensities_from_matte_sphere(acq.normalised_stack(c), light_dirs, g.mask,
                                                    saturated=acq.saturated(c)).intensities for c in acq.channels]
        return g, np.stack(cols, axis=1), tuple(acq.channels)
    one = light_intensities_from_matte_sphere(g.stack, light_dirs, g.mask).intensities
    return g, np.repeat(one[:, None], len(channels), axis=1), tuple(channels)


class LightSteps:
    """Chrome- and matte-sphere widgets of a :class:`~._widgets.calibration.CalibrationWidget`."""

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
        """Light directions from the chrome sphere (thread worker)."""
        self.chrome.run(_chrome_job, on_returned=self._on_lights,
                        message="finding the highlights on the chrome sphere…")

    def _on_lights(self, result):
        g, lc = result
        cal = self.dock.calibration
        keep = cal.light_intensities is not None and len(cal.light_intensities) == len(lc.light_dirs)
        self.dock.calibration = cal.updated(
            "lights", {**cal.sources.get("lights", {}), "from": g.name, "radius_px": round(lc.radius_px, 2)},
            light_dirs=lc.light_dirs, light_intensities=cal.light_intensities if keep else None)
        slant = np.degrees(np.arccos(np.clip(lc.light_dirs[:, 2], -1, 1)))
        self.result.value = (f"lights: {len(lc.light_dirs)} directions, slant {slant.min():.1f}–{slant.max():.1f}° "
                             f"(sphere radius {lc.radius_px:.1f} px, circle-fit rms {lc.sphere.rms_px:.2f} px)")
        self.dock.status.value = "light directions measured"

    def intensities(self, *_):
        """Relative light intensities from the matte sphere with the measured directions (thread worker)."""
        cal = self.dock.calibration
        self.matte.run(_matte_job, cal.light_dirs, cal.channels or DEFAULT_CHANNELS, on_returned=self._on_intensities,
                       message="fitting the light intensities on the matte sphere…")

    def _on_intensities(self, result):
        g, li, channels = result
        cal = self.dock.calibration
        if cal.channels is not None and tuple(cal.channels) != channels:
            self.dock._show_error(f"matte sphere channels {channels} differ from the calibration's "
                                  f"{tuple(cal.channels)} (flat field); intensities not stored")
            return
        dirs = cal.light_dirs
        if dirs is None:
            dirs = g.acquisition.light_dirs  # _matte_job used them
        source = {**cal.sources.get("lights", {}), "matte": g.name}
        source.setdefault("from", f"{g.name} (its own light directions)")
        self.dock.calibration = cal.updated("lights", source, light_dirs=dirs, light_intensities=li,
                                            channels=channels)
        mean = li.mean(axis=1)
        self.result.value = (f"intensities ({', '.join(channels)} averaged): "
                             + " ".join(f"{v:.3f}" for v in mean) + f"; range {mean.min():.3f}–{mean.max():.3f}")
        self.dock.status.value = "light intensities measured"
