"""The LED controller's line protocol: pure encoding, decoding and checksum (no I/O).

Public objects
--------------
encode_frame, decode_frame   one frame ``<seq> <VERB> <args…>*<CRC>\\n`` ↔ :class:`Frame`
crc8                         CRC-8/SMBUS (polynomial 0x07, init 0x00) of the frame body
Frame                        a decoded frame (seq, verb, args)
ErrorCode                    NAK error codes; ``RETRYABLE_CODES`` the ones a host may retry
FrameError, ChecksumError    raised by :func:`decode_frame` (``ValueError`` subclasses)
COLOURS, COLOUR_LETTERS      die colours of the LZC-A0MD40 and their one-letter protocol names
check_index, check_colour, check_exposure_us   argument validators shared by host and simulator
                             (raise :class:`~.errors.ControllerArgumentError`, a ``ValueError``)
ANALYSER_STATES, check_analyser_state   the motorised analyser's ``POL`` states (``PAR``/``CROSS``) and their
                             validator; ``CAPABILITY_ANALYSER`` the ``ID`` token announcing one (``POL=1``)
format_leds, parse_leds      the ``LEDS=`` field (one hex nibble per LED) ↔ set of lit (index, colour)
format_dies, parse_dies      ``MULTI``'s dies ``<idx>:<colour>:<permille>`` (request tokens, reply ``D=`` field) ↔
                             {(index, colour): permille}; ``check_dies`` their validator, ``CAPABILITY_MULTI``
                             the ``ID`` token announcing ``MULTI`` (``MULTI=1``), ``MAX_MULTI_DIES``, ``FULL_DRIVE``
parse_fields, format_fields  ``KEY=value`` tokens ↔ dict

The protocol is specified in ``docs/protocol.md``; the firmware (``firmware/skinps_led``), the driver
(:mod:`.led_controller`) and the simulator (:mod:`.simulator`) implement it. Hardware (thesis §4.5.1): four
LedEngin LZC-A0MD40 emitters with individually addressable red (625 nm), green (523 nm), blue (462 nm) and white
dies; a microcontroller switches each die and sets the camera's integration time per colour.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from ..errors import SkinpsError
from .errors import ControllerArgumentError

__all__ = [
    "ANALYSER_LETTERS",
    "ANALYSER_STATES",
    "CAPABILITY_ANALYSER",
    "CAPABILITY_MULTI",
    "FULL_DRIVE",
    "MAX_MULTI_DIES",
    "COLOURS",
    "COLOUR_LETTERS",
    "DIE_WAVELENGTH_NM",
    "EVENT_SEQ",
    "FIRMWARE_NAME",
    "MAX_EXPOSURE_US",
    "MAX_LINE_BYTES",
    "MIN_EXPOSURE_US",
    "N_LEDS",
    "PROTOCOL_VERSION",
    "REQUEST_VERBS",
    "RETRYABLE_CODES",
    "ChecksumError",
    "ErrorCode",
    "Frame",
    "FrameError",
    "MAX_ANALYSER_SETTLE_S",
    "check_analyser_state",
    "check_colour",
    "check_dies",
    "check_exposure_us",
    "check_index",
    "crc8",
    "decode_frame",
    "encode_frame",
    "format_dies",
    "format_fields",
    "format_leds",
    "next_seq",
    "parse_dies",
    "parse_fields",
    "parse_leds",
]

#: Name the firmware reports in its ``ID`` reply; the driver's auto-detection looks for it.
FIRMWARE_NAME = "SKINPS-LED"
#: Protocol major version (``PROTO=`` in the ``ID`` reply); the driver refuses other majors.
PROTOCOL_VERSION = 1
#: Number of RGBW emitters on the rig (thesis §4.5.1).
N_LEDS = 4
#: Die colours in the project's channel names (``acquisition.CHANNELS``) → one-letter protocol names.
COLOURS = {"red": "R", "green": "G", "blue": "B", "white": "W"}
#: One-letter protocol names → colour names.
COLOUR_LETTERS = {letter: name for name, letter in COLOURS.items()}
#: Dominant wavelength of each die of the LZC-A0MD40 in nm (thesis §4.5.1); white is broadband.
DIE_WAVELENGTH_NM = {"red": 625, "green": 523, "blue": 462, "white": None}
#: Bit of each colour in an LED's nibble of the ``LEDS=`` field.
_COLOUR_BITS = {"red": 1, "green": 2, "blue": 4, "white": 8}
#: Exposure (camera integration) time limits in µs, inclusive.
MIN_EXPOSURE_US = 1
MAX_EXPOSURE_US = 2_000_000
#: Longest frame in bytes including the checksum and ``\n``; longer lines are rejected.
MAX_LINE_BYTES = 128
#: Sequence number of unsolicited device frames (``EVT``); host requests use 1…255.
EVENT_SEQ = 0
_MAX_SEQ = 255
#: Commands a host may send.
REQUEST_VERBS = ("ID", "LED", "ALLOFF", "EXPOSE", "TRIGGER", "MULTI", "STATUS", "POL")
#: ``ID`` capability key of the ``MULTI`` command (several dies, each at its own drive, in one exposure).
CAPABILITY_MULTI = "MULTI"
#: Most dies one ``MULTI`` lights (request and reply stay within ``MAX_LINE_BYTES``).
MAX_MULTI_DIES = 6
#: Full drive of a die in ``MULTI``, per mille (1 … 1000).
FULL_DRIVE = 1000
#: Analyser states in the project's names (``acquisition.POLARISER_STATES`` minus ``"none"``) → ``POL`` argument.
ANALYSER_STATES = {"parallel": "PAR", "crossed": "CROSS"}
#: ``POL``/``STATUS`` tokens → analyser state; ``NONE`` in ``STATUS``: no analyser, or not turned since power-up.
ANALYSER_LETTERS = {**{letter: name for name, letter in ANALYSER_STATES.items()}, "NONE": "none"}
#: ``ID`` capability key of a motorised analyser: ``POL=1`` fitted; ``POL=0`` or no token (older firmware): none.
CAPABILITY_ANALYSER = "POL"
#: Longest time a device may take to turn and settle the analyser before it replies to ``POL``, s (the host
#: waits its reply timeout plus this).
MAX_ANALYSER_SETTLE_S = 2.0


class ErrorCode(enum.IntEnum):
    """Error codes carried by ``NAK`` replies (``<seq> NAK <code> <NAME> [detail…]``)."""

    CHECKSUM = 1          #: the request's checksum did not match (line noise); safe to resend
    FRAME = 2             #: malformed request: no ``*``, too long, non-ASCII, bad sequence number
    UNKNOWN_COMMAND = 3   #: the verb is not one of ``REQUEST_VERBS``
    BAD_ARGUMENT = 4      #: wrong number or value of arguments (index, colour, state, microseconds)
    BUSY = 5              #: a trigger is in progress; resend when it is done
    OVER_TEMPERATURE = 6  #: heat sink above its limit; LEDs are kept off until it cools
    BAD_STATE = 7         #: the command does not apply now (e.g. ``TRIGGER`` with no die lit)
    NOPOL = 8             #: ``POL`` sent to a controller without a motorised analyser


#: Codes after which resending the same request is safe and useful.
RETRYABLE_CODES = frozenset({ErrorCode.CHECKSUM, ErrorCode.FRAME, ErrorCode.BUSY})


class FrameError(SkinpsError, ValueError):
    """A line is not a well-formed frame; the message says which part and shows the line."""


class ChecksumError(FrameError):
    """A line is well formed but its checksum does not match its body."""


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Parameters
    ----------
    seq : int or None
        Sequence number 0…255 (0: unsolicited device event); ``None`` for ``?`` (a NAK whose request's sequence
        number could not be read).
    verb : str
        ``ID``, ``LED``, … for requests; ``ACK``, ``NAK`` or ``EVT`` for device frames.
    args : tuple of str
        The remaining space-separated tokens.
    """

    seq: int | None
    verb: str
    args: tuple[str, ...] = ()


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS of ``data``: polynomial x⁸ + x² + x + 1 (0x07), init 0x00, no reflection, no final XOR.

    The check value (CRC of ``b"123456789"``) is 0xF4. It detects every single-bit and single-byte error and
    every burst up to 8 bits, which an XOR checksum does not.
    """
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _check_token(token: str) -> str:
    if not token or not token.isascii() or not token.isprintable() or " " in token or "*" in token:
        raise FrameError(f"frame token must be non-empty printable ASCII without spaces or '*'; got {token!r}")
    return token


def encode_frame(seq: int | None, verb: str, *args: object) -> bytes:
    """Encode one frame as ``<seq> <VERB> <args…>*<CRC>\\n`` (CRC as two upper-case hex digits).

    Parameters
    ----------
    seq : int or None
        0…255; ``None`` writes ``?`` (only device NAKs use it).
    verb : str
        Command or reply verb; arguments are converted with ``str``.

    Returns
    -------
    bytes
        ASCII line ending in ``\\n``, at most ``MAX_LINE_BYTES`` long.
    """
    if seq is not None and not (isinstance(seq, int) and 0 <= seq <= _MAX_SEQ):
        raise FrameError(f"seq must be an int in 0…{_MAX_SEQ} or None; got {seq!r}")
    tokens = ["?" if seq is None else str(seq), _check_token(verb)] + [_check_token(str(a)) for a in args]
    body = " ".join(tokens).encode("ascii")
    line = body + b"*%02X\n" % crc8(body)
    if len(line) > MAX_LINE_BYTES:
        raise FrameError(f"frame is {len(line)} bytes, longer than MAX_LINE_BYTES={MAX_LINE_BYTES}: {line!r}")
    return line


def decode_frame(line: bytes) -> Frame:
    """Decode one line (with or without its ``\\n`` or ``\\r\\n``) into a :class:`Frame`.

    Raises
    ------
    ChecksumError
        The body is intact in form but its CRC differs from the transmitted one.
    FrameError
        Anything else: too long, non-ASCII, no ``*CC`` trailer, bad sequence number, empty verb.
    """
    raw = bytes(line)
    if len(raw) > MAX_LINE_BYTES:
        raise FrameError(f"line is {len(raw)} bytes, longer than MAX_LINE_BYTES={MAX_LINE_BYTES}: {raw[:40]!r}…")
    stripped = raw.rstrip(b"\r\n")
    if not stripped.isascii():
        raise FrameError(f"line contains non-ASCII bytes: {raw!r}")
    body, star, cc = stripped.rpartition(b"*")
    if not star or len(cc) != 2:
        raise FrameError(f"line has no '*CC' checksum trailer: {raw!r}")
    try:
        sent = int(cc, 16)
    except ValueError:
        raise FrameError(f"checksum {cc!r} is not two hex digits: {raw!r}") from None
    if crc8(body) != sent:
        raise ChecksumError(f"checksum mismatch: line says {sent:02X}, body gives {crc8(body):02X}: {raw!r}")
    text = body.decode("ascii")
    tokens = text.split(" ")
    if len(tokens) < 2 or any(not t or not t.isprintable() or "*" in t for t in tokens):
        raise FrameError(f"frame body must be '<seq> <VERB> [args…]' with single spaces: {raw!r}")
    seq_token, verb, *args = tokens
    if seq_token == "?":
        seq = None
    elif seq_token.isdigit() and int(seq_token) <= _MAX_SEQ:
        seq = int(seq_token)
    else:
        raise FrameError(f"sequence number must be 0…{_MAX_SEQ} or '?'; got {seq_token!r} in {raw!r}")
    return Frame(seq, verb, tuple(args))


def next_seq(seq: int) -> int:
    """The host's sequence number after ``seq``: 1, 2, …, 255, 1, … (0 is reserved for device events)."""
    return seq % _MAX_SEQ + 1


