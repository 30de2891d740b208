"""The LED controller's link: stop-and-wait transactions over pyserial, retries and reconnection.

Public objects
--------------
ControllerLink   base of :class:`~.led_controller.LedController`: one request, one reply carrying its sequence
                 number; lost or corrupted replies and ``NAK CHECKSUM/FRAME/BUSY`` retried with the *same* number
                 (answered from the firmware's cache, so a retried ``TRIGGER`` exposes once); a failed port
                 reopened, or a device restart (``EVT BOOT``) seen, and the controller's state restored and
                 verified before the interrupted command is resent (``recoveries`` counts both)
open_link        open a port path or pyserial URL, with an error naming it
LINK_ERRORS      the exceptions a failing port raises (pyserial, OS, termios)

What the link does not know is left to its subclass, which implements three hooks: ``_handshake(within_s)``
(identify the device after opening), ``_commanded()`` / ``_restore(state)`` (snapshot and command again what the
host had set) and ``_on_event(frame)`` (an unsolicited ``EVT`` frame).
"""

from __future__ import annotations

import collections
import threading
import time

import serial

from .errors import ConnectionLost, ControllerError, ControllerTimeout, DeviceError, ProtocolError
from .protocol import (
    MAX_LINE_BYTES,
    RETRYABLE_CODES,
    ErrorCode,
    Frame,
    FrameError,
    decode_frame,
    encode_frame,
    next_seq,
)

__all__ = ["DEFAULT_BAUDRATE", "LINK_ERRORS", "ControllerLink", "open_link"]

DEFAULT_BAUDRATE = 115_200
_POLL_S = 0.02
try:  # pyserial's POSIX backend lets termios.error (not an OSError) through when a pty or USB port vanishes
    import termios

    LINK_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # Windows
    LINK_ERRORS = (serial.SerialException, OSError)
HINT_TIMEOUT = ("check that the controller is powered and plugged in, that the firmware is running and that "
                "the baud rate is {baud}")


def open_link(port: str, baudrate: int) -> serial.SerialBase:
    """An open pyserial port for a device path or URL (:class:`ControllerError` naming it if it fails)."""
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=_POLL_S, write_timeout=1.0)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise ControllerError(f"cannot open port {port!r}: {exc}; check the device path or URL, that no other "
                              "program holds the port and (Linux) that you are in the 'dialout' group",
                              port=port) from exc


