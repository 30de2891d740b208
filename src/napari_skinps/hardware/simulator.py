"""A simulated LED controller: the device side of the protocol, with no I/O of its own.

Public objects
--------------
DeviceSimulator   state machine of the firmware (``firmware/skinps_led``): lines in, reply lines out; it records
                  every command and every trigger with the dies that were lit (and their drive, for ``MULTI``),
                  the exposure used and, with a motorised analyser (``analyser=True``), the analyser state
TriggerRecord     one camera trigger (count, colour, exposure, lit dies and their drive, start/end time)
LogEntry          one request line and the lines sent in answer

:class:`~napari_skinps.hardware.sim_server.SimulatorServer` serves a simulator over a TCP socket
(``socket://`` URL) or a pseudo-terminal, with fault injection. A simulated camera can subscribe with
``on_trigger`` to render each frame under the commanded LED, colour and exposure.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import SkinpsError
from .errors import ControllerArgumentError
from .protocol import (
    ANALYSER_LETTERS,
    ANALYSER_STATES,
    CAPABILITY_ANALYSER,
    CAPABILITY_MULTI,
    FULL_DRIVE,
    MAX_MULTI_DIES,
    COLOUR_LETTERS,
    COLOURS,
    EVENT_SEQ,
    FIRMWARE_NAME,
    N_LEDS,
    PROTOCOL_VERSION,
    ChecksumError,
    ErrorCode,
    Frame,
    FrameError,
    check_exposure_us,
    decode_frame,
    encode_frame,
    format_dies,
    format_leds,
)

__all__ = ["DEFAULT_EXPOSURE_US", "DeviceSimulator", "LogEntry", "TriggerRecord"]

#: Exposure of every colour after power-up, µs (the firmware uses the same).
DEFAULT_EXPOSURE_US = 10_000


@dataclass(frozen=True)
class TriggerRecord:
    """One camera trigger as the device executed it.

    Parameters
    ----------
    count : int
        Device trigger counter after this trigger (1 for the first since power-up).
    colour : str
        Colour whose exposure time was used (``"red"``, ``"green"``, ``"blue"``, ``"white"``).
    exposure_us : int
        Commanded integration time, µs (the trigger line is held for this long).
    leds : frozenset of (int, str)
        Dies lit during the exposure, as (LED index, colour); empty for a dark frame.
    t_start_s, t_end_s : float
        ``time.monotonic()`` at the start and end of the exposure.
    polariser : str
        Analyser state during the exposure: ``"parallel"``, ``"crossed"``, or ``"none"`` (no analyser, or not
        turned since power-up).
    drive : tuple of ((int, str), int)
        ``MULTI`` only: each lit die and its drive in ‰ of full (the light it gives in this exposure relative to
        full drive); empty for ``TRIGGER`` (every lit die at full drive). ``colour`` is then ``"multi"``.
    """

    count: int
    colour: str
    exposure_us: int
    leds: frozenset[tuple[int, str]]
    t_start_s: float
    t_end_s: float
    polariser: str = "none"
    drive: tuple = ()

    def drive_of(self, die: tuple[int, str]) -> float:
        """Relative drive (0 … 1) of a lit ``(index, colour)`` die in this exposure."""
        return dict(self.drive).get(die, FULL_DRIVE) / FULL_DRIVE if die in self.leds else 0.0

    @property
    def index(self) -> int | None:
        """The lit LED's index if exactly one LED is lit, else ``None``."""
        indices = {i for i, _ in self.leds}
        return indices.pop() if len(indices) == 1 else None


@dataclass(frozen=True)
class LogEntry:
    """A request line as received, the lines sent in answer and ``time.monotonic()`` on arrival."""

    t_s: float
    request: bytes
    replies: tuple[bytes, ...]


def _nak(seq: int | None, code: ErrorCode, detail: str) -> bytes:
    return encode_frame(seq, "NAK", int(code), code.name, *detail.split())


def _leading_seq(line: bytes) -> int | None:
    token = line.split(b" ", 1)[0]
    return int(token) if token.isdigit() and 1 <= int(token) <= 255 else None


class _Nak(SkinpsError):
    def __init__(self, code: ErrorCode, detail: str):
        super().__init__(detail)
        self.code, self.detail = code, detail


