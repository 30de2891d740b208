"""The capture sequence: every light × colour (× polariser state) → one saved :class:`~..acquisition.Acquisition`.

Public objects
--------------
capture                 run a :class:`~.capture_records.CapturePlan` with an LED controller and a camera, check
                        every frame, save atomically; on failure or abort keep the frames as an incomplete file
analyser_control        how a polarised capture turns the analyser: the controller's motor or the operator
ANALYSER_MODES          ``"auto"`` (motor if fitted, else the operator), ``"motor"``, ``"manual"``
grab_preview            one frame under every LED of one colour (the dock's live preview)
read_capture            read a captured file; refuses an incomplete one unless ``allow_incomplete=True``
capture_info            the ``metadata.extra["capture"]`` record of an acquisition (None if not captured)
incomplete_path_for     the unused ``<name>.incomplete[-N].skinps.tif`` beside an output path
output_path_for         an output path with ``.skinps.tif`` appended as ``io.native.write_acquisition`` does
check_capture_output    that path checked before a capture: it must not exist, its folder must

Sequence (thesis §4.5.1: 4 LEDs × red, green, blue, about 0.6 s on the thesis rig; ``docs/protocol.md``)::

    ALLOFF; EXPOSE <colour> <µs> for each colour
    for each polariser state: POL PAR|CROSS (motorised analyser) or set_polariser(state) (the operator)
        for each LED, colour:   TRIGGER <led> <colour>   (die on, 200 µs settle, trigger held for the exposure, off)
                                grab the frame, check saturation and darkness, record timestamps and timing
    ALLOFF; save

A multiplexed plan (``CapturePlan(multiplexed=True)``) runs :mod:`.sequence_multiplexed` instead: one ``MULTI`` per
RGB frame with three LEDs lit at once. A camera that is not triggered by the controller (a UVC webcam) gets ``LED <led> <colour> ON``, ``settle_us``,
a grab with the colour's exposure, ``LED … OFF`` instead. After a reconnection during ``TRIGGER`` the device
may have exposed twice (its retry cache is lost, see ``docs/protocol.md``): the queued frames are discarded, the
exposures and dies are sent again and the frame is retaken.

A camera backend (e.g. a vendor SDK) takes part in this as a hardware-triggered camera when it has
``trigger_mode = "hardware"`` (each controller ``TRIGGER`` makes one frame, which ``grab`` returns in order) and
``flush() -> int`` (drop the queued frames, return how many); without ``flush`` a reconnection during a trigger
fails the capture rather than risk frames of the wrong LED.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import __version__
from ..acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from .capture_paths import INCOMPLETE_TAG, SUFFIX, check_capture_output, incomplete_path_for, output_path_for  # noqa: F401
from .capture_records import (
    CaptureAborted,
    CaptureError,
    CaptureFrame,
    CapturePlan,
    CaptureResult,
    CaptureSetupError,
    IncompleteCaptureError,
    trigger_problem,
)
from .errors import ControllerError
from .timing import modelled_total_s

__all__ = ["ANALYSER_MODES", "DEFAULT_ANALYSER_MODE", "analyser_control", "capture", "capture_info", "check_capture_output", "grab_preview", "incomplete_path_for",
           "output_path_for", "read_capture"]

Progress = Callable[[str, float], None]
#: How a polarised capture turns the analyser (``capture(analyser=…)``, ``skinps capture --analyser``), and how
#: each records it in ``metadata.extra["capture"]["analyser"]``: "auto" motor if the controller has one, else
#: the operator; "motor" the controller's motorised analyser (an error without one); "manual" the operator.
ANALYSER_MODES = ("auto", "motor", "manual")
#: The mode of a polarised capture unless one is chosen.
DEFAULT_ANALYSER_MODE = "auto"


def analyser_control(controller, mode: str = DEFAULT_ANALYSER_MODE,
                     set_polariser: Callable[[str], None] | None = None) -> tuple[Callable[[str], None] | None, str]:
    """``(set_polariser to call before each polariser block, how)`` for a polarised capture.

    ``how`` is ``"motor"`` (``controller.set_analyser``: ``POL``, no prompt) or ``"operator"`` (``set_polariser``,
    which asks someone to turn it; None if not given). Raises :class:`CaptureSetupError` for an unknown ``mode`` and
    ``ControllerError`` for ``"motor"`` on a controller without an analyser.
    """
    if mode not in ANALYSER_MODES:
        raise CaptureSetupError(f"analyser must be one of {', '.join(ANALYSER_MODES)}; got {mode!r}")
    fitted = bool(getattr(controller, "has_analyser", False))
    if mode == "motor" and not fitted:
        info = getattr(controller, "info", None)
        who = f" ({info.name} {info.version})" if info is not None else ""
        raise ControllerError(f"analyser 'motor' but the LED controller on {controller.port}{who} has no motorised "
                              "analyser (no POL=1 in its ID reply); use 'manual' (or 'auto') to turn it by hand, "
                              "or fit one (docs/capture.md)", port=controller.port, command="POL")
    if mode == "motor" or (mode == "auto" and fitted):
        return controller.set_analyser, "motor"
    return set_polariser, "operator"


def capture_info(acq: Acquisition) -> dict | None:
    """The capture record of an acquisition saved by :func:`capture` (frames, timing, devices), else None."""
    info = acq.metadata.extra.get("capture")
    return info if isinstance(info, dict) else None


def read_capture(path: str | os.PathLike, *, allow_incomplete: bool = False) -> Acquisition:
    """Read a captured ``.skinps.tif``; an incomplete capture raises :class:`IncompleteCaptureError` unless
    ``allow_incomplete`` (then its missing frames are zero; ``capture_info(acq)["taken"]`` lists the others)."""
    from ..io.native import read_acquisition

    acq = read_acquisition(path, allow_incomplete=True)  # refused below with the capture's own error type
    info = capture_info(acq)
    if info is not None and not info.get("complete", True) and not allow_incomplete:
        raise IncompleteCaptureError(
            f"{path}: incomplete capture ({info.get('frames_taken')} of {info.get('frames_planned')} frames; "
            f"{info.get('reason')}); pass allow_incomplete=True to read the frames that were taken")
    return acq


def _externally_triggered(camera) -> bool:
    """True when the controller's TRIGGER exposes the camera (simulated rig, replays, triggered cameras)."""
    return camera.backend == "replay" or getattr(camera, "trigger_mode", "free") == "hardware"


