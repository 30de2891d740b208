"""Driver of the LED controller (firmware ``SKINPS-LED``) over pyserial.

Public objects
--------------
LedController      ``LedController.open(port)`` → identify, set_led, all_off, set_exposure, trigger, status,
                   set_analyser (a motorised analyser, when ``has_analyser``), multi (several dies at their own
                   drive in one exposure, when ``has_multi``)
find_controllers   probe the serial ports for controllers (auto-detection)
ControllerInfo, ControllerStatus, TriggerResult   records returned by the driver (:mod:`.records`)
ControllerError, ControllerTimeout, ProtocolError, DeviceError, ConnectionLost   its errors (:mod:`.errors`)

The protocol (``docs/protocol.md``) is stop-and-wait: one request, one reply carrying the request's sequence
number. Lost or corrupted replies and ``NAK CHECKSUM/FRAME/BUSY`` are retried with the *same* sequence number,
which the firmware recognises and answers from its cache without executing the command again, so retrying even
``TRIGGER`` exposes once (:mod:`.led_link`, the driver's base class). A lost link is reopened, the controller
identified again and the exposures and lit dies (and the analyser state) the host had commanded are restored
before the interrupted command is resent: what to restore is this module's part.
"""

from __future__ import annotations

import time

from serial.tools import list_ports

from .errors import (
    ConnectionLost,
    ControllerArgumentError,
    ControllerError,
    ControllerTimeout,
    DeviceError,
    ProtocolError,
)
from .led_link import DEFAULT_BAUDRATE, HINT_TIMEOUT, ControllerLink, open_link
from .protocol import (
    ANALYSER_LETTERS,
    ANALYSER_STATES,
    CAPABILITY_ANALYSER,
    CAPABILITY_MULTI,
    COLOUR_LETTERS,
    COLOURS,
    FIRMWARE_NAME,
    MAX_ANALYSER_SETTLE_S,
    MAX_EXPOSURE_US,
    PROTOCOL_VERSION,
    Frame,
    check_analyser_state,
    check_colour,
    check_dies,
    check_exposure_us,
    format_dies,
    check_index,
    parse_dies,
    parse_fields,
    parse_leds,
)
from .records import ControllerInfo, ControllerStatus, TriggerResult

__all__ = [
    "DEFAULT_BAUDRATE",
    "KNOWN_USB_VIDS",
    "ConnectionLost",
    "ControllerError",
    "ControllerInfo",
    "ControllerStatus",
    "ControllerTimeout",
    "DeviceError",
    "LedController",
    "ProtocolError",
    "TriggerResult",
    "find_controllers",
]

#: USB vendor IDs of boards that usually carry the firmware; auto-detection probes these ports first.
KNOWN_USB_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino", 0x1A86: "WCH CH340", 0x0403: "FTDI",
                  0x10C4: "Silicon Labs CP210x", 0x16C0: "Teensy", 0x2E8A: "Raspberry Pi", 0x239A: "Adafruit"}


