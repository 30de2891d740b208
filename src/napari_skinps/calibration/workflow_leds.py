"""The near-LED calibration step, for ``skinps calibrate leds`` and the Calibration dock alike.

Public objects
--------------
LEDSettings  highlight detection, the plane fit's options, the pixel size and the start without spheres.
run_leds     chrome sphere at ≥ 2 known positions → LED positions; flat diffuse target(s) → position, principal
             direction, µ and RGB intensity; the calibration's ``leds`` replaced (a
             :class:`~napari_skinps.calibration.workflow.StepResult` whose ``result`` is a
             :class:`~.leds.LEDCalibration`).

The methods are :mod:`~napari_skinps.calibration.leds`'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError
from .file import Calibration
from .leds import LEDCalibration, PlaneTarget, SpherePose, fit_leds_to_plane, leds_from_spheres
from .workflow import StepResult, updated_calibration

__all__ = ["LEDSettings", "run_leds"]


@dataclass(frozen=True)
class LEDSettings:
    """LED step.

    ``pixel_size_mm`` None: the inputs' acquisitions', else the calibration's scale step. ``rel_threshold``,
    ``min_contrast``: highlight detection (:func:`~.lights.find_highlight`). ``fit_position``: the plane fit
    refines the sphere's positions (else keeps them). Without spheres the plane fit starts from the light
    directions (the plane's acquisition's, else the calibration's) at ``initial_distance_mm``, trying ½, 1 and 2×
    that distance; every start has µ = ``initial_mu``. ``max_shading_rms``: a plane fit leaving more (relative
    to the mean) is refused, not stored: the input is not a flat diffuse target under these LEDs (a wrong file,
    height, normal or pixel size).
    """

    pixel_size_mm: float | None = None
    rel_threshold: float = 0.5
    min_contrast: float = 2.0
    fit_position: bool = True
    initial_distance_mm: float = 60.0
    initial_mu: float = 1.0
    max_shading_rms: float = 0.10


def _pixel_size(settings: LEDSettings, cal: Calibration, src) -> float:
    """The settings', else ``src``'s acquisition's, else the calibration's pixel size (mm)."""
    px = settings.pixel_size_mm or (src.acquisition.pixel_size_mm if src.acquisition is not None else None)
    px = px or cal.pixel_size_mm
    if not px or not px > 0:
        raise CalibrationError(f"LEDs: {src.name} has no pixel size (mm); give it (--pixel-size-mm), use "
                               "acquisitions that have one, or calibrate the scale first")
    return float(px)


def _plane_stack(src):
    """(K, H, W, C) images and channel names of a plane input (every channel of its acquisition, else grey)."""
    acq = src.acquisition
    if acq is None:
        return src.stack[..., None], ("grey",)
    return np.stack([acq.normalised_stack(c) for c in acq.channels], axis=-1), tuple(acq.channels)


def _initial_from_directions(src, cal: Calibration, s: LEDSettings):
    from ..reconstruction.near_light import LED

    dirs = src.acquisition.light_dirs if src.acquisition is not None else cal.light_dirs
    if dirs is None:
        raise CalibrationError("LEDs from a plane alone need a start: the chrome sphere at ≥ 2 positions, or light "
                               "directions (the plane's acquisition's, or a lights step in the calibration)")
    return [[LED(tuple(f * s.initial_distance_mm * np.asarray(d)), None, s.initial_mu) for d in dirs]
            for f in (0.5, 1.0, 2.0)]


def run_leds(spheres=(), planes=(), settings: LEDSettings = LEDSettings(),
             calibration: Calibration | None = None) -> StepResult:
    """Near-LED calibration: positions from chrome spheres and / or the full model from flat diffuse targets.

    Parameters
    ----------
    spheres : sequence of (StackSource, SpherePose)
        The chrome sphere at two or more known positions (each stack with its mask), one image per LED.
    planes : sequence of (StackSource, PlaneTarget)
        A flat diffuse target (optionally tilted; several positions: one joint fit), one image per LED.
    settings : LEDSettings
    calibration : Calibration, optional
        Updated (its ``leds`` replaced); its pixel size and light directions serve when the inputs lack them.

    Raises
    ------
    CalibrationError
        Neither input, one sphere position only, inputs without mask or pixel size, the library's errors.
    """
    cal, s = calibration or Calibration(), settings
    spheres, planes = list(spheres), list(planes)
    if not spheres and not planes:
        raise CalibrationError("LEDs: give the chrome sphere at 2 or more known positions and / or a flat diffuse "
                               "target")
    for i, (_, pose) in enumerate(spheres):
        if not isinstance(pose, SpherePose):
            raise CalibrationError(f"sphere {i + 1}: its pose must be a SpherePose (centre mm, radius mm)")
    result, lines, source = None, [], {}
    if spheres:
        try:
            result = leds_from_spheres([src.stack for src, _ in spheres],
                                       [src.needs_mask("chrome sphere") for src, _ in spheres],
                                       [pose for _, pose in spheres],
                                       [_pixel_size(s, cal, src) for src, _ in spheres],
                                       rel_threshold=s.rel_threshold, min_contrast=s.min_contrast)
        except CalibrationError as exc:  # the library counts positions; the user knows the files
            msg = str(exc)
            for i, (src, _) in enumerate(spheres, 1):
                msg = msg.replace(f"sphere position {i}:", f"sphere position {i} ({src.name}):", 1)
            raise CalibrationError(msg) from None
        source.update(spheres=[{"from": src.name, "centre_mm": list(p.centre_mm), "radius_mm": p.radius_mm,
                                "pixel_size_mm": _pixel_size(s, cal, src)}
                               for src, p in spheres], ray_miss_mm_max=round(float(result.ray_miss_mm.max()), 4))
        lines.append(f"chrome sphere at {len(spheres)} positions: ray miss distance ≤ "
                     f"{result.ray_miss_mm.max():.3f} mm (mean {result.ray_miss_mm.mean():.3f} mm)")
    if planes:
        from ..reconstruction.near_light import LED

        stacks = [_plane_stack(src) for src, _ in planes]
        if len({ch for _, ch in stacks}) != 1:
            raise CalibrationError("LEDs: the plane stacks have different channels; use one rig's acquisitions")
        targets = [t if isinstance(t, PlaneTarget) else PlaneTarget() for _, t in planes]
        starts = ([[LED(led.position_mm, None, s.initial_mu) for led in result.leds]] if result is not None
                  else _initial_from_directions(planes[0][0], cal, s))
        pss = [_pixel_size(s, cal, src) for src, _ in planes]
        fits = [fit_leds_to_plane([st for st, _ in stacks], pss, start, plane=targets,
                                  mask=[src.mask for src, _ in planes], channels=stacks[0][1],
                                  fit_position=s.fit_position or result is None) for start in starts]
        rms = np.array([f.shading_rms for f in fits])  # (starts, K): per LED the start that fits best
        best = rms.argmin(axis=0)
        leds = tuple(fits[b].leds[k] for k, b in enumerate(best))
        plane_rms = rms[best, np.arange(len(best))]
        if plane_rms.max() > s.max_shading_rms:
            k = int(plane_rms.argmax())
            raise CalibrationError(f"LEDs: {', '.join(src.name for src, _ in planes)} does not fit a flat diffuse "
                                   f"target under near LEDs (LED {k}: shading rms {100 * plane_rms[k]:.1f} % of the "
                                   f"mean, more than {100 * s.max_shading_rms:g} %); check it is the flat target, "
                                   "its height, normal and pixel size; nothing stored")
        result = LEDCalibration(leds, None if result is None else result.ray_miss_mm, plane_rms,
                                None if result is None else result.highlights_rc,
                                "sphere+plane" if result is not None else "plane")
        source.update(planes=[{"from": src.name, "height_mm": t.height_mm, "normal": list(t.normal),
                               "pixel_size_mm": p} for (src, _), t, p in zip(planes, targets, pss)],
                      shading_rms_max=round(float(plane_rms.max()), 6))
        lines.append(f"plane fit ({len(planes)} target position(s)): shading rms ≤ {100 * plane_rms.max():.2f} % "
                     f"of the mean")
    lines.append(result.summary())
    return StepResult("leds", updated_calibration(cal, "leds", source, leds=result.leds), result, "\n".join(lines))