def _flush(camera) -> int | None:
    flush = getattr(camera, "flush", None)
    return flush() if callable(flush) else None


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def grab_preview(controller, camera, *, colour: str = "white", exposure_us: int = 3000):
    """One frame with every LED's ``colour`` die lit (the dock's live preview); returns the camera Frame."""
    leds = range(controller.info.n_leds if controller.info else 4)
    triggered = _externally_triggered(camera)
    if triggered:
        _flush(camera)
        controller.set_exposure(colour, int(exposure_us))
    try:
        for index in leds:
            controller.set_led(index, colour, True)
        if triggered:
            controller.trigger(colour=colour)
            return camera.grab(colour=colour)
        return camera.grab(exposure_us, colour=colour if camera.info.channels == 1 else None)
    finally:
        controller.all_off()


class _Sequence:
    """State of one running capture (kept apart from :func:`capture` so each step is short)."""

    def __init__(self, controller, camera, plan: CapturePlan, abort, progress, analyser: str | None = None):
        self.ctl, self.cam, self.plan = controller, camera, plan
        self.analyser = analyser  # "motor" | "operator" | None (unpolarised)
        self.abort, self.progress = abort, progress
        self.triggered = _externally_triggered(camera)
        info = camera.info
        if info.channels != 1 and "white" in plan.colours:
            raise CaptureSetupError(f"colour 'white' needs a monochrome camera; {info.model} returns RGB images "
                                    "(capture red, green, blue only)")
        self.level = float(info.saturation_level)
        self.images = np.zeros((plan.n_light_images, *info.shape, len(plan.colours)), dtype=np.dtype(info.dtype))
        self.frames: list[CaptureFrame] = []
        self.warnings: list[str] = []
        self.last_count: int | None = None  # the controller's trigger counter at the previous frame

    def check_abort(self) -> None:
        if self.abort is not None and self.abort.is_set():
            raise CaptureAborted("capture aborted by the user")

    def report(self, message: str, fraction: float) -> None:
        if self.progress is not None:
            try:
                self.progress(message, fraction)
            except Exception as exc:  # a progress callback that raises (e.g. a dock's Cancelled) aborts
                raise CaptureAborted(f"capture aborted ({type(exc).__name__}: {exc})") from exc

    def send_state(self) -> None:
        self.ctl.all_off()
        for colour in self.plan.colours:
            self.ctl.set_exposure(colour, self.plan.exposures_us[colour])

    def expose_triggered(self, light: int, colour: str):
        """TRIGGER <led> <colour> and grab; retake after a reconnection or device restart, and when the reply
        (exposure, dies, trigger count) or the frame's trigger is not what was asked.

        Returns ``(frame, trigger result, frames discarded, grab duration s)``."""
        discarded, asked = 0, self.plan.exposures_us[colour]
        for _ in range(3):
            before, reconnects = self.ctl.recoveries, self.ctl.reconnect_count
            result = self.ctl.trigger(light, colour)
            recovered = self.ctl.recoveries != before  # the device lost its state: restored, may have exposed twice
            problem = None if recovered else trigger_problem(result, light, colour, asked, self.last_count)
            if not recovered and problem is None:
                t_grab = time.perf_counter()
                frame = self.cam.grab(colour=colour)
                t_grab = time.perf_counter() - t_grab
                shown = frame.meta.get("trigger")  # the camera's own count, where it reports one
                problem = None if shown in (None, result.count) else \
                    f"the frame is of trigger {shown}, the controller's was {result.count}"
                self.last_count = result.count
                if problem is None:
                    return frame, result, discarded, t_grab
            dropped = _flush(self.cam)  # the lost attempt may have exposed as well: frames cannot be trusted
            if dropped is None:
                raise CaptureError(f"the link to {self.ctl.port} failed during TRIGGER {light} {colour} and "
                                   f"camera {self.cam.info.model} cannot discard queued frames, so the next "
                                   "frames could belong to other LEDs" if recovered else
                                   f"TRIGGER {light} {colour}: {problem}, and camera {self.cam.info.model} "
                                   "cannot discard queued frames")
            discarded += dropped
            why = problem or "the controller restarted (EVT BOOT) and its state was restored"
            self.warnings.append(f"link to {self.ctl.port} re-opened during LED {light} {colour}:"
                                 if self.ctl.reconnect_count != reconnects else f"LED {light} {colour}: {why};")
            self.warnings[-1] += f" {dropped} frame(s) discarded and the frame retaken"
            if not recovered:
                self.ctl.restore_state()  # an unannounced restart: re-establish and verify every state first
            self.last_count = None  # the counter restarts with the device
            self.send_state()
        raise CaptureError(f"TRIGGER {light} {colour} kept failing: {why}")

    def expose_free(self, light: int, colour: str):
        self.ctl.set_led(light, colour, True)
        try:
            if self.plan.settle_us:
                time.sleep(self.plan.settle_us * 1e-6)
            t_grab = time.perf_counter()
            frame = self.cam.grab(self.plan.exposures_us[colour], colour=colour)
            t_grab = time.perf_counter() - t_grab
        finally:
            self.ctl.set_led(light, colour, False)
        return frame, None, 0, t_grab

    def take(self, index: int, state: str, light: int, colour: str) -> None:
        t_start, t0 = time.monotonic(), time.perf_counter()
        expose = self.expose_triggered if self.triggered else self.expose_free
        frame, result, discarded, t_cam = expose(light, colour)
        self.store(index, state, light, colour, frame, result, discarded, t_cam, t_start, t0,
                   self.plan.exposures_us[colour])

    def put(self, k: int, colour: str, image: np.ndarray) -> None:
        self.images[k, ..., self.plan.colours.index(colour)] = image

    def store(self, index, state, light, colour, frame, result, discarded, t_cam, t_start, t0, exposure_us) -> None:
        """Check one frame taken (shape, saturation, darkness), keep its image and its :class:`CaptureFrame`."""
        plan = self.plan
        k = plan.polariser_states.index(state) * len(plan.lights) + plan.lights.index(light)
        image, shape = np.asarray(frame.image), self.images.shape[1:3 if colour in plan.colours else 4]
        if image.shape != shape:
            raise CaptureError(f"frame of LED {light} {colour} is {image.shape}, expected "
                               f"{shape} (camera {self.cam.info.model})")
        self.put(k, colour, image)
        n = image.size
        saturated = np.count_nonzero(image >= np.ceil(plan.saturation_fraction * self.level)) / n
        dark = np.count_nonzero(image <= np.floor(plan.dark_fraction * self.level)) / n
        flags = tuple(name for name, hit in (("saturated", saturated > plan.max_saturated_fraction),
                                             ("dark", dark > plan.max_dark_fraction)) if hit)
        for flag in flags:
            frac = saturated if flag == "saturated" else dark
            hint = "shorten" if flag == "saturated" else "check the LED and lengthen"
            self.warnings.append(f"LED {light} {colour}{'' if state == 'none' else f' ({state})'}: "
                                 f"{100 * frac:.1f} % of the pixels {flag}; {hint} the {colour} exposure")
        exposure_s = (result.actual_us if result is not None and result.actual_us is not None
                      else exposure_us) * 1e-6
        render_s = float(frame.meta.get("render_s", 0.0))
        frame_s = time.perf_counter() - t0
        self.frames.append(CaptureFrame(
            index, k, light, colour, state, exposure_us, None if result is None else result.count,
            t_start, time.monotonic(), frame_s, exposure_s, t_cam, render_s, frame_s - exposure_s - render_s,
            float(saturated), float(dark), flags, discarded))

    def run(self, set_polariser) -> None:
        plan = self.plan
        self.check_abort()
        if self.triggered:
            _flush(self.cam)  # frames left from a preview
        self.send_state()
        for index, (state, light, colour) in enumerate(plan.steps):
            if state != "none" and (index == 0 or plan.steps[index - 1][0] != state):
                self.report(f"polariser: {state}", index / plan.n_frames)
                set_polariser(state)
            self.report(f"LED {light} {colour}{'' if state == 'none' else f' {state}'}: "
                        f"{plan.exposures_us.get(colour, plan.frame_exposure_us)} µs", index / plan.n_frames)
            self.check_abort()
            self.take(index, state, light, colour)
        self.ctl.all_off()


