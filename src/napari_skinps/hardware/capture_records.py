"""Records of a capture: what to take (:class:`CapturePlan`), what was taken (:class:`CaptureFrame`), the outcome
(:class:`CaptureResult`) and its errors (Qt-free, no I/O).

Public objects
--------------
CapturePlan            lights × colours (× polariser states), exposure per colour, saturation / darkness checks
CaptureFrame           one frame taken: LED, colour, exposure, trigger count, timestamps, timing, check results
CaptureResult          the acquisition, where it was saved, whether it is complete, frames, timing, warnings
CaptureError           a capture failed; ``incomplete_path`` says where the frames taken were kept (or None)
CaptureAborted         the user aborted (a :class:`CaptureError`)
CaptureSetupError      the capture cannot start: a bad plan, camera spec, calibration or option (also a ``ValueError``)
capture_metadata       the metadata of a new capture: a subject ID is required and must be pseudonymous
IncompleteCaptureError a file holds an incomplete capture and was not asked for as such (a ``ValueError``)
DEFAULT_EXPOSURES_US   exposure per colour when neither the user nor a calibration gives one, µs
trigger_problem        why a ``TRIGGER`` reply is not the exposure that was asked for (colour, exposure, dies,
                       trigger count), or None; ``multi_problem`` the same for a multiplexed frame's ``MULTI``

Timing terms (all in s, ``time.perf_counter``): a frame's ``frame_s`` runs from its first command to the end of
its checks; ``exposure_s`` is the trigger pulse the controller measured (``ACT=``, else the commanded time);
``render_s`` is the image formation inside the camera (the simulated rig's rendering; 0 for real cameras, whose
read-out happens during ``camera_s``); ``overhead_s = frame_s − exposure_s − render_s`` is the sequencing
overhead: serial round trips, settling, waiting for and copying the frame, the checks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SkinpsError
from ..acquisition import (
    CHANNELS,
    POLARISER_STATES,
    SUBJECT_ID_RULE,
    Acquisition,
    AcquisitionError,
    AcquisitionMetadata,
)
from .protocol import N_LEDS, check_colour, check_exposure_us

__all__ = [
    "DEFAULT_EXPOSURES_US",
    "multi_problem",
    "trigger_problem",
    "CaptureAborted",
    "CaptureError",
    "CaptureFrame",
    "CapturePlan",
    "CaptureResult",
    "CaptureSetupError",
    "IncompleteCaptureError",
    "capture_metadata",
]

#: Exposure per colour, µs: red and green longer than blue as on the thesis rig (§4.5.2) would be for its
#: camera; these values put the simulated rig's skin (albedo 0.55 / 0.38 / 0.30) near half of full scale.
DEFAULT_EXPOSURES_US = {"red": 6000, "green": 8000, "blue": 10_000, "white": 3000}


class CaptureError(SkinpsError, RuntimeError):
    """A capture failed. ``incomplete_path`` (Path or None): the file keeping the frames taken; ``frames``: the
    :class:`CaptureFrame` records taken; ``cause``: the underlying exception (or None)."""

    def __init__(self, message: str, *, incomplete_path: Path | None = None, frames: tuple = (),
                 cause: BaseException | None = None):
        super().__init__(message)
        self.incomplete_path, self.frames, self.cause = incomplete_path, tuple(frames), cause


class CaptureAborted(CaptureError):
    """The capture was aborted (abort event set, or the progress callback raised); frames are kept as for
    any failure."""


class CaptureSetupError(CaptureError, ValueError):
    """The capture cannot start (a bad plan, camera spec, calibration or option); no frame was taken."""


class IncompleteCaptureError(AcquisitionError):
    """The file is an incomplete capture; read it with ``allow_incomplete=True`` to inspect what was taken."""


def capture_metadata(subject_id: str, *, body_site: str = "", notes: str = "") -> AcquisitionMetadata:
    """The metadata of a new capture (the CLI and the dock build it before the first frame).

    A capture always belongs to a subject, so unlike imported data it needs a subject ID, and like every
    :class:`~napari_skinps.acquisition.AcquisitionMetadata` that ID must follow
    :data:`~napari_skinps.acquisition.SUBJECT_ID_RULE`.

    Raises
    ------
    AcquisitionError
        ``subject_id`` is empty or not a pseudonymous code.
    """
    subject_id = subject_id.strip() if isinstance(subject_id, str) else subject_id
    if subject_id == "":
        raise AcquisitionError(f"a capture needs a subject ID: {SUBJECT_ID_RULE}")
    return AcquisitionMetadata(subject_id=subject_id, body_site=body_site.strip(), notes=notes)


@dataclass(frozen=True)
class CapturePlan:
    """What one capture takes.

    Parameters
    ----------
    exposures_us : mapping of str to int
        Exposure (camera integration) time per colour, integer µs (1 … 2 000 000); every colour of ``colours``
        needs one.
    colours : tuple of str
        Die colours, in order (default red, green, blue as in thesis §4.5.1; add ``"white"`` for white).
    lights : tuple of int
        LED indices, in order (default 0 … 3).
    polariser_states : tuple of str
        ``("none",)`` (default) or e.g. ``("parallel", "crossed")``: the whole lights × colours block is taken
        once per state, after the ``set_polariser`` hook of the capture has set it.
    settle_us : int
        Extra wait after switching a die on before exposing, µs (free-running cameras; hardware-triggered ones
        use the firmware's own 200 µs settling).
    saturation_fraction, max_saturated_fraction : float
        A raw value ≥ ``saturation_fraction`` × the camera's saturation level is saturated (the same rule as
        ``Acquisition.saturated``); a frame with more than ``max_saturated_fraction`` of its pixels saturated is
        flagged ``"saturated"`` (shorten that colour's exposure).
    dark_fraction, max_dark_fraction : float
        A raw value ≤ ``dark_fraction`` × the saturation level is dark; a frame with more than
        ``max_dark_fraction`` of its pixels dark is flagged ``"dark"`` (LED not lit, lens cap, far too short).
    multiplexed : bool
        Spectral multiplexing (``docs/multiplexing.md``): one RGB frame per LED k of ``lights`` with LED k red,
        LED k+1 green and LED k+2 blue lit at once (``MULTI``), so ``len(lights)`` frames instead of
        ``len(lights) × 3``. Needs ``colours`` red, green, blue, at least 3 lights, no polariser states and an
        RGB camera. One frame has one exposure (the longest of ``exposures_us``); the other colours' dies are
        dimmed by their exposure ratio (:attr:`drive_permille`) so each colour records what its own exposure
        would have.
    """

    exposures_us: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_EXPOSURES_US))
    colours: tuple[str, ...] = ("red", "green", "blue")
    lights: tuple[int, ...] = tuple(range(N_LEDS))
    polariser_states: tuple[str, ...] = ("none",)
    settle_us: int = 0
    saturation_fraction: float = 0.98
    max_saturated_fraction: float = 0.01
    dark_fraction: float = 0.02
    max_dark_fraction: float = 0.5
    multiplexed: bool = False

    def __post_init__(self):
        colours = tuple(check_colour(c) for c in ((self.colours,) if isinstance(self.colours, str) else
                                                  self.colours))
        if not colours or len(set(colours)) != len(colours):
            raise CaptureSetupError(f"colours must be distinct colour names; got {self.colours!r}")
        colours = tuple(c for c in CHANNELS if c in colours)  # the acquisition's canonical channel order
        exposures = {check_colour(c): v for c, v in dict(self.exposures_us).items()}
        missing = [c for c in colours if c not in exposures]
        if missing:
            raise CaptureSetupError(f"exposures_us has no exposure for {missing}; give one per colour in {colours}")
        whole = lambda v: int(v) if isinstance(v, float) and v.is_integer() else v  # noqa: E731 (6000.0 → 6000)
        exposures = {c: check_exposure_us(whole(exposures[c])) for c in colours}
        lights = tuple(self.lights)
        if not lights or len(set(lights)) != len(lights) or any(
                isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0 for i in lights):
            raise CaptureSetupError(f"lights must be distinct LED indices >= 0; got {self.lights!r}")
        states = tuple(self.polariser_states)
        if not states or len(set(states)) != len(states) or any(s not in POLARISER_STATES for s in states):
            raise CaptureSetupError(f"polariser_states must be distinct names from {POLARISER_STATES}; got {states!r}")
        if isinstance(self.settle_us, bool) or not isinstance(self.settle_us, int) or self.settle_us < 0:
            raise CaptureSetupError(f"settle_us must be an int >= 0 (µs); got {self.settle_us!r}")
        for name in ("saturation_fraction", "max_saturated_fraction", "dark_fraction", "max_dark_fraction"):
            value = getattr(self, name)
            if not 0 <= float(value) <= 1:
                raise CaptureSetupError(f"{name} must be in 0 … 1; got {value!r}")
        if self.multiplexed and (colours != ("red", "green", "blue") or len(lights) < 3 or states != ("none",)):
            raise CaptureSetupError(f"a multiplexed capture lights red, green and blue at once from 3 different LEDs "
                                    f"without polariser states: it needs colours red, green, blue, >= 3 lights, "
                                    f"polariser_states ('none',); got {colours}, {len(lights)} lights, {states}")
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen dataclass)
        set_("colours", colours)
        set_("exposures_us", exposures)
        set_("lights", tuple(int(i) for i in lights))
        set_("polariser_states", states)

    @property
    def steps(self) -> list[tuple[str, int, str]]:
        """``(polariser state, LED index, colour)`` of every frame, in capture order (colour fastest); for a
        multiplexed plan ``(state, LED lit red, "multi")`` (the dies: :attr:`multiplex_frames`)."""
        if self.multiplexed:
            return [("none", i, "multi") for i in self.lights]
        return [(s, i, c) for s in self.polariser_states for i in self.lights for c in self.colours]

    @property
    def n_frames(self) -> int:
        return len(self.steps)

    @property
    def frame_exposure_us(self) -> int:
        """Exposure of a multiplexed frame: the longest colour exposure, µs."""
        return max(self.exposures_us[c] for c in self.colours)

    @property
    def drive_permille(self) -> dict[str, int]:
        """Drive of each colour's die in a multiplexed frame, ‰ of full: exposure ratio ``t_c / t_max`` (the
        exposure-balance calibration's ratios, thesis §4.5.2, moved from the exposure to the LED drive)."""
        top = self.frame_exposure_us
        return {c: max(1, round(1000 * self.exposures_us[c] / top)) for c in self.colours}

    @property
    def multiplex_frames(self) -> list[dict[tuple[int, str], int]]:
        """Dies of each multiplexed frame ``{(LED, colour): permille}``: frame k lights ``lights[k]`` red,
        ``lights[k+1]`` green and ``lights[k+2]`` blue (indices mod ``len(lights)``); empty if not multiplexed."""
        if not self.multiplexed:
            return []
        n, drive = len(self.lights), self.drive_permille
        return [{(self.lights[(k + j) % n], c): drive[c] for j, c in enumerate(self.colours)} for k in range(n)]

    @property
    def n_light_images(self) -> int:
        """K of the acquisition: one light image per (polariser state, LED)."""
        return len(self.polariser_states) * len(self.lights)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["exposures_us"] = dict(self.exposures_us)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


@dataclass(frozen=True)
class CaptureFrame:
    """One frame taken (see the module docstring for the timing terms, all in s).

    ``index``: position in the plan; ``light_image``: k of the acquisition; ``light``, ``colour``,
    ``polariser``, ``exposure_us`` (commanded); ``trigger_count``: the controller's ``N=`` (None for a
    free-running camera); ``t_start_s``/``t_end_s``: ``time.monotonic()`` at the first command and after the
    checks; ``saturated_fraction``/``dark_fraction`` of the pixels; ``flags`` (``"saturated"``, ``"dark"``);
    ``discarded``: frames thrown away before this one was retaken after a reconnection.
    """

    index: int
    light_image: int
    light: int
    colour: str
    polariser: str
    exposure_us: int
    trigger_count: int | None
    t_start_s: float
    t_end_s: float
    frame_s: float
    exposure_s: float
    camera_s: float
    render_s: float
    overhead_s: float
    saturated_fraction: float
    dark_fraction: float
    flags: tuple[str, ...] = ()
    discarded: int = 0

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["flags"] = list(self.flags)
        return {k: round(v, 7) if isinstance(v, float) else v for k, v in d.items()}


@dataclass(frozen=True, eq=False)
class CaptureResult:
    """Outcome of :func:`~.sequence.capture`.

    ``acquisition`` (complete), ``path`` where it was saved (None without an output path), ``frames``,
    ``total_s`` (first command to last frame, s), ``save_s``, ``warnings`` (saturated / dark frames,
    reconnections), ``complete`` (always True here: failures raise :class:`CaptureError`).
    """

    acquisition: Acquisition
    path: Path | None
    frames: tuple[CaptureFrame, ...]
    total_s: float
    save_s: float
    warnings: tuple[str, ...] = ()
    complete: bool = True

    @property
    def mean_overhead_s(self) -> float:
        """Mean sequencing overhead per frame, s."""
        return float(np.mean([f.overhead_s for f in self.frames]))

    def summary(self) -> str:
        """One line: frames, total time, mean time and overhead per frame."""
        n = len(self.frames)
        where = f" → {self.path}" if self.path is not None else ""
        return (f"{n} frames in {self.total_s:.3f} s ({self.total_s / n * 1e3:.1f} ms/frame, sequencing "
                f"overhead {self.mean_overhead_s * 1e3:.2f} ms/frame){where}")


def trigger_problem(result, light: int, colour: str, exposure_us: int, last_count: int | None) -> str | None:
    """Why the controller's report of a ``TRIGGER <light> <colour>`` is not what was asked, or None.

    A device that restarted unannounced answers with its default exposure and a trigger counter back at 1; a
    frame taken so is not the commanded one and must be retaken, never saved. ``last_count``: the counter of the
    previous trigger since the last (re)connection (None: unknown, any count is accepted).
    """
    if result.colour != colour:
        return f"the controller exposed with the {result.colour} time, not {colour}"
    if result.exposure_us != exposure_us:
        return f"the controller reports a {result.exposure_us} µs exposure, {exposure_us} µs was commanded"
    if result.leds and result.leds != frozenset({(light, colour)}):
        return f"the controller reports dies {sorted(result.leds)} lit, not LED {light} {colour}"
    return _count_problem(result, last_count)


def _count_problem(result, last_count: int | None) -> str | None:
    if last_count is not None and result.count != last_count + 1:
        return (f"trigger count {result.count} after {last_count} (the controller restarted or missed a "
                "trigger)")
    return None


def multi_problem(result, dies: Mapping, exposure_us: int, last_count: int | None) -> str | None:
    """Why the controller's report of a ``MULTI`` is not the frame that was asked (dies, drives, exposure,
    trigger count), or None; the counterpart of :func:`trigger_problem` for a multiplexed frame."""
    if result.leds != frozenset(dies):
        return f"the controller reports dies {sorted(result.leds)} lit, not {sorted(dies)}"
    if result.drive is not None and result.drive != dict(dies):
        return f"the controller reports drives {result.drive}, not {dict(dies)}"
    if result.exposure_us != exposure_us:
        return f"the controller reports a {result.exposure_us} µs exposure, {exposure_us} µs was commanded"
    return _count_problem(result, last_count)

