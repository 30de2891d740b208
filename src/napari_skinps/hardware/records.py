"""Records the LED controller driver returns (frozen dataclasses).

Public objects
--------------
ControllerInfo    identity from ``ID``
ControllerStatus  state from ``STATUS``
TriggerResult     one exposure from ``TRIGGER``
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ControllerInfo", "ControllerStatus", "TriggerResult"]


@dataclass(frozen=True)
class ControllerInfo:
    """Identity of a controller: ``port``, firmware ``name`` and ``version``, ``protocol`` major, ``n_leds``;
    ``analyser``: a motorised analyser is fitted (``POL=1`` in the ``ID`` reply); ``multi``: the firmware has
    ``MULTI`` (``MULTI=1``: several dies at their own drive in one exposure)."""

    port: str
    name: str
    version: str
    protocol: int
    n_leds: int
    analyser: bool = False
    multi: bool = False


@dataclass(frozen=True)
class ControllerStatus:
    """Controller state from ``STATUS``.

    ``leds``: lit dies as (index, colour); ``exposures_us``: colour → integration time in µs;
    ``temperature_c``: heat sink, °C; ``triggers``: trigger counter since power-up; ``over_temperature``;
    ``analyser``: ``"parallel"``, ``"crossed"`` or ``"none"`` (no analyser, not turned since power-up, or a
    firmware that does not report it).
    """

    leds: frozenset[tuple[int, str]]
    exposures_us: dict[str, int]
    temperature_c: float
    triggers: int
    over_temperature: bool
    analyser: str = "none"


@dataclass(frozen=True)
class TriggerResult:
    """One exposure as the controller reports it.

    ``count``: device trigger counter; ``colour`` whose time was used (``"multi"`` for ``MULTI``);
    ``exposure_us`` commanded and ``actual_us`` measured trigger-pulse width, µs; ``leds`` lit during it;
    ``t_sent_s``/``t_done_s``: host ``time.monotonic()`` when the request was sent and the reply arrived;
    ``drive``: ``MULTI`` only, the device's echo of each die's drive ``{(index, colour): permille}`` (None for
    ``TRIGGER``).
    """

    count: int
    colour: str
    exposure_us: int
    actual_us: int | None
    leds: frozenset[tuple[int, str]]
    t_sent_s: float
    t_done_s: float
    drive: dict | None = None