def _device_record(controller, camera) -> tuple[str, dict]:
    ci, cam = controller.info, camera.info
    text = (f"controller {ci.name} {ci.version} on {controller.port}; camera {cam.backend} {cam.model}"
            + (f" serial {cam.serial}" if cam.serial else ""))
    return text, {"controller": {"port": controller.port, "name": ci.name, "version": ci.version,
                                 "protocol": ci.protocol, "n_leds": ci.n_leds,
                                 "motorised_analyser": bool(getattr(ci, "analyser", False)),
                                 "reconnects": controller.reconnect_count},
                  "camera": {"backend": cam.backend, "model": cam.model, "serial": cam.serial,
                             "shape": list(cam.shape), "dtype": cam.dtype, "bit_depth": cam.bit_depth,
                             "device": cam.device}}


def _assemble(seq: _Sequence, *, light_dirs, light_intensities, pixel_size_mm, metadata, calibration,
              ground_truth, started, complete: bool, reason: str | None, total_s: float) -> Acquisition:
    plan = seq.plan
    device, devices = _device_record(seq.ctl, seq.cam)
    frames = [f.to_dict() for f in seq.frames]
    overheads = [f.overhead_s for f in seq.frames] or [0.0]
    record = {
        "complete": complete, "reason": reason, "frames_planned": plan.n_frames, "frames_taken": len(frames),
        "taken": [[f.light_image, f.colour] for f in seq.frames], "started_utc": started,
        "finished_utc": _utc_now(), "total_s": round(total_s, 6),
        "mean_overhead_s": round(float(np.mean(overheads)), 7), "max_overhead_s": round(float(np.max(overheads)), 7),
        "exposures_us": dict(plan.exposures_us), "plan": plan.to_dict(), "warnings": list(seq.warnings),
        "frames": frames, "analyser": seq.analyser, "software": f"napari-skinps {__version__}",
        "modelled_total_s": round(modelled_total_s(plan), 6), **devices}
    base = metadata or AcquisitionMetadata()
    notes = base.notes if complete else (f"INCOMPLETE capture: {len(frames)} of {plan.n_frames} frames "
                                         f"({reason}). " + base.notes).strip()
    meta = AcquisitionMetadata(subject_id=base.subject_id, body_site=base.body_site, date=started,
                               device=device, notes=notes, source=base.source or "skinps capture",
                               calibration=calibration or base.calibration,
                               extra={**base.extra, "capture": record})
    dirs = np.tile(np.asarray(light_dirs, dtype=np.float64), (len(plan.polariser_states), 1))
    li = None
    if light_intensities is not None:
        li = np.asarray(light_intensities, dtype=np.float64)
        li = np.tile(li, (len(plan.polariser_states),) + (1,) * (li.ndim - 1))
    polariser = None if plan.polariser_states == ("none",) else \
        tuple(s for s in plan.polariser_states for _ in plan.lights)
    return Acquisition(images=seq.images, channels=plan.colours, light_dirs=dirs, light_intensities=li,
                       exposure_times_s={c: plan.exposures_us[c] * 1e-6 for c in plan.colours},
                       pixel_size_mm=pixel_size_mm, polariser=polariser, metadata=meta,
                       ground_truth=ground_truth, saturation_level=seq.level)