class DeviceSimulator:
    """The controller firmware's behaviour in Python (protocol in ``docs/protocol.md``).

    Parameters
    ----------
    n_leds : int
        Number of RGBW emitters.
    time_scale : float
        Factor on every real wait (exposures, settling): 1 waits as long as the hardware, 0 not at all.
    settle_us : int
        Wait between switching a die on and asserting the camera trigger in ``TRIGGER <idx> <colour>``, µs.
    temperature_c, temperature_limit_c : float
        Heat-sink temperature (set it to simulate heating) and the over-temperature limit, °C.
    on_trigger : callable, optional
        Called with each :class:`TriggerRecord` when its exposure starts (a simulated camera renders here).
    analyser : bool
        A motorised analyser is fitted (``ID`` says ``POL=1``, ``POL PAR|CROSS`` turns it). Default False: the
        firmware's default build (``HAVE_ANALYSER 0``), which answers ``POL`` with ``NAK 8 NOPOL``.
    analyser_settle_us : int
        Time the analyser takes to turn and settle before ``POL`` is acknowledged, µs (× ``time_scale``); a
        ``POL`` to the state it is already in is acknowledged at once.

    Notes
    -----
    A request repeating the previous request's sequence number and bytes is not executed again: the previous
    reply is resent. This makes a host's retry after a lost reply safe, even for ``TRIGGER``.
    """

    name = FIRMWARE_NAME
    version = "1.0.0-sim"

    def __init__(self, *, n_leds: int = N_LEDS, time_scale: float = 1.0, settle_us: int = 200,
                 temperature_c: float = 25.0, temperature_limit_c: float = 70.0,
                 on_trigger: Callable[[TriggerRecord], None] | None = None, analyser: bool = False,
                 analyser_settle_us: int = 300_000):
        self.n_leds = n_leds
        self.analyser = bool(analyser)
        self.analyser_settle_us = int(analyser_settle_us)
        #: Times the analyser motor turned (a repeated or retried ``POL`` does not turn it).
        self.analyser_moves = 0
        self.time_scale = float(time_scale)
        self.settle_us = int(settle_us)
        self.temperature_c = float(temperature_c)
        self.temperature_limit_c = float(temperature_limit_c)
        self.on_trigger = on_trigger
        self.log: list[LogEntry] = []
        self.triggers: list[TriggerRecord] = []
        self.resets = 0
        self._lock = threading.RLock()
        self._handlers = {"ID": self._cmd_id, "LED": self._cmd_led, "ALLOFF": self._cmd_alloff,
                          "EXPOSE": self._cmd_expose, "TRIGGER": self._cmd_trigger, "MULTI": self._cmd_multi,
                          "STATUS": self._cmd_status,
                          "POL": self._cmd_pol}
        self._power_up()

    # -- state ---------------------------------------------------------------------------------------------
    def _power_up(self) -> None:
        self.leds: set[tuple[int, str]] = set()
        self.exposures_us = dict.fromkeys(COLOURS, DEFAULT_EXPOSURE_US)
        self.trigger_count = 0
        self.over_temperature = False
        self.analyser_state = "none"  # not turned since power-up (the firmware attaches the servo at the first POL)
        self._last: tuple[int, bytes, bytes] | None = None

    def reset(self) -> list[bytes]:
        """Power-cycle (what an Arduino does when the port is reopened): all dies off, default exposures,
        trigger counter 0, retry cache cleared. ``log`` and ``triggers`` are kept. Returns the boot event."""
        with self._lock:
            self._power_up()
            self.resets += 1
            return [encode_frame(EVENT_SEQ, "EVT", "BOOT", self.name, self.version)]

    def turn_analyser_by_hand(self, state: str) -> None:
        """Set the analyser state without a command (an operator turning it, or the simulated rig taking the
        polarisers off with ``"none"``); the next triggers record it."""
        if state not in ("none", *ANALYSER_STATES):
            raise ControllerArgumentError(f"state must be 'none', 'parallel' or 'crossed'; got {state!r}")
        with self._lock:
            self.analyser_state = state

    @property
    def lit(self) -> frozenset[tuple[int, str]]:
        """Dies lit now, as (LED index, colour)."""
        return frozenset(self.leds)

    # -- line handling -------------------------------------------------------------------------------------
    def handle_line(self, line: bytes) -> list[bytes]:
        """Process one received line; returns the lines to send (events first, then the reply)."""
        with self._lock:
            t_s = time.monotonic()
            out = self._check_temperature()
            out.append(self._reply_to(bytes(line)))
            self.log.append(LogEntry(t_s, bytes(line), tuple(out)))
            return out

    def _reply_to(self, line: bytes) -> bytes:
        try:
            frame = decode_frame(line)
        except ChecksumError:
            return _nak(_leading_seq(line), ErrorCode.CHECKSUM, "request checksum mismatch")
        except FrameError:
            return _nak(_leading_seq(line), ErrorCode.FRAME, "expected <seq> <VERB> [args] and a CRC trailer")
        if frame.seq is None or frame.seq == EVENT_SEQ:
            return _nak(None, ErrorCode.FRAME, "host seq must be 1..255")
        body = line.rstrip(b"\r\n")
        if self._last is not None and self._last[:2] == (frame.seq, body):
            return self._last[2]  # a retry: resend, do not execute twice
        handler = self._handlers.get(frame.verb)
        if handler is None:
            reply = _nak(frame.seq, ErrorCode.UNKNOWN_COMMAND, f"{frame.verb[:16]} not one of "
                         + ",".join(self._handlers))
        else:
            try:
                reply = encode_frame(frame.seq, "ACK", frame.verb, *handler(frame))
            except _Nak as nak:
                reply = _nak(frame.seq, nak.code, nak.detail)
        self._last = (frame.seq, body, reply)
        return reply

    def _check_temperature(self) -> list[bytes]:
        hot = self.temperature_c >= self.temperature_limit_c
        events = []
        if hot and self.leds:
            self.leds.clear()
            events.append(encode_frame(EVENT_SEQ, "EVT", "OVERTEMP", f"TEMP={self.temperature_c:.1f}"))
        self.over_temperature = hot
        return events

    # -- argument parsing (NAK BAD_ARGUMENT on anything odd) -----------------------------------------------
    @staticmethod
    def _nargs(frame: Frame, *allowed: int) -> None:
        if len(frame.args) not in allowed:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"{frame.verb} takes {' or '.join(map(str, allowed))} "
                       f"arguments, got {len(frame.args)}")

    def _index(self, token: str) -> int:
        if not (token.isdigit() and int(token) < self.n_leds):
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"index {token[:8]} not in 0..{self.n_leds - 1}")
        return int(token)

    @staticmethod
    def _colour(token: str) -> str:
        if token not in COLOUR_LETTERS:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"colour {token[:8]} not one of R,G,B,W")
        return COLOUR_LETTERS[token]

    def _refuse_if_hot(self) -> None:
        if self.over_temperature:
            raise _Nak(ErrorCode.OVER_TEMPERATURE, f"heat sink {self.temperature_c:.1f} C at or above "
                       f"limit {self.temperature_limit_c:.1f} C")

    # -- commands ------------------------------------------------------------------------------------------
    def _cmd_id(self, frame: Frame) -> list[str]:
        self._nargs(frame, 0)
        pol = [f"{CAPABILITY_ANALYSER}=1"] if self.analyser else []  # absent: older firmware, no analyser
        return [self.name, self.version, f"PROTO={PROTOCOL_VERSION}", f"LEDS={self.n_leds}",
                f"{CAPABILITY_MULTI}=1", *pol]

    def _cmd_led(self, frame: Frame) -> list[str]:
        self._nargs(frame, 3)
        index, colour, state = self._index(frame.args[0]), self._colour(frame.args[1]), frame.args[2]
        if state not in ("ON", "OFF"):
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"state {state[:8]} not ON or OFF")
        if state == "ON":
            self._refuse_if_hot()
            self.leds.add((index, colour))
        else:
            self.leds.discard((index, colour))
        return list(frame.args)

    def _cmd_alloff(self, frame: Frame) -> list[str]:
        self._nargs(frame, 0)
        self.leds.clear()
        return []

    def _cmd_expose(self, frame: Frame) -> list[str]:
        self._nargs(frame, 2)
        colour = self._colour(frame.args[0])
        token = frame.args[1]
        try:
            exposure_us = check_exposure_us(int(token) if token.isdigit() else token)
        except ValueError:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"microseconds {token[:10]} not an integer in range") from None
        self.exposures_us[colour] = exposure_us
        return list(frame.args)

    def _cmd_trigger(self, frame: Frame) -> list[str]:
        self._nargs(frame, 0, 1, 2)
        pulse = len(frame.args) == 2
        if pulse:
            index, colour = self._index(frame.args[0]), self._colour(frame.args[1])
            self._refuse_if_hot()
            self.leds = {(index, colour)}
            self._wait_us(self.settle_us)
        elif frame.args:
            colour = self._colour(frame.args[0])
        else:
            colours = {c for _, c in self.leds}
            if len(colours) != 1:
                raise _Nak(ErrorCode.BAD_STATE, "no die lit; send LED first or TRIGGER <idx> <colour>"
                           if not colours else "dies of several colours lit; send TRIGGER <colour>")
            colour = colours.pop()
        exposure_us = self.exposures_us[colour]
        lit, actual_us = self._expose(colour, exposure_us)
        if pulse:
            self.leds.clear()
        return [f"N={self.trigger_count}", f"C={COLOURS[colour]}", f"US={exposure_us}", f"LEDS={lit}",
                f"ACT={actual_us}"]

    def _expose(self, colour: str, exposure_us: int, drive: tuple = ()) -> tuple[str, int]:
        """One exposure with the dies lit now: count it, tell ``on_trigger``, wait; (``LEDS=`` value, ACT µs)."""
        self.trigger_count += 1
        t0 = time.monotonic()
        record = TriggerRecord(self.trigger_count, colour, exposure_us, frozenset(self.leds), t0,
                               t0 + exposure_us * 1e-6 * self.time_scale, self.analyser_state, drive)
        if self.on_trigger is not None:
            self.on_trigger(record)
        self._wait_us(exposure_us, since=t0)
        t1 = time.monotonic()
        self.triggers.append(dataclasses.replace(record, t_end_s=t1))
        return format_leds(self.leds, n_leds=self.n_leds), round((t1 - t0) * 1e6)

    def _die(self, token: str) -> tuple[tuple[int, str], int]:
        parts = token.split(":")
        if len(parts) != 3 or len(parts[0]) != 1 or len(parts[1]) != 1 or not parts[2].isdigit() \
                or len(parts[2]) > 4:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"die {token[:12]} not <idx>:<colour>:<permille>")
        die = (self._index(parts[0]), self._colour(parts[1]))
        if not 1 <= int(parts[2]) <= FULL_DRIVE:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"permille {parts[2]} not in 1..{FULL_DRIVE}")
        return die, int(parts[2])

    def _cmd_multi(self, frame: Frame) -> list[str]:
        """``MULTI <µs> <idx>:<colour>:<permille> …``: every die off, the listed dies lit at their drive for one
        exposure of ``<µs>``, then every die off (``docs/protocol.md``)."""
        if not 2 <= len(frame.args) <= 1 + MAX_MULTI_DIES:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"MULTI takes <us> and 1..{MAX_MULTI_DIES} dies "
                       f"<idx>:<colour>:<permille>, got {len(frame.args)} arguments")
        token = frame.args[0]
        try:
            exposure_us = check_exposure_us(int(token) if token.isdigit() else token)
        except ValueError:
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"microseconds {token[:10]} not an integer in range") from None
        dies: dict[tuple[int, str], int] = {}
        for token in frame.args[1:]:
            die, permille = self._die(token)
            if die in dies:
                raise _Nak(ErrorCode.BAD_ARGUMENT, f"die {token[:12]} listed twice")
            dies[die] = permille
        self._refuse_if_hot()
        self.leds = set(dies)
        self._wait_us(self.settle_us)
        echo = format_dies(dies)
        lit, actual_us = self._expose("multi", exposure_us, tuple((d, dies[d]) for d in sorted(dies)))
        self.leds.clear()
        return [f"N={self.trigger_count}", f"US={exposure_us}", f"LEDS={lit}", f"ACT={actual_us}",
                f"D={','.join(echo)}"]

    def _cmd_status(self, frame: Frame) -> list[str]:
        self._nargs(frame, 0)
        exposures = [f"{COLOURS[c]}={us}" for c, us in self.exposures_us.items()]
        return [f"LEDS={format_leds(self.leds, n_leds=self.n_leds)}", *exposures,
                f"TEMP={self.temperature_c:.1f}", f"TRIG={self.trigger_count}", f"OT={int(self.over_temperature)}",
                f"POL={ANALYSER_STATES.get(self.analyser_state, 'NONE')}"]

    def _cmd_pol(self, frame: Frame) -> list[str]:
        if not self.analyser:
            raise _Nak(ErrorCode.NOPOL, "no analyser fitted")
        self._nargs(frame, 1)
        token = frame.args[0]
        if token not in ANALYSER_STATES.values():
            raise _Nak(ErrorCode.BAD_ARGUMENT, f"state {token[:8]} not PAR or CROSS")
        state = ANALYSER_LETTERS[token]
        if state != self.analyser_state:  # already there: acknowledged at once, the motor does not move
            self.analyser_moves += 1
            self._wait_us(self.analyser_settle_us)
            self.analyser_state = state
        return [token]

    def _wait_us(self, us: int, *, since: float | None = None) -> None:
        if self.time_scale <= 0:
            return
        end = (time.monotonic() if since is None else since) + us * 1e-6 * self.time_scale
        while (left := end - time.monotonic()) > 0:
            if left > 0.002:
                time.sleep(min(left - 0.001, 0.01))  # sleep coarsely, spin the last millisecond