def check_index(index: object, *, n_leds: int = N_LEDS) -> int:
    """Validate an LED index (0 … n_leds − 1); raises :class:`~.errors.ControllerArgumentError`."""
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n_leds:
        raise ControllerArgumentError(f"index must be an int in 0…{n_leds - 1} (the LED number); got {index!r}")
    return index


def check_colour(colour: object) -> str:
    """Validate a die colour; accepts ``"red"``… or the letters ``"R"``…; returns the colour name."""
    if isinstance(colour, str):
        name = COLOUR_LETTERS.get(colour.upper(), colour.lower())
        if name in COLOURS:
            return name
    raise ControllerArgumentError(f"colour must be one of {sorted(COLOURS)} (or {sorted(COLOUR_LETTERS)}); "
                                  f"got {colour!r}")


def check_exposure_us(exposure_us: object) -> int:
    """Validate an exposure time in integer µs within ``MIN_EXPOSURE_US … MAX_EXPOSURE_US``."""
    if (isinstance(exposure_us, bool) or not isinstance(exposure_us, int)
            or not MIN_EXPOSURE_US <= exposure_us <= MAX_EXPOSURE_US):
        raise ControllerArgumentError(f"exposure_us must be an int in {MIN_EXPOSURE_US}…{MAX_EXPOSURE_US} µs; "
                                      f"got {exposure_us!r} (round a float with int(round(x)))")
    return exposure_us