def _keep_incomplete(acq: Acquisition, output: Path | None) -> Path | None:
    from ..io.native import write_acquisition

    if output is None:
        return None
    for _ in range(100):  # another process may take the name between the check and the link
        try:
            return write_acquisition(acq, incomplete_path_for(output))
        except FileExistsError:
            continue
    return None


def capture(controller, camera, plan: CapturePlan | None = None, *, output: str | os.PathLike | None = None,
            light_dirs, light_intensities=None, pixel_size_mm: float | None = None,
            metadata: AcquisitionMetadata | None = None, calibration: str = "",
            ground_truth: GroundTruth | None = None, abort: threading.Event | None = None,
            progress: Progress | None = None, set_polariser: Callable[[str], None] | None = None,
            analyser: str = DEFAULT_ANALYSER_MODE) -> CaptureResult:
    """Take every frame of ``plan``, check it, assemble one acquisition and save it atomically.

    Parameters
    ----------
    controller : LedController
        Open, identified controller.
    camera : Camera
        Open camera; hardware-triggered ones (simulated rig, replay) are exposed by the controller's
        ``TRIGGER``, others free-run under the lit die.
    plan : CapturePlan, optional
        Lights, colours, polariser states, exposures, checks (default: 4 LEDs × R, G, B, default exposures).
    output : path-like, optional
        ``.skinps.tif`` to write (``.skinps.tif`` is appended to other names). It must not exist: the check is
        made before the first frame, and the file is linked into place only when complete (``io.native.atomic_write``).
    light_dirs : (n_lights, 3) array_like
        Direction toward each LED of ``plan.lights``, camera frame (from a light calibration).
    light_intensities : (n_lights,) or (n_lights, n_colours) array_like, optional
        Relative LED intensities (from a calibration).
    pixel_size_mm : float, optional
        Pixel size on the skin, mm.
    metadata : AcquisitionMetadata, optional
        Subject ID (never a name), body site, notes; date, device and the capture record are filled in.
    calibration : str
        Reference of the calibration used (path or ID), saved as ``metadata.calibration``.
    ground_truth : GroundTruth, optional
        Saved with the acquisition (the simulated rig knows its surface).
    abort : threading.Event, optional
        Checked before every frame; when set the capture stops (:class:`CaptureAborted`).
    progress : callable, optional
        ``progress(message, fraction)`` before every frame; if it raises the capture is aborted.
    set_polariser : callable, optional
        ``set_polariser(state)`` before each polariser block when the operator turns the analyser (ask them to);
        needed when ``plan.polariser_states`` is not ``("none",)`` and the analyser is not the motor's.
    analyser : {"auto", "motor", "manual"}
        Who turns the analyser (:func:`analyser_control`): "auto" the controller's motorised analyser when it
        has one (``set_polariser`` is then not called), else ``set_polariser``; "motor" always the motor (a
        controller without one is an error before any frame); "manual" always ``set_polariser``. Recorded as
        ``metadata.extra["capture"]["analyser"]`` (``"motor"``/``"operator"``; None when unpolarised).

    Returns
    -------
    CaptureResult
        ``acquisition``, ``path``, ``frames`` (per-frame :class:`CaptureFrame`), ``total_s``, ``warnings``.

    Raises
    ------
    CaptureError, CaptureAborted
        Any failure (controller fault, camera error, abort, Ctrl-C). The frames taken are saved as
        ``<name>.incomplete.skinps.tif`` (``error.incomplete_path``; metadata ``extra["capture"]["complete"]``
        False) when there is an output path and at least one frame; the output itself is never written.
    FileExistsError
        ``output`` exists (nothing is captured).
    CaptureSetupError
        Bad arguments (nothing is captured; also a ``ValueError``).
    ControllerError
        ``analyser="motor"`` for a polarised plan on a controller without a motorised analyser (nothing is
        captured).
    """
    plan = plan or CapturePlan()
    dirs = np.asarray(light_dirs, dtype=np.float64)
    if dirs.shape != (len(plan.lights), 3):
        raise CaptureSetupError(f"light_dirs must be ({len(plan.lights)}, 3), one per LED of the plan; "
                                f"got {dirs.shape}")
    if controller.info is None:  # before the analyser choice: has_analyser comes from the ID reply
        controller.identify()
    how = None
    if plan.polariser_states != ("none",):
        set_polariser, how = analyser_control(controller, analyser, set_polariser)
        if set_polariser is None:
            raise CaptureSetupError(f"polariser_states {plan.polariser_states} need set_polariser (a function that "
                                    "asks the operator to turn the analyser) or a controller with a motorised analyser")
    elif analyser not in ANALYSER_MODES:
        raise CaptureSetupError(f"analyser must be one of {', '.join(ANALYSER_MODES)}; got {analyser!r}")
    out = None if output is None else check_capture_output(output)
    if plan.multiplexed:  # one MULTI per frame; the dies of every frame go into the metadata
        from .sequence_multiplexed import MultiplexedSequence, multiplex_record

        seq = MultiplexedSequence(controller, camera, plan, abort, progress, how)
        base = metadata or AcquisitionMetadata()
        metadata = dataclasses.replace(base, extra={**base.extra, "multiplex": multiplex_record(plan, camera)})
    else:
        seq = _Sequence(controller, camera, plan, abort, progress, how)
    started, t0 = _utc_now(), time.perf_counter()
    kwargs = {"light_dirs": dirs, "light_intensities": light_intensities, "pixel_size_mm": pixel_size_mm,
              "metadata": metadata, "calibration": calibration, "ground_truth": ground_truth, "started": started}
    try:
        seq.run(set_polariser)
    except BaseException as exc:  # ControllerError, CameraError, abort, KeyboardInterrupt: keep what was taken
        total_s = time.perf_counter() - t0
        try:
            controller.all_off()
        except ControllerError:
            pass
        reason = "aborted" if isinstance(exc, (CaptureAborted, KeyboardInterrupt)) else f"{type(exc).__name__}: {exc}"
        kept = None
        if seq.frames:
            kept = _keep_incomplete(_assemble(seq, complete=False, reason=reason, total_s=total_s, **kwargs), out)
        taken = f"{len(seq.frames)} of {plan.n_frames} frames taken"
        where = (f"they were kept in {kept}" if kept else "nothing was saved" if not seq.frames
                 else "nothing was saved (no output path)")
        what = "capture aborted" if reason == "aborted" else f"capture failed: {exc}"
        error = (CaptureAborted if reason == "aborted" else CaptureError)(
            f"{what} ({taken}; {where})", incomplete_path=kept, frames=seq.frames, cause=exc)
        if isinstance(exc, KeyboardInterrupt):
            exc.capture_error = error  # the CLI reports where the frames went, then exits 130
            raise
        raise error from exc
    total_s = time.perf_counter() - t0
    acq = _assemble(seq, complete=True, reason=None, total_s=total_s, **kwargs)
    t_save = time.perf_counter()
    path = None
    if out is not None:
        from ..io.native import write_acquisition

        try:
            path = write_acquisition(acq, out)
        except Exception as exc:  # e.g. the output appeared meanwhile, disk full: keep the frames anyway
            kept = _keep_incomplete(_assemble(seq, complete=False, reason=f"saving failed: {exc}",
                                              total_s=total_s, **kwargs), out)
            raise CaptureError(f"capture complete but saving {out} failed ({exc}); the frames were kept in "
                               f"{kept}", incomplete_path=kept, frames=seq.frames, cause=exc) from exc
    return CaptureResult(acq, path, tuple(seq.frames), total_s, time.perf_counter() - t_save, tuple(seq.warnings))
