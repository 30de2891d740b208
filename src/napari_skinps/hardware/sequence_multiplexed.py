"""The multiplexed capture sequence: one RGB frame per LED with three LEDs lit at once in red, green and blue.

Public objects
--------------
MultiplexedSequence   the :class:`~.sequence._Sequence` of a plan with ``multiplexed=True`` (one ``MULTI`` per
                      frame, its reply checked, the frame retaken after a restart)
multiplex_record      what ``metadata.extra["multiplex"]`` records: the dies and drive of every frame, the frame
                      exposure, the crosstalk matrix to unmix with and the modelled timing

Sequence (``docs/multiplexing.md``)::

    ALLOFF
    for frame k:  MULTI <t_max> <lights[k]>:R:<‰R> <lights[k+1]>:G:<‰G> <lights[k+2]>:B:<‰B>
                  grab the RGB frame, check saturation and darkness, record timestamps and timing
    ALLOFF; save

One frame has one exposure, so the colours cannot have their own as in the sequential capture: the frame is
exposed for the longest colour exposure and each die is driven at ``t_c / t_max`` of full
(``CapturePlan.drive_permille``), so channel c records what exposing colour c for ``t_c`` records.
:mod:`napari_skinps.reconstruction.multiplex` unmixes the channels and regroups the frames into the standard
per-light acquisition.
"""

from __future__ import annotations

import time

from .capture_records import CaptureError, CaptureSetupError, multi_problem
from .sequence import _flush, _Sequence
from .timing import FrameTiming, modelled_frames

__all__ = ["MultiplexedSequence", "multiplex_record"]


def multiplex_record(plan, camera, *, crosstalk=None, timing: FrameTiming | None = None) -> dict:
    """``metadata.extra["multiplex"]`` of a multiplexed capture.

    ``frames``: per frame ``[[LED, colour, drive 0…1], …]``; ``exposure_us``: the frame exposure;
    ``crosstalk``: ``Crosstalk.to_dict()`` to unmix with (``crosstalk`` given, else the camera's own model —
    the simulated camera — else None: the rig calibration the acquisition references must have one);
    ``modelled_frame_s`` / ``modelled_total_s``: :mod:`.timing`'s model of the rig.
    """
    source = "given"
    if crosstalk is None:
        crosstalk = getattr(camera, "crosstalk", None)
        source = "calibration" if crosstalk is None else getattr(camera, "crosstalk_source", "camera")
    frames = modelled_frames(plan, timing)
    return {"frames": [[[i, c, p / 1000] for (i, c), p in dies.items()] for dies in plan.multiplex_frames],
            "exposure_us": plan.frame_exposure_us, "drive_permille": plan.drive_permille,
            "crosstalk": None if crosstalk is None else crosstalk.to_dict(), "crosstalk_source": source,
            "modelled_frame_s": [round(f, 6) for _, _, f in frames],
            "modelled_total_s": round(sum(f for _, _, f in frames), 6)}


class MultiplexedSequence(_Sequence):
    """A running multiplexed capture: ``plan.steps`` are ``("none", LED lit red, "multi")``."""

    def __init__(self, controller, camera, plan, abort, progress, analyser=None):
        super().__init__(controller, camera, plan, abort, progress, analyser)
        if camera.info.channels != 3:
            raise CaptureSetupError(f"a multiplexed capture separates the lights by colour: it needs an RGB camera; "
                                    f"{camera.info.model} is monochrome (the simulated rig: tick 'multiplexed' "
                                    "before connecting, or use skinps capture --multiplexed)")
        if not self.triggered:
            raise CaptureSetupError(f"a multiplexed capture needs a camera triggered by the controller (MULTI "
                                    f"holds the trigger); {camera.info.model} free-runs")
        if not controller.has_multi:
            info = controller.info
            raise CaptureSetupError(f"the LED controller on {controller.port} ({info.name} {info.version}) has no "
                                    "MULTI command (no MULTI=1 in its ID reply): flash the current "
                                    "firmware/skinps_led for a multiplexed capture")

    def send_state(self) -> None:
        self.ctl.all_off()  # MULTI carries its own exposure and drives

    def expose(self, index: int):
        """MULTI for frame ``index`` and grab; retaken after a recovery or a reply that is not the frame asked.
        Returns ``(frame, trigger result, frames discarded, grab duration s)``."""
        plan = self.plan
        dies, asked = plan.multiplex_frames[index], plan.frame_exposure_us
        discarded, why = 0, None
        for _ in range(3):
            before = self.ctl.recoveries
            result = self.ctl.multi(asked, dies)
            recovered = self.ctl.recoveries != before
            problem = None if recovered else multi_problem(result, dies, asked, self.last_count)
            if problem is None and not recovered:
                t_grab = time.perf_counter()
                frame = self.cam.grab()
                t_grab = time.perf_counter() - t_grab
                shown = frame.meta.get("trigger")
                problem = None if shown in (None, result.count) else \
                    f"the frame is of trigger {shown}, the controller's was {result.count}"
                self.last_count = result.count
                if problem is None:
                    return frame, result, discarded, t_grab
            dropped = _flush(self.cam)
            if dropped is None:
                raise CaptureError(f"MULTI frame {index}: {problem or 'the controller recovered'}, and camera "
                                   f"{self.cam.info.model} cannot discard queued frames")
            discarded += dropped
            why = problem or "the controller restarted and its state was restored"
            self.warnings.append(f"multiplexed frame {index}: {why}; {dropped} frame(s) discarded and the frame "
                                 "retaken")
            if not recovered:
                self.ctl.restore_state()
            self.last_count = None
            self.send_state()
        raise CaptureError(f"MULTI frame {index} kept failing: {why}")

    def take(self, index: int, state: str, light: int, colour: str) -> None:
        t_start, t0 = time.monotonic(), time.perf_counter()
        frame, result, discarded, t_cam = self.expose(index)
        self.store(index, state, light, colour, frame, result, discarded, t_cam, t_start, t0,
                   self.plan.frame_exposure_us)

    def put(self, k: int, colour: str, image) -> None:
        self.images[k] = image  # all three channels of the RGB frame