class ControllerLink:
    """Transactions, retries and reconnection over one serial port (see the module docstring for the hooks).

    Parameters
    ----------
    link : serial.SerialBase
        An open pyserial port.
    port : str
        Its path or URL, used to reconnect and in messages.
    baudrate : int
    timeout_s : float
        Time to wait for each reply, s.
    retries : int
        Resends after a timeout, a corrupted reply or ``NAK CHECKSUM/FRAME/BUSY``.
    reconnects : int
        Reopen attempts per command after the link fails.
    reconnect_timeout_s, open_timeout_s : float
        How long to try reopening the port, and to wait for the first reply after opening, s.
    busy_backoff_s : float
        Wait before resending after ``NAK BUSY``, s.
    """

    def __init__(self, link: serial.SerialBase, *, port: str, baudrate: int = DEFAULT_BAUDRATE,
                 timeout_s: float = 0.5, retries: int = 2, reconnects: int = 1, reconnect_timeout_s: float = 3.0,
                 open_timeout_s: float = 3.0, busy_backoff_s: float = 0.02):
        self._link: serial.SerialBase | None = link
        self.port, self.baudrate = port, baudrate
        self.timeout_s, self.retries, self.reconnects = float(timeout_s), int(retries), int(reconnects)
        self.reconnect_timeout_s, self.open_timeout_s = float(reconnect_timeout_s), float(open_timeout_s)
        self.busy_backoff_s = float(busy_backoff_s)
        self.events: collections.deque[Frame] = collections.deque(maxlen=100)
        self.reconnect_count = 0
        self.restart_count = 0  # device restarts (EVT BOOT) noticed during a command, state restored each time
        self._recovering = False  # in a handshake or restore: a BOOT there is the one being handled
        self._seq = 0
        self._rx = b""
        self._lock = threading.RLock()

    # -- hooks (the controller's) ----------------------------------------------------------------------------
    def _handshake(self, within_s: float | None = None) -> None:
        """Identify the device just (re)opened; raise :class:`ControllerError` if it is not the right one."""

    def _commanded(self):
        """A snapshot of what the host has commanded, for :meth:`_restore` after a reconnection."""

    def _restore(self, state) -> None:
        """Command ``state`` (from :meth:`_commanded`) again."""

    def _on_event(self, frame: Frame) -> None:
        """An unsolicited ``EVT`` frame arrived (kept in :attr:`events`)."""
        self.events.append(frame)

    # -- connection --------------------------------------------------------------------------------------------
    def reconnect(self) -> None:
        """Reopen the port, identify the controller and restore what the host had commanded."""
        with self._lock:
            self._reconnect("reconnect()")

    def close(self) -> None:
        """Close the port (dies stay as they are; the context manager switches them off first)."""
        with self._lock:
            self._close_link()

    @property
    def is_open(self) -> bool:
        return self._link is not None

    @property
    def recoveries(self) -> int:
        """Reconnections plus device restarts so far: when it changes during a command, the device lost its
        state meanwhile (restored and verified before the command was resent) and may have exposed twice."""
        return self.reconnect_count + self.restart_count

    def _reconnect(self, during: str) -> None:
        self.reconnect_count += 1
        state = self._commanded()
        self._close_link()
        deadline = time.monotonic() + self.reconnect_timeout_s
        while True:
            try:
                self._link = open_link(self.port, self.baudrate)
                self._handshake(within_s=max(deadline - time.monotonic(), self.timeout_s))
                break
            except ControllerError as exc:
                self._close_link()
                if time.monotonic() >= deadline:
                    last = str(exc).removeprefix(f"LED controller on {self.port}: ").split("; ")[0]
                    raise ConnectionLost(f"LED controller on {self.port}: link lost during {during} and not "
                                         f"back within {self.reconnect_timeout_s:.1f} s (last try: {last}); "
                                         "check the cable and power, then call reconnect()",
                                         port=self.port, command=during) from exc
                time.sleep(0.05)
        self._restore_now(state)

    def _restore_now(self, state) -> None:
        """:meth:`_restore` with restarts announced meanwhile taken as part of this recovery."""
        recovering, self._recovering = self._recovering, True
        try:
            self._restore(state)
        finally:
            self._recovering = recovering

    def _close_link(self) -> None:
        if self._link is not None:
            try:
                self._link.close()
            except LINK_ERRORS:
                pass
            self._link = None

    # -- transactions ------------------------------------------------------------------------------------------
    def _transact(self, verb: str, args: tuple, *, timeout_s: float, retries: int | None = None,
                  reconnects: int | None = None) -> Frame:
        with self._lock:
            if self._link is None:
                raise ControllerError(f"LED controller on {self.port} is closed; call LedController.open() "
                                      "again", port=self.port, command=verb)
            retries = self.retries if retries is None else retries
            reconnects_left = self.reconnects if reconnects is None else reconnects
            self._seq = next_seq(self._seq)
            seq = self._seq
            request = encode_frame(seq, verb, *args)
            text = " ".join([verb, *map(str, args)])
            where = f"LED controller on {self.port}: {text} (seq {seq})"
            attempt, problems = 0, []
            while True:
                attempt += 1
                try:
                    kind, payload = self._exchange(seq, verb, request, timeout_s)
                except LINK_ERRORS as exc:
                    problems.append(f"link failed ({exc})")
                    if reconnects_left <= 0:
                        raise ConnectionLost(f"{where}: {problems[-1]}; reconnect with controller.reconnect() "
                                             "or check the cable", port=self.port, command=text) from exc
                    reconnects_left -= 1
                    self._reconnect(text)
                    attempt -= 1  # reopening does not use up a retry
                    continue
                if kind == "restart":  # the request was lost with the device's state: restore it, then resend
                    problems.append(payload)
                    if reconnects_left <= 0:
                        raise ConnectionLost(f"{where}: {payload} and no recovery is left; call "
                                             "controller.reconnect()", port=self.port, command=text)
                    reconnects_left -= 1
                    self.restart_count += 1
                    self._restore_now(self._commanded())
                    continue
                if kind == "ack":
                    return payload
                if kind == "nak":
                    code, detail = payload
                    if code in RETRYABLE_CODES and attempt <= retries:
                        problems.append(f"NAK {code.name}")
                        if code == ErrorCode.BUSY:
                            time.sleep(self.busy_backoff_s)
                        continue
                    name = code.name if isinstance(code, ErrorCode) else "UNKNOWN_CODE"
                    raise DeviceError(f"{where} refused: NAK {int(code)} {name} {detail}".rstrip()
                                      + (f" (after {attempt} attempts)" if attempt > 1 else ""),
                                      code=code, detail=detail, port=self.port, command=text)
                problems.append(payload)
                if kind == "echo":
                    raise ProtocolError(f"{where}: {payload}", port=self.port, command=text)
                if attempt <= retries:
                    continue
                summary = f"{attempt} attempt{'s' * (attempt > 1)}: " + "; ".join(problems)
                if kind == "timeout":
                    raise ControllerTimeout(f"{where}: no valid reply after {summary}; "
                                            + HINT_TIMEOUT.format(baud=self.baudrate), port=self.port,
                                            command=text)
                raise ProtocolError(f"{where}: no valid reply after {summary}; check for electrical noise on "
                                    "the cable, a wrong baud rate or another device on this port",
                                    port=self.port, command=text)

    def _exchange(self, seq: int, verb: str, request: bytes, timeout_s: float) -> tuple[str, object]:
        """One attempt: ("ack", Frame) | ("nak", (code, detail)) | ("timeout"|"garbled"|"echo"|"restart",
        problem)."""
        self._rx = b""
        self._link.reset_input_buffer()
        self._link.write(request)
        self._link.flush()
        deadline = time.monotonic() + timeout_s
        echoed = False
        while True:
            line = self._read_line(deadline)
            if line is None:
                if echoed:
                    return "echo", ("the port echoes each request back: it is a loopback (loop://) or a terminal "
                                    "with echo, not an LED controller")
                return "timeout", f"no reply within {timeout_s:.2f} s"
            if line.rstrip(b"\r\n") == request.rstrip(b"\n"):
                echoed = True
                continue
            try:
                frame = decode_frame(line)
            except FrameError as exc:
                return "garbled", f"garbled reply ({exc})"
            if frame.verb == "EVT":
                self._on_event(frame)
                if frame.args[:1] == ("BOOT",) and not self._recovering:
                    return "restart", "the device restarted (EVT BOOT) before replying"
                continue
            if frame.verb not in ("ACK", "NAK"):
                return "garbled", f"unexpected frame {line!r} (not ACK, NAK or EVT)"
            if frame.seq != seq and not (frame.verb == "NAK" and frame.seq is None):
                continue  # a late reply to an earlier attempt or command
            if frame.verb == "ACK":
                if not frame.args or frame.args[0] != verb:
                    return "garbled", f"reply {line!r} does not acknowledge {verb}"
                return "ack", frame
            if not frame.args or not frame.args[0].isdigit():
                return "garbled", f"NAK without a numeric error code: {line!r}"
            code: ErrorCode | int = int(frame.args[0])
            code = ErrorCode(code) if code in ErrorCode._value2member_map_ else code
            return "nak", (code, " ".join(frame.args[2:]))

    def _read_line(self, deadline: float) -> bytes | None:
        while True:
            if b"\n" in self._rx:
                line, self._rx = self._rx.split(b"\n", 1)
                return line + b"\n"
            if len(self._rx) > 2 * MAX_LINE_BYTES:
                line, self._rx = self._rx, b""
                return line  # noise without newline: decode_frame rejects it
            if time.monotonic() >= deadline:
                return None
            self._rx += self._link.read(max(1, self._link.in_waiting))
