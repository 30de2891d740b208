"""A model of how long a capture takes on the rig: per frame the LED command on the serial link, the die's
settling, the exposure and the camera's read-out (Qt-free, no I/O).

Public objects
--------------
FrameTiming        the rig's constants: baud rate, settling, camera read-out (defaults: the thesis rig)
frame_model        one frame's (lead s, frame s): its command on the link and settling before the exposure, then
                   the exposure, the reply and the read-out (the simulated camera's clock for its motion)
modelled_frames    per frame of a :class:`~.capture_records.CapturePlan`: (start s, exposure s, frame s)
modelled_total_s   the whole capture, s

Why a model: the simulated rig runs faster or slower than the hardware (its exposures can be scaled to 0, its
renders take CPU time), so wall-clock times say nothing about the rig. The model counts what the rig must do,
one frame after another (the controller answers a command after its exposure; the camera of the thesis rig is
read out before it can integrate again):

    frame_s = (request + reply bytes) × 10 bits / baud  +  settle  +  exposure  +  read-out

With the defaults (115 200 baud, 200 µs settling, 30 ms read-out, near the thesis' "about 0.6 s" for 12 frames,
§2.5.6) a sequential capture of 4 LEDs × R, G, B at 6 / 8 / 10 ms takes 0.534 s and a multiplexed one (4 frames
at 10 ms) 0.201 s (38 %).
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import COLOURS, encode_frame, format_dies

__all__ = ["FrameTiming", "frame_model", "modelled_frames", "modelled_total_s"]

# reply payloads as long as the firmware's (N=, US=, LEDS=, ACT= with typical widths)
_TRIGGER_REPLY = ("TRIGGER", "N=12", "C=R", "US=10000", "LEDS=1000", "ACT=10004")
_MULTI_REPLY = ("MULTI", "N=4", "US=10000", "LEDS=1240", "ACT=10004")


@dataclass(frozen=True)
class FrameTiming:
    """Constants of the frame-time model.

    Parameters
    ----------
    baudrate : int
        Serial link, bits/s (8N1: 10 bits per byte).
    settle_s : float
        Die on → trigger (the firmware's ``SETTLE_US``), s.
    readout_s : float
        Camera read-out and transfer after each exposure, s (AVT Pike class at full frame: ≈ 30 ms).
    """

    baudrate: int = 115_200
    settle_s: float = 200e-6
    readout_s: float = 0.030

    def link_s(self, request: bytes, reply: bytes) -> float:
        """Time the request and its reply take on the link, s."""
        return (len(request) + len(reply)) * 10 / self.baudrate


def frame_model(exposure_us: float, dies=None, timing: FrameTiming | None = None,
                index: int = 0, light: int = 0, colour: str = "red") -> tuple[float, float]:
    """``(lead s, frame s)`` of one frame: a ``TRIGGER <light> <colour>`` (``dies`` None) or a ``MULTI`` of
    ``dies`` ({(LED, colour): permille}); the exposure starts ``lead`` after the frame's command is sent."""
    timing = timing or FrameTiming()
    if dies:
        request = encode_frame(index % 255 + 1, "MULTI", int(exposure_us), *format_dies(dies))
        reply = encode_frame(index % 255 + 1, "ACK", *_MULTI_REPLY, "D=" + ",".join(format_dies(dies)))
    else:
        request = encode_frame(index % 255 + 1, "TRIGGER", light, COLOURS[colour])
        reply = encode_frame(index % 255 + 1, "ACK", *_TRIGGER_REPLY)
    lead = timing.link_s(request, b"") + timing.settle_s  # the reply comes after the exposure
    return lead, lead + exposure_us * 1e-6 + timing.link_s(b"", reply) + timing.readout_s


def modelled_frames(plan, timing: FrameTiming | None = None) -> list[tuple[float, float, float]]:
    """``(start s, exposure s, frame s)`` of each frame of ``plan`` in capture order; the exposure starts
    ``start`` after the capture's first command (the link and the settling come first)."""
    out, t = [], 0.0
    for k, (_, light, colour) in enumerate(plan.steps):
        if plan.multiplexed:
            exposure_us, dies = plan.frame_exposure_us, plan.multiplex_frames[k]
        else:
            exposure_us, dies = plan.exposures_us[colour], None
        lead, frame_s = frame_model(exposure_us, dies, timing, k, light, colour)
        out.append((t + lead, exposure_us * 1e-6, frame_s))
        t += frame_s
    return out


def modelled_total_s(plan, timing: FrameTiming | None = None) -> float:
    """Modelled duration of the whole capture, s (:func:`modelled_frames`)."""
    return sum(frame for _, _, frame in modelled_frames(plan, timing))