def check_analyser_state(state: object) -> str:
    """Validate an analyser state for ``POL``: ``"parallel"``/``"crossed"`` (or ``"PAR"``/``"CROSS"``, any case);
    returns the state name. ``"none"`` is refused: a fitted analyser is always parallel or crossed."""
    if isinstance(state, str):
        name = ANALYSER_LETTERS.get(state.upper(), state.lower())
        if name in ANALYSER_STATES:
            return name
    raise ControllerArgumentError(f"analyser state must be one of {sorted(ANALYSER_STATES)} (or "
                                  f"{sorted(ANALYSER_STATES.values())}); got {state!r}")


def format_leds(lit: Iterable[tuple[int, str]], *, n_leds: int = N_LEDS) -> str:
    """Encode the lit dies as the ``LEDS=`` value: one hex nibble per LED 0…n−1 (bit 0 red, 1 green, 2 blue,
    3 white), e.g. ``{(0, "red"), (2, "blue")}`` → ``"1040"``."""
    nibbles = [0] * n_leds
    for index, colour in lit:
        nibbles[check_index(index, n_leds=n_leds)] |= _COLOUR_BITS[check_colour(colour)]
    return "".join(f"{n:X}" for n in nibbles)


def parse_leds(value: str) -> frozenset[tuple[int, str]]:
    """Inverse of :func:`format_leds`; raises :class:`FrameError` (a ``ValueError``) for anything but hex digits."""
    try:
        nibbles = [int(ch, 16) for ch in value]
    except ValueError:
        raise FrameError(f"LEDS field must be hex digits, one per LED; got {value!r}") from None
    return frozenset((i, c) for i, n in enumerate(nibbles) for c, bit in _COLOUR_BITS.items() if n & bit)