class LedController(ControllerLink):
    """A connected LED controller; create it with :meth:`open`, use it as a context manager.

    Parameters
    ----------
    link : serial.SerialBase
        An open pyserial port (:meth:`open` makes one from a path or URL).
    port : str
        Its path or URL, used to reconnect and in messages.
    timeout_s : float
        Time to wait for each reply, s (``TRIGGER`` adds the exposure time).
    retries : int
        Resends after a timeout, a corrupted reply or ``NAK CHECKSUM/FRAME/BUSY``.
    reconnects : int
        Reopen attempts per command after the link fails.
    reconnect_timeout_s, open_timeout_s : float
        How long to try reopening the port, and to wait for the first ``ID`` reply (boards that reset on open
        need about 2 s), s.
    busy_backoff_s : float
        Wait before resending after ``NAK BUSY``, s.
    """

    def __init__(self, link, *, port: str, baudrate: int = DEFAULT_BAUDRATE,
                 timeout_s: float = 0.5, retries: int = 2, reconnects: int = 1, reconnect_timeout_s: float = 3.0,
                 open_timeout_s: float = 3.0, busy_backoff_s: float = 0.02):
        super().__init__(link, port=port, baudrate=baudrate, timeout_s=timeout_s, retries=retries,
                         reconnects=reconnects, reconnect_timeout_s=reconnect_timeout_s,
                         open_timeout_s=open_timeout_s, busy_backoff_s=busy_backoff_s)
        self.info: ControllerInfo | None = None
        self._exposures: dict[str, int] = {}  # commanded by the host (restored after a reconnection)
        self._device_exposures: dict[str, int] = {}  # last known on the device (for TRIGGER's timeout)
        self._leds: set[tuple[int, str]] = set()
        self._analyser: str | None = None  # commanded by the host (restored after a reconnection)
        self._restore_pending = False  # the device restarted (EVT BOOT): restore before the next command

    @classmethod
    def open(cls, port: str | None = None, **options) -> LedController:
        """Open ``port`` (device path or pyserial URL: ``"/dev/ttyACM0"``, ``"COM3"``, ``"socket://host:p"``,
        ``"loop://"``) or, if ``None``, the first serial port whose device answers ``ID`` as ``SKINPS-LED``.
        ``options`` are the constructor's keyword arguments. Raises :class:`ControllerError` if nothing answers.
        """
        if port is None:
            return _autodetect(**options)
        controller = cls(open_link(port, options.get("baudrate", DEFAULT_BAUDRATE)), port=port, **options)
        try:
            controller._handshake()
        except BaseException:
            controller._close_link()
            raise
        return controller

    # -- commands ------------------------------------------------------------------------------------------
    def identify(self) -> ControllerInfo:
        """``ID``: firmware name and version, protocol version, number of LEDs."""
        self.info = self._info_from(self.command("ID"))
        return self.info

    def _info_from(self, frame: Frame) -> ControllerInfo:
        name, version, *rest = (*frame.args[1:], "?", "?")
        fields = parse_fields(rest)
        proto = int(fields["PROTO"]) if fields.get("PROTO", "").isdigit() else 0
        n_leds = int(fields["LEDS"]) if fields.get("LEDS", "").isdigit() else 4
        return ControllerInfo(self.port, name, version, proto, n_leds, fields.get(CAPABILITY_ANALYSER) == "1",
                              fields.get(CAPABILITY_MULTI) == "1")

    @property
    def has_multi(self) -> bool:
        """True when the controller said ``MULTI=1`` in its ``ID`` reply (it can light several dies, each at its
        own drive, in one exposure)."""
        return self.info is not None and self.info.multi

    def multi(self, exposure_us: int, dies) -> TriggerResult:
        """``MULTI``: switch every die off, light ``dies`` (``{(index, colour): permille}``, drive 1 … 1000 ‰ of
        full) for one exposure of ``exposure_us``, then every die off; returns when it is done.

        The reply is checked against the request: the dies lit (``LEDS=``), their drives (``D=``) and the
        exposure (``US=``) must be what was asked, else :class:`ProtocolError` (a frame of other lights must
        never be saved as this one).

        Raises
        ------
        ControllerArgumentError
            Bad exposure or dies (nothing is sent).
        ControllerError
            The controller has no ``MULTI`` (:attr:`has_multi` False; nothing is sent).
        DeviceError
            The device refused (e.g. ``NAK 6`` over temperature).
        """
        exposure_us = check_exposure_us(exposure_us)
        dies = check_dies(dies, n_leds=self.info.n_leds if self.info else 4)
        if not self.has_multi:
            who = f"{self.info.name} {self.info.version}" if self.info else "unidentified"
            raise ControllerError(f"LED controller on {self.port} ({who}) has no MULTI command (its ID reply has "
                                  f"no {CAPABILITY_MULTI}=1): flash the current firmware/skinps_led to capture "
                                  "multiplexed frames", port=self.port, command="MULTI")
        t_sent = time.monotonic()
        frame = self.command("MULTI", exposure_us, *format_dies(dies),
                             timeout_s=self.timeout_s + exposure_us * 1e-6)
        t_done = time.monotonic()
        self._leds.clear()
        fields = parse_fields(frame.args[1:])
        try:
            result = TriggerResult(int(fields["N"]), "multi", int(fields["US"]),
                                   int(fields["ACT"]) if "ACT" in fields else None, parse_leds(fields["LEDS"]),
                                   t_sent, t_done, parse_dies(fields["D"]))
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"LED controller on {self.port}: MULTI reply {frame} lacks a valid field "
                                f"({exc!r})", port=self.port, command="MULTI") from exc
        wrong = []
        if result.leds != frozenset(dies):
            wrong.append(f"lit dies {sorted(result.leds)} (asked {sorted(dies)})")
        if result.drive != dies:
            wrong.append(f"drives {format_dies(result.drive)} (asked {format_dies(dies)})")
        if result.exposure_us != exposure_us:
            wrong.append(f"a {result.exposure_us} µs exposure (asked {exposure_us} µs)")
        if wrong:
            raise ProtocolError(f"LED controller on {self.port}: MULTI reply reports {'; '.join(wrong)}",
                                port=self.port, command="MULTI")
        return result

    @property
    def has_analyser(self) -> bool:
        """True when the controller said ``POL=1`` in its ``ID`` reply (a motorised analyser is fitted)."""
        return self.info is not None and self.info.analyser

    def set_analyser(self, state: str) -> None:
        """``POL``: turn the motorised analyser to ``"parallel"`` or ``"crossed"``; returns once it has settled.

        Raises
        ------
        ControllerArgumentError
            ``state`` is not ``"parallel"``/``"crossed"`` (nothing is sent).
        ControllerError
            The controller has no analyser (:attr:`has_analyser` False; nothing is sent).
        DeviceError
            The device refused (``NAK 8 NOPOL`` if it has none after all).
        """
        state = check_analyser_state(state)
        if not self.has_analyser:
            who = f"{self.info.name} {self.info.version}" if self.info else "unidentified"
            raise ControllerError(f"LED controller on {self.port} ({who}) has no motorised analyser (its ID reply "
                                  f"has no {CAPABILITY_ANALYSER}=1): turn the analyser by hand, or fit a servo and "
                                  "build the firmware with HAVE_ANALYSER 1 (docs/capture.md)", port=self.port,
                                  command=f"POL {ANALYSER_STATES[state]}")
        # the target is recorded before sending: a reconnection during this POL restores the new state (one turn),
        # not the old one followed by the resend (two extra turns)
        self._analyser = state
        self.command("POL", ANALYSER_STATES[state], timeout_s=self.timeout_s + MAX_ANALYSER_SETTLE_S)

    @property
    def analyser(self) -> str | None:
        """Analyser state the host has commanded (None: never commanded)."""
        return self._analyser

    def set_led(self, index: int, colour: str, on: bool = True) -> None:
        """``LED``: switch die ``colour`` (``"red"``, ``"green"``, ``"blue"``, ``"white"``) of LED ``index``."""
        n = self.info.n_leds if self.info else 4
        index, colour = check_index(index, n_leds=n), check_colour(colour)
        self.command("LED", index, COLOURS[colour], "ON" if on else "OFF")
        (self._leds.add if on else self._leds.discard)((index, colour))

    def all_off(self) -> None:
        """``ALLOFF``: switch every die off."""
        self.command("ALLOFF")
        self._leds.clear()

    def set_exposure(self, colour: str, exposure_us: int) -> None:
        """``EXPOSE``: camera integration time for ``colour`` in integer µs (1 … 2 000 000)."""
        colour, exposure_us = check_colour(colour), check_exposure_us(exposure_us)
        self.command("EXPOSE", COLOURS[colour], exposure_us)
        self._exposures[colour] = self._device_exposures[colour] = exposure_us

    def trigger(self, index: int | None = None, colour: str | None = None) -> TriggerResult:
        """``TRIGGER``: hold the camera trigger for the colour's exposure time; returns when it is done.

        ``trigger()`` uses the lit dies (all of one colour); ``trigger(colour=c)`` exposes with ``c``'s time and
        the dies as they are (none lit: a dark frame); ``trigger(index, colour)`` lights only that die for the
        exposure, waits the firmware's settling time first and leaves every die off afterwards.
        """
        args: tuple = ()
        if index is not None:
            if colour is None:
                raise ControllerArgumentError("colour must be given with index (trigger(index, colour)); "
                                              "got colour=None")
            args = (check_index(index, n_leds=self.info.n_leds if self.info else 4), COLOURS[check_colour(colour)])
        elif colour is not None:
            args = (COLOURS[check_colour(colour)],)
        colours = {check_colour(colour)} if colour else {c for _, c in self._leds}
        # wait for the exposure the device will use; if the host never set it, allow the longest possible one
        exposure_s = max((self._device_exposures.get(c, MAX_EXPOSURE_US) for c in colours),
                         default=MAX_EXPOSURE_US) * 1e-6
        t_sent = time.monotonic()
        frame = self.command("TRIGGER", *args, timeout_s=self.timeout_s + exposure_s)
        t_done = time.monotonic()
        if index is not None:
            self._leds.clear()
        fields = parse_fields(frame.args[1:])
        try:
            return TriggerResult(int(fields["N"]), COLOUR_LETTERS[fields["C"]], int(fields["US"]),
                                 int(fields["ACT"]) if "ACT" in fields else None, parse_leds(fields.get("LEDS", "")),
                                 t_sent, t_done)
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"LED controller on {self.port}: TRIGGER reply {frame} lacks a valid field "
                                f"({exc!r})", port=self.port, command="TRIGGER") from exc

    def status(self) -> ControllerStatus:
        """``STATUS``: lit dies, exposures, temperature, trigger counter, over-temperature flag."""
        return self._status_from(self.command("STATUS"))

    def _status_from(self, frame: Frame) -> ControllerStatus:
        fields = parse_fields(frame.args[1:])
        try:
            status = ControllerStatus(parse_leds(fields["LEDS"]),
                                      {c: int(fields[letter]) for c, letter in COLOURS.items()},
                                      float(fields["TEMP"]), int(fields["TRIG"]), fields.get("OT") == "1",
                                      ANALYSER_LETTERS.get(fields.get("POL", "NONE"), "none"))
            self._device_exposures.update(status.exposures_us)
            return status
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"LED controller on {self.port}: STATUS reply {frame} lacks a valid field "
                                f"({exc!r})", port=self.port, command="STATUS") from exc

    @property
    def leds(self) -> frozenset[tuple[int, str]]:
        """Dies the host has switched on (and not off), as (index, colour)."""
        return frozenset(self._leds)

    @property
    def exposures_us(self) -> dict[str, int]:
        """Exposure times the host has set, colour → µs."""
        return dict(self._exposures)

    # -- context manager ---------------------------------------------------------------------------------
    def __enter__(self) -> LedController:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self._link is not None:
                self.all_off()
        except ControllerError:
            pass
        finally:
            self.close()

    def __repr__(self) -> str:
        who = f"{self.info.name} {self.info.version}" if self.info else "unidentified"
        return f"<LedController {self.port} {who}{'' if self.is_open else ' closed'}>"

    # -- transactions (ControllerLink does the exchange) ------------------------------------------------
    def command(self, verb: str, *args: object, timeout_s: float | None = None) -> Frame:
        """Send one request and return its ``ACK`` frame (``args[0]`` is the verb), retrying and reconnecting
        as configured. Raises :class:`ControllerTimeout`, :class:`ProtocolError`, :class:`DeviceError` or
        :class:`ConnectionLost`."""
        with self._lock:
            if self._restore_pending and self._link is not None:
                self._restore(self._commanded())
            return self._transact(verb, args, timeout_s=self.timeout_s if timeout_s is None else timeout_s)

    # -- the link's hooks: identify, snapshot and restore the commanded state, events ----------------------
    def _on_event(self, frame: Frame) -> None:
        super()._on_event(frame)
        if frame.args[:1] == ("OVERTEMP",):
            self._leds.clear()  # the firmware switched every die off
        elif frame.args[:1] == ("BOOT",):
            self._restore_pending = True  # it restarted: exposures are back to defaults, dies off

    def _handshake(self, within_s: float | None = None) -> None:
        recovering, self._recovering = self._recovering, True  # the BOOT of a board that resets on open is expected
        try:
            self._identify_device(within_s)
        finally:
            self._recovering = recovering

    def _identify_device(self, within_s: float | None) -> None:
        within_s = self.open_timeout_s if within_s is None else min(within_s, self.open_timeout_s)
        deadline = time.monotonic() + within_s
        while True:
            try:  # resend ID until the board has booted (many reset when the port opens)
                frame = self._transact("ID", (), timeout_s=self.timeout_s, retries=0, reconnects=0)
                break
            except (ControllerTimeout, DeviceError) as exc:
                if time.monotonic() >= deadline:
                    last = "" if isinstance(exc, ControllerTimeout) else f" (last reply: NAK {exc.detail})"
                    raise ControllerTimeout(f"LED controller on {self.port}: no answer to ID within "
                                            f"{within_s:.1f} s{last}; " + HINT_TIMEOUT.format(baud=self.baudrate)
                                            + " (boards that reset on open may need a larger open_timeout_s)",
                                            port=self.port, command="ID") from exc
        info = self._info_from(frame)
        if info.name != FIRMWARE_NAME or info.protocol != PROTOCOL_VERSION:
            raise ControllerError(f"device on {self.port} identifies as {info.name!r} {info.version} protocol "
                                  f"{info.protocol}; expected {FIRMWARE_NAME!r} protocol {PROTOCOL_VERSION} "
                                  "(flash firmware/skinps_led or choose another port)", port=self.port,
                                  command="ID")
        self.info = info
        try:  # learn the device's exposure times, which bound how long a TRIGGER may take
            self._status_from(self._transact("STATUS", (), timeout_s=self.timeout_s, reconnects=0))
        except ControllerError:
            self._device_exposures.clear()

    def _commanded(self) -> tuple[dict[str, int], set[tuple[int, str]], str | None]:
        """Exposures, lit dies and analyser state the host has commanded (a copy)."""
        return dict(self._exposures), set(self._leds), self._analyser

    def restore_state(self) -> None:
        """Command again, and verify, every state the host has commanded (exposure per colour, lit dies,
        analyser): for a caller that saw the device restart unannounced (a ``TRIGGER`` reply with a default
        exposure or a counter back at 1). Raises :class:`ControllerError` if ``STATUS`` then disagrees."""
        with self._lock:
            self._restore_now(self._commanded())

    def _restore(self, state: tuple[dict[str, int], set[tuple[int, str]], str | None]) -> None:
        """Command the exposures, lit dies and analyser state again (after a reconnection or a restart), then
        check them with ``STATUS``: a restore that did not take is an error, never a capture with defaults."""
        exposures, leds, analyser = state
        self._restore_pending = False
        once = {"timeout_s": self.timeout_s, "reconnects": 0}
        turn = analyser is not None and self.has_analyser
        if turn:
            self._transact("POL", (ANALYSER_STATES[analyser],), timeout_s=self.timeout_s + MAX_ANALYSER_SETTLE_S,
                           reconnects=0)
        if not exposures and not leds and not turn:
            return
        for colour, exposure_us in exposures.items():
            self._transact("EXPOSE", (COLOURS[colour], exposure_us), **once)
        self._transact("ALLOFF", (), **once)
        for index, colour in sorted(leds):
            self._transact("LED", (index, COLOURS[colour], "ON"), **once)
        status = self._status_from(self._transact("STATUS", (), **once))
        wrong = [f"{c} exposure {status.exposures_us.get(c)} µs (commanded {us})" for c, us in exposures.items()
                 if status.exposures_us.get(c) != us]
        if status.leds != frozenset(leds):
            wrong.append(f"lit dies {sorted(status.leds)} (commanded {sorted(leds)})")
        if turn and status.analyser not in ("none", analyser):  # "none": a firmware that does not report it
            wrong.append(f"analyser {status.analyser} (commanded {analyser})")
        if wrong:
            raise ControllerError(f"LED controller on {self.port}: state not re-established after a restart or "
                                  f"reconnection: {'; '.join(wrong)}", port=self.port, command="STATUS")


def _candidates() -> list[str]:
    ports = sorted(list_ports.comports(), key=lambda p: (p.vid not in KNOWN_USB_VIDS, p.device))
    return [p.device for p in ports]


def find_controllers(**options) -> list[ControllerInfo]:
    """Probe every serial port (known USB vendors first) and return the controllers that answer ``ID``.

    ``options`` are :class:`LedController` keyword arguments (e.g. ``open_timeout_s=2.5`` for boards that
    reset when opened). Ports that fail to open or answer are skipped.
    """
    found = []
    for device in _candidates():
        try:
            with LedController.open(device, **options) as controller:
                found.append(controller.info)
        except ControllerError:
            continue
    return found


def _autodetect(**options) -> LedController:
    tried = []
    for device in _candidates():
        try:
            return LedController.open(device, **options)
        except ControllerError as exc:
            tried.append(f"{device}: {str(exc).split(';')[0]}")
    if not tried:
        raise ControllerError("no serial ports found for auto-detection; plug the controller in or pass "
                              "port= (e.g. '/dev/ttyACM0', 'COM3')")
    raise ControllerError(f"no {FIRMWARE_NAME} controller found on {len(tried)} port(s): " + " | ".join(tried)
                          + "; pass port= explicitly")
