"""Exposure balance on the neutral patches and channel crosstalk (thesis §4.5.2).

Public objects
--------------
ExposureBalance        per-channel factors and the exposure times that make R, G, B record equal intensities.
balance_exposures      :class:`ExposureBalance` from the neutral row of a chart (or any neutral patches).
Crosstalk              3 × 3 mixing matrix camera channel × LED colour, with its condition number.
crosstalk_matrix       :class:`Crosstalk` from images of a white target lit by each LED colour alone.
unmix                  undo the crosstalk in images (..., C): per pixel, solve X s = o.
CrosstalkWarning       warning for an ill-conditioned mixing matrix (unmixing amplifies noise).
MAX_CROSSTALK_CONDITION   condition number above which :func:`crosstalk_matrix` warns.

Exposure balance
----------------
The neutral patches reflect red, green and blue light equally (thesis §4.5.2), so after balancing, each
channel must record the same value on them. With measured neutral values ``m_pc`` (patch p, channel c), the
balance factor of channel c is the least-squares scale onto the reference channel r,
``f_c = Σ_p m_pr m_pc / Σ_p m_pc²``. The thesis found varying the exposure (integration) time better than
the gain (gain amplifies quantisation noise, longer exposure only adds shot noise), so the output is new
exposure times ``t_c' = f_c t_c``; the reference channel defaults to the channel with the strongest response,
so every other channel's exposure grows and no gain is needed.

Crosstalk
---------
With the white target lit by LED colour j alone, camera channel c records ``X_cj`` (the mixing matrix,
normalised so each LED's own channel is 1: ``X_jj = 1``). An acquisition under all colours records
``o = X s`` per pixel; unmixing solves for s. Noise in s grows with the condition number of X
(:data:`MAX_CROSSTALK_CONDITION`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError

__all__ = [
    "MAX_CROSSTALK_CONDITION",
    "Crosstalk",
    "CrosstalkWarning",
    "ExposureBalance",
    "balance_exposures",
    "crosstalk_matrix",
    "unmix",
]

#: Above this 2-norm condition number the unmixed images amplify noise by up to that factor: a warning.
MAX_CROSSTALK_CONDITION = 10.0
#: Beyond this the mixing matrix is treated as singular: an error.
SINGULAR_CONDITION = 1e6
DEFAULT_CHANNELS = ("red", "green", "blue")


class CrosstalkWarning(UserWarning):
    """The crosstalk matrix is ill-conditioned: unmixing will amplify noise."""


# ---------------------------------------------------------------------------------------------- exposure
@dataclass(frozen=True)
class ExposureBalance:
    """Per-channel balance from neutral patches.

    Parameters
    ----------
    channels : tuple of str
    factors : (C,) float64 ndarray
        Multiply channel c's exposure time (or gain) by ``factors[c]``; the reference channel has 1.
    exposure_times_s : dict
        New exposure time per channel, seconds (``factors`` × the exposure the neutral values were taken with).
    reference_channel : str
    residual : float
        Relative RMS of the balanced neutral values around their per-patch mean (0: perfectly neutral).
    predicted_peak : float or None
        Largest balanced neutral value as a fraction of the saturation level (> 1: it would saturate).
    """

    channels: tuple
    factors: np.ndarray
    exposure_times_s: dict
    reference_channel: str
    residual: float
    predicted_peak: float | None = None

    def to_dict(self) -> dict:
        return {"channels": list(self.channels), "factors": self.factors.tolist(),
                "exposure_times_s": dict(self.exposure_times_s), "reference_channel": self.reference_channel,
                "residual": self.residual, "predicted_peak": self.predicted_peak}

    @classmethod
    def from_dict(cls, d: dict) -> "ExposureBalance":
        return cls(tuple(d["channels"]), np.asarray(d["factors"], dtype=np.float64), dict(d["exposure_times_s"]),
                   d["reference_channel"], float(d["residual"]), d.get("predicted_peak"))


def balance_exposures(neutral, *, exposure_times_s=None, channels=DEFAULT_CHANNELS, reference_channel=None,
                      saturation_level: float | None = None, saturated=None) -> ExposureBalance:
    """Exposure factors that make every channel record equal values on neutral patches.

    Parameters
    ----------
    neutral : (P, C) array_like
        Linear values of P ≥ 1 neutral patches (e.g. ``PatchStatistics.values[NEUTRAL_PATCHES]``), each
        channel recorded under its own LED colour with exposure ``exposure_times_s``.
    exposure_times_s : dict or (C,) array_like, optional
        Exposure per channel the values were taken with, seconds; default 1 s each (the output is then the
        relative factors).
    channels : sequence of str
        Channel names of the C columns.
    reference_channel : str, optional
        Channel kept at its exposure; default the one with the strongest response (others get longer).
    saturation_level : float, optional
        Raw saturation value, to predict whether the balanced exposures would saturate.
    saturated : (P,) bool array_like, optional
        Patches left out (saturated).

    Returns
    -------
    ExposureBalance

    Raises
    ------
    CalibrationError
        Wrong shapes, non-positive values, no usable patch, unknown reference channel.
    """
    m = np.asarray(neutral, dtype=np.float64)
    channels = tuple(channels)
    if m.ndim != 2 or m.shape[1] != len(channels) or m.shape[0] < 1:
        raise CalibrationError(f"neutral must be (P patches, {len(channels)} channels {channels}), got shape "
                               f"{m.shape}")
    keep = np.ones(len(m), bool) if saturated is None else ~np.asarray(saturated, dtype=bool)
    if keep.shape != (len(m),):
        raise CalibrationError(f"saturated must be ({len(m)},) bool, got shape {keep.shape}")
    m = m[keep]
    if len(m) == 0:
        raise CalibrationError("every neutral patch is saturated; lower the exposures and capture the chart again")
    if not np.all(np.isfinite(m)) or np.any(m <= 0):
        raise CalibrationError(f"neutral values must be finite and > 0 (black level subtracted), got {m.tolist()}")
    if exposure_times_s is None:
        t = np.ones(len(channels))
    elif isinstance(exposure_times_s, dict):
        missing = [c for c in channels if c not in exposure_times_s]
        if missing:
            raise CalibrationError(f"exposure_times_s lacks channels {missing}")
        t = np.array([float(exposure_times_s[c]) for c in channels])
    else:
        t = np.asarray(exposure_times_s, dtype=np.float64).ravel()
    if t.shape != (len(channels),) or np.any(~np.isfinite(t)) or np.any(t <= 0):
        raise CalibrationError(f"exposure_times_s must give {len(channels)} finite positive times, got {t.tolist()}")
    if reference_channel is None:
        ref = int(np.argmax(m.mean(axis=0)))
    elif reference_channel in channels:
        ref = channels.index(reference_channel)
    else:
        raise CalibrationError(f"reference_channel {reference_channel!r} is not one of {channels}")
    f = (m * m[:, ref:ref + 1]).sum(axis=0) / (m * m).sum(axis=0)  # LS scale of each channel onto the reference
    balanced = m * f
    per_patch = balanced.mean(axis=1, keepdims=True)
    residual = float(np.sqrt(np.mean((balanced / per_patch - 1) ** 2)))
    peak = None if saturation_level is None else float(balanced.max() / saturation_level)
    return ExposureBalance(channels, f, {c: float(ti * fi) for c, ti, fi in zip(channels, t, f)},
                           channels[ref], residual, peak)


# ---------------------------------------------------------------------------------------------- crosstalk
@dataclass(frozen=True)
class Crosstalk:
    """Camera channel × LED colour mixing.

    Parameters
    ----------
    matrix : (C, C) float64 ndarray
        ``matrix[c, j]``: response of camera channel c to LED colour j, relative to channel j's own (diagonal 1).
    channels : tuple of str
        Channel (and LED colour) names, in order.
    condition : float
        2-norm condition number of ``matrix`` (1: no crosstalk).
    """

    matrix: np.ndarray
    channels: tuple
    condition: float

    def to_dict(self) -> dict:
        return {"matrix": self.matrix.tolist(), "channels": list(self.channels), "condition": self.condition}

    @classmethod
    def from_dict(cls, d: dict) -> "Crosstalk":
        return cls(np.asarray(d["matrix"], dtype=np.float64), tuple(d["channels"]), float(d["condition"]))


def crosstalk_matrix(images, *, mask=None, channels=DEFAULT_CHANNELS) -> Crosstalk:
    """Mixing matrix from images of a white target lit by one LED colour at a time.

    Parameters
    ----------
    images : (C, H, W, C) array_like
        ``images[j]``: the target under LED colour j alone, all C camera channels (black level subtracted).
        A (C, C) array gives the per-LED, per-channel values directly.
    mask : (H, W) bool array_like, optional
        Target pixels (default: all).
    channels : sequence of str

    Returns
    -------
    Crosstalk

    Raises
    ------
    CalibrationError
        Wrong shapes, an LED whose own channel does not respond, a singular matrix.

    Warns
    -----
    CrosstalkWarning
        Condition number above :data:`MAX_CROSSTALK_CONDITION`.
    """
    a = np.asarray(images, dtype=np.float64)
    c = len(tuple(channels))
    if a.shape == (c, c):
        resp = a.T  # given as [LED j, channel c]
    else:
        if a.ndim != 4 or a.shape[0] != c or a.shape[3] != c:
            raise CalibrationError(f"images must be ({c} LED colours, H, W, {c} channels), got shape {a.shape}")
        m = np.ones(a.shape[1:3], bool) if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != a.shape[1:3]:
            raise CalibrationError(f"mask must be {a.shape[1:3]} like the images, got shape {m.shape}")
        if not m.any():
            raise CalibrationError("mask selects no pixel")
        resp = np.median(a[:, m, :], axis=1).T  # (channel c, LED j)
    diag = np.diag(resp)
    if not np.all(np.isfinite(resp)) or np.any(diag <= 0):
        bad = [tuple(channels)[j] for j in np.flatnonzero(~(diag > 0))]
        raise CalibrationError(f"LED colour(s) {bad} give no response in their own channel; check that each "
                               "image shows the target under one LED colour")
    X = resp / diag[None, :]
    cond = float(np.linalg.cond(X))
    if not np.isfinite(cond) or cond > SINGULAR_CONDITION:
        raise CalibrationError(f"crosstalk matrix is singular (condition number {cond:.3g}): two LED colours "
                               "give the same channel responses, so they cannot be separated")
    if cond > MAX_CROSSTALK_CONDITION:
        warnings.warn(f"crosstalk matrix is ill-conditioned (condition number {cond:.1f} > "
                      f"{MAX_CROSSTALK_CONDITION}): unmixing will amplify noise up to that factor; use narrower "
                      "band filters (the thesis' triband filter)", CrosstalkWarning, stacklevel=2)
    return Crosstalk(X, tuple(channels), cond)


def unmix(images, crosstalk: Crosstalk) -> np.ndarray:
    """Undo channel crosstalk: per pixel solve ``X s = o``.

    Parameters
    ----------
    images : (..., C) array_like
        Linear images with the C channels of ``crosstalk`` last (e.g. an acquisition's (K, H, W, C)).
    crosstalk : Crosstalk

    Returns
    -------
    (..., C) float32 ndarray
        The signal of each LED colour in units of its own channel's response.
    """
    o = np.asarray(images)
    X = np.asarray(crosstalk.matrix, dtype=np.float64)
    if o.shape[-1] != X.shape[0]:
        raise CalibrationError(f"images have {o.shape[-1]} channels but the crosstalk matrix is for "
                               f"{X.shape[0]} {crosstalk.channels}")
    Xinv = np.linalg.inv(X).astype(np.float32)
    return np.einsum("...c,jc->...j", o.astype(np.float32, copy=False), Xinv, optimize=True)