def parse_fields(args: Iterable[str]) -> dict[str, str]:
    """``("LEDS=1000", "TEMP=31.5")`` → ``{"LEDS": "1000", "TEMP": "31.5"}``; tokens without ``=`` are skipped."""
    return dict(a.split("=", 1) for a in args if "=" in a)


def format_fields(fields: Mapping[str, object]) -> list[str]:
    """Inverse of :func:`parse_fields`."""
    return [f"{k}={v}" for k, v in fields.items()]


def check_dies(dies: Mapping, *, n_leds: int = N_LEDS) -> dict[tuple[int, str], int]:
    """Validate ``MULTI``'s dies ``{(index, colour): permille}`` (1 … ``MAX_MULTI_DIES`` dies, drive 1 … 1000 ‰);
    returns them with colour names. Raises :class:`~.errors.ControllerArgumentError`."""
    if not isinstance(dies, Mapping) or not 1 <= len(dies) <= MAX_MULTI_DIES:
        raise ControllerArgumentError(f"dies must map 1…{MAX_MULTI_DIES} (index, colour) pairs to a drive in "
                                      f"1…{FULL_DRIVE} ‰; got {dies!r}")
    out: dict[tuple[int, str], int] = {}
    for key, permille in dies.items():
        if not (isinstance(key, tuple) and len(key) == 2):
            raise ControllerArgumentError(f"dies keys must be (index, colour) pairs; got {key!r}")
        die = (check_index(key[0], n_leds=n_leds), check_colour(key[1]))
        if (isinstance(permille, bool) or not isinstance(permille, int) or not 1 <= permille <= FULL_DRIVE):
            raise ControllerArgumentError(f"drive of LED {die[0]} {die[1]} must be an int in 1…{FULL_DRIVE} ‰; got "
                                          f"{permille!r}")
        if die in out:
            raise ControllerArgumentError(f"LED {die[0]} {die[1]} is listed twice in dies")
        out[die] = permille
    return out


def format_dies(dies: Mapping[tuple[int, str], int]) -> list[str]:
    """``{(0, "red"): 1000, (1, "green"): 750}`` → ``["0:R:1000", "1:G:750"]`` in canonical order (LED, then
    R, G, B, W), as the firmware echoes them in ``D=`` (joined by commas)."""
    order = list(COLOURS)
    return [f"{i}:{COLOURS[c]}:{p}" for (i, c), p in sorted(dies.items(), key=lambda d: (d[0][0],
                                                                                      order.index(d[0][1])))]


def parse_dies(value: str) -> dict[tuple[int, str], int]:
    """Inverse of ``",".join(format_dies(...))`` (the reply's ``D=`` field); :class:`FrameError` if malformed."""
    out = {}
    for token in value.split(",") if value else ():
        parts = token.split(":")
        if len(parts) != 3 or not parts[0].isdigit() or parts[1] not in COLOUR_LETTERS or not parts[2].isdigit():
            raise FrameError(f"D field must be <idx>:<colour>:<permille> tokens joined by commas; got {value!r}")
        out[(int(parts[0]), COLOUR_LETTERS[parts[1]])] = int(parts[2])
    return out
