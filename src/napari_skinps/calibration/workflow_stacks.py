"""The calibration steps on light stacks (spheres, white target), for ``skinps calibrate`` and the dock alike.

Public objects
--------------
StackSource                         a (K, H, W) light stack with its mask and acquisition, from a file or an array.
LightsSettings, run_lights          chrome sphere → directions; matte sphere → relative intensities per channel.
FlatFieldSettings, run_flat_field   flat white target under every light → gain maps.

Both return a :class:`~napari_skinps.calibration.workflow.StepResult`, like the image steps of
:mod:`~napari_skinps.calibration.workflow`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..acquisition import Acquisition
from .errors import CalibrationError
from .exposure import DEFAULT_CHANNELS
from .file import Calibration
from .workflow import StepResult, updated_calibration

__all__ = ["FlatFieldSettings", "LightsSettings", "StackSource", "run_flat_field", "run_lights"]


@dataclass(frozen=True, eq=False)
class StackSource:
    """Images of one target under every light.

    Parameters
    ----------
    name : str
        Layer name or file path (recorded in the calibration's sources).
    stack : (K, H, W) float64 ndarray
        Linear images of one channel (an acquisition's: divided by its light intensities and exposure).
    mask : (H, W) bool ndarray or None
        The target's pixels.
    acquisition : Acquisition or None
        When the images come from one: its per-channel stacks, saturation, lights and pixel size.
    """

    name: str
    stack: np.ndarray
    mask: np.ndarray | None = None
    acquisition: Acquisition | None = None

    @classmethod
    def from_acquisition(cls, acquisition: Acquisition, name: str, *, channel: str | None = None,
                         mask=None) -> "StackSource":
        """``channel`` of an acquisition (default: grey when it can be derived, else the first channel); ``mask``
        (default: the acquisition's) > 0."""
        if channel is None:
            channel = "grey" if "grey" in acquisition.available_channels else acquisition.channels[0]
        mask = acquisition.mask if mask is None else mask
        return cls(str(name), acquisition.normalised_stack(channel), None if mask is None else np.asarray(mask) > 0,
                   acquisition)

    @classmethod
    def from_array(cls, data, name: str, *, mask=None) -> "StackSource":
        """A (K, H, W) stack, or (K, H, W, 3) RGB taken as grey (the channel mean, as an acquisition's "grey")."""
        stack = np.asarray(data, dtype=np.float64)
        if stack.ndim == 4 and stack.shape[-1] in (3, 4):
            stack = stack[..., :3].mean(axis=-1)
        if stack.ndim != 3:
            raise CalibrationError(f"layer {name!r}: need an image stack (K lights, H, W), got shape {stack.shape}")
        return cls(str(name), stack, None if mask is None else np.asarray(mask) > 0)

    def needs_mask(self, what: str) -> np.ndarray:
        if self.mask is None:
            raise CalibrationError(f"{self.name}: no mask of the {what}; choose a mask (Labels layer) of the {what}, "
                                   "or an acquisition that has one")
        return self.mask


def _same_channels(calibration: Calibration, channels: tuple, what: str) -> None:
    if calibration.channels is not None and tuple(calibration.channels) != tuple(channels):
        raise CalibrationError(f"{what} channels {tuple(channels)} differ from the calibration's "
                               f"{tuple(calibration.channels)}; use inputs with the same channels")


# ---------------------------------------------------------------------------------------------- lights
@dataclass(frozen=True)
class LightsSettings:
    """Lights step: highlight detection on the chrome sphere (:func:`~.lights.find_highlight`) and the usable
    matte-sphere pixels (:func:`~.intensities.light_intensities_from_matte_sphere`)."""

    rel_threshold: float = 0.5
    min_contrast: float = 2.0
    max_radius: float = 0.95
    min_cos: float = 0.2


def _matte_intensities(matte: StackSource, light_dirs, channels, s: LightsSettings):
    """(K, C) intensities: per stored channel of an acquisition, else the stack's for every one of ``channels``."""
    from .intensities import light_intensities_from_matte_sphere

    mask, acq = matte.needs_mask("matte sphere"), matte.acquisition
    fit = lambda stack, sat=None: light_intensities_from_matte_sphere(  # noqa: E731
        stack, light_dirs, mask, saturated=sat, max_radius=s.max_radius, min_cos=s.min_cos).intensities
    if acq is not None:
        return np.stack([fit(acq.normalised_stack(c), acq.saturated(c)) for c in acq.channels], axis=1), \
            tuple(acq.channels)
    return np.repeat(fit(matte.stack)[:, None], len(channels), axis=1), tuple(channels)


def run_lights(chrome: StackSource | None = None, matte: StackSource | None = None,
               settings: LightsSettings = LightsSettings(), calibration: Calibration | None = None) -> StepResult:
    """Light directions from a chrome sphere and / or relative intensities from a matte sphere.

    New directions replace the intensities (they were fitted with the old ones) unless ``matte`` is given too.
    The matte sphere uses the new directions, else the calibration's, else its acquisition's own.
    ``result`` is ``(LightCalibration or None, (K, C) intensities or None)``.

    Raises
    ------
    CalibrationError
        Neither input, an input without a mask, no directions for the matte sphere, channels that differ from
        the calibration's (its flat field), and the library's errors.
    """
    from .lights import lights_from_chrome_sphere

    cal = calibration or Calibration()
    s = settings
    if chrome is None and matte is None:
        raise CalibrationError("lights: give the chrome sphere (directions) and / or the matte sphere (intensities)")
    lc, li, lines = None, None, []
    source = dict(cal.sources.get("lights", {}))
    parts = {}
    dirs = cal.light_dirs
    if chrome is not None:
        lc = lights_from_chrome_sphere(chrome.stack, chrome.needs_mask("chrome sphere"),
                                       rel_threshold=s.rel_threshold, min_contrast=s.min_contrast)
        dirs = lc.light_dirs
        source = {"from": chrome.name, "radius_px": round(lc.radius_px, 2)}
        parts.update(light_dirs=dirs, light_intensities=None)
        slant = np.degrees(np.arccos(np.clip(dirs[:, 2], -1, 1)))
        lines.append(f"lights: {len(dirs)} directions, slant {slant.min():.1f}–{slant.max():.1f}° (sphere radius "
                     f"{lc.radius_px:.1f} px, circle-fit rms {lc.sphere.rms_px:.2f} px)")
    if matte is not None:
        if dirs is None:
            if matte.acquisition is None:
                raise CalibrationError("matte sphere: measure the light directions first (chrome sphere), or use "
                                       "an acquisition that carries them")
            dirs = matte.acquisition.light_dirs
            source.setdefault("from", f"{matte.name} (its own light directions)")
        li, channels = _matte_intensities(matte, dirs, cal.channels or DEFAULT_CHANNELS, s)
        _same_channels(cal, channels, "matte sphere")
        parts.update(light_dirs=dirs, light_intensities=li, channels=channels)
        source["matte"] = matte.name
        mean = li.mean(axis=1)
        lines.append(f"intensities ({', '.join(channels)} averaged): " + " ".join(f"{v:.3f}" for v in mean)
                     + f"; range {mean.min():.3f}–{mean.max():.3f}")
    return StepResult("lights", updated_calibration(cal, "lights", source, **parts), (lc, li), "\n".join(lines))


# ---------------------------------------------------------------------------------------------- flat field
@dataclass(frozen=True)
class FlatFieldSettings:
    """Flat-field step: ``method`` a :data:`~.flatfield.FLATFIELD_METHODS` name; ``degree`` of the polynomial;
    ``sigma_mm`` of the gaussian (needs a pixel size: the acquisition's or the calibration's scale step)."""

    method: str = "polynomial"
    degree: int = 4
    sigma_mm: float | None = None


def run_flat_field(white: StackSource, settings: FlatFieldSettings = FlatFieldSettings(),
                   calibration: Calibration | None = None) -> StepResult:
    """Gain maps (K, H, W, C) from a flat white target under every light; ``result`` a ``FlatField``.

    Raises
    ------
    CalibrationError
        No acquisition behind ``white`` (its channels must be known), gaussian without ``sigma_mm`` or a pixel
        size, channels that differ from the calibration's (its light intensities), the library's errors.
    """
    from .flatfield import flat_field

    cal, s, acq = calibration or Calibration(), settings, white.acquisition
    if acq is None:
        raise CalibrationError(f"{white.name}: the flat field needs an acquisition (a file, or a layer the "
                               "napari-skinps reader opened) so that its channels are known")
    if s.method == "gaussian":
        px = acq.pixel_size_mm or cal.pixel_size_mm
        if not s.sigma_mm or not px:
            raise CalibrationError(f"flat field 'gaussian' needs sigma_mm (got {s.sigma_mm}) and a pixel size (of "
                                   f"{white.name} or the calibration's scale step; got {px})")
        options = {"sigma_mm": s.sigma_mm, "pixel_size_mm": px}
    else:
        options = {"degree": s.degree}
    _same_channels(cal, acq.channels, "flat-field")
    ff = flat_field(acq.images, mask=white.mask, method=s.method, **options)
    summary = (f"flat field {tuple(ff.gain.shape)}: gain {ff.gain.min():.3f}–{ff.gain.max():.3f}, residual "
               f"{100 * ff.residual.mean():.2f} %")
    source = {"from": white.name, "method": s.method, **options}
    return StepResult("flat_field", updated_calibration(cal, "flat_field", source, flat_field=ff,
                                                        channels=tuple(acq.channels)), ff, summary)
