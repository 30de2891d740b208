"""Spectral multiplexing: unmix a multiplexed acquisition and regroup it into the standard per-light one.

Public objects
--------------
is_multiplexed   True for an acquisition captured with ``skinps capture --multiplexed`` (not yet demultiplexed)
demultiplexed    (F frames, H, W, RGB) multiplexed → (K lights, H, W, C) per-light acquisition
MultiplexError   the acquisition cannot be demultiplexed (no crosstalk matrix, a light × colour missing)

A multiplexed frame f lights LED k red, LED k+1 green and LED k+2 blue at once
(``metadata.extra["multiplex"]["frames"]``, :mod:`napari_skinps.hardware.sequence_multiplexed`). The camera's
channel c sees every die through its filter: ``o_c = Σ_j X[c, j] s_j`` per pixel with the crosstalk matrix X
(camera channel × LED colour, diagonal 1; :func:`napari_skinps.calibration.exposure.crosstalk_matrix`).
Solving ``X s = o`` per pixel (:func:`napari_skinps.calibration.exposure.unmix`, one matrix product for the whole
stack) gives s_j, the image of the LED lit in colour j in that frame, in units of channel j's own response; the
regrouping puts it at (LED, channel j) of a (K, H, W, 3) acquisition. From there reconstruction runs per channel
as for a sequential capture (each channel holds all K light positions). The frame's single exposure and the
dies' drives (exposure ratios) make each channel's effective exposure the colour's own, recorded as
``exposure_times_s``.

The crosstalk matrix comes from the rig calibration the acquisition references (applied by
``calibration.file.ensure_calibrated`` before this, like for every capture), else from
``extra["multiplex"]["crosstalk"]`` (the simulated camera records its own), else from ``crosstalk=``.
Pixels saturated in any channel of a frame are saturated in every image unmixed from it (set to the saturation
level), so photometric stereo leaves them out.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..acquisition import Acquisition
from ..calibration.exposure import Crosstalk, unmix
from ..errors import SkinpsError

__all__ = ["MultiplexError", "demultiplexed", "is_multiplexed"]

_KEY = "multiplex"
_DONE = "demultiplexed"
_CALIBRATED = "calibration_applied"  # calibration.file's record of what it applied


class MultiplexError(SkinpsError, ValueError):
    """A multiplexed acquisition cannot be unmixed or regrouped; the message says what is missing."""


def is_multiplexed(acq: Acquisition) -> bool:
    """True when ``acq`` holds multiplexed frames not yet demultiplexed."""
    extra = acq.metadata.extra
    return isinstance(extra.get(_KEY), dict) and _DONE not in extra


def _crosstalk(acq: Acquisition, record: dict, crosstalk: Crosstalk | None) -> Crosstalk | None:
    """The crosstalk to undo, or None when the calibration applied has undone it already."""
    applied = acq.metadata.extra.get(_CALIBRATED) or {}
    if "crosstalk" in (applied.get("steps") or ()):
        return None
    if crosstalk is not None:
        return crosstalk
    if record.get("crosstalk"):
        return Crosstalk.from_dict(record["crosstalk"])
    raise MultiplexError("multiplexed acquisition without a crosstalk matrix: its calibration "
                         f"({acq.metadata.calibration or 'none referenced'}) has none and the capture recorded none; "
                         "calibrate the crosstalk (skinps calibrate) and attach it (skinps calibrate attach)")


def demultiplexed(acq: Acquisition, *, crosstalk: Crosstalk | None = None) -> Acquisition:
    """The standard per-light acquisition of a multiplexed one (``acq`` itself when it is not multiplexed).

    Parameters
    ----------
    acq : Acquisition
        (F, H, W, 3) frames with ``metadata.extra["multiplex"]``; channels red, green, blue.
    crosstalk : Crosstalk, optional
        Mixing matrix to undo instead of the recorded one (ignored when the referenced calibration's crosstalk
        has been applied already).

    Returns
    -------
    Acquisition
        (K, H, W, 3) float32 images, K = ``len(acq.light_dirs)``: image (k, c) is LED k under colour c; the
        lights, exposures, pixel size and ground truth of ``acq``; ``extra["demultiplexed"]`` records the
        crosstalk used.

    Raises
    ------
    MultiplexError
        No crosstalk matrix, channels other than red, green, blue, or a LED × colour the frames do not give once.
    """
    if not is_multiplexed(acq):
        return acq
    record = acq.metadata.extra[_KEY]
    frames = record.get("frames") or []
    if acq.channels != ("red", "green", "blue") or len(frames) != acq.n_lights:
        raise MultiplexError(f"multiplexed acquisition must have channels red, green, blue and one image per "
                             f"recorded frame; got channels {acq.channels}, {acq.n_lights} images, "
                             f"{len(frames)} frames")
    X = _crosstalk(acq, record, crosstalk)
    raw = acq.images
    signal = raw.astype(np.float32) if X is None else unmix(raw, X)
    np.maximum(signal, 0, out=signal)  # noise unmixed below zero: no negative light
    saturated = None
    if acq.saturation_level is not None:
        saturated = np.any(raw >= 0.98 * acq.saturation_level, axis=-1)  # (F, H, W): any channel of the frame
    k_lights = len(acq.light_dirs)
    out = np.zeros((k_lights, *raw.shape[1:3], 3), np.float32)
    seen = np.zeros((k_lights, 3), int)
    for f, dies in enumerate(frames):
        for led, colour, _drive in dies:
            if not (isinstance(led, int) and 0 <= led < k_lights) or colour not in acq.channels:
                raise MultiplexError(f"multiplexed frame {f} lists LED {led} {colour}; the acquisition has LEDs "
                                     f"0 … {k_lights - 1} and channels {acq.channels}")
            c = acq.channels.index(colour)
            out[led, ..., c] = signal[f, ..., c]
            if saturated is not None:
                out[led, ..., c][saturated[f]] = acq.saturation_level
            seen[led, c] += 1
    if np.any(seen != 1):
        bad = [f"LED {k} {acq.channels[c]} ×{seen[k, c]}" for k, c in zip(*np.nonzero(seen != 1))]
        raise MultiplexError(f"multiplexed frames must give every LED × colour once; got {', '.join(bad)}")
    done = {"crosstalk": None if X is None else X.to_dict(),
            "crosstalk_from": "calibration applied" if X is None else
            ("given" if crosstalk is not None else record.get("crosstalk_source", "capture record"))}
    meta = dataclasses.replace(acq.metadata, extra={**acq.metadata.extra, _DONE: done})
    return acq.replace(images=out, metadata=meta)
