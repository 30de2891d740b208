"""Errors of the LED controller driver; every message names the port and the command.

Public objects
--------------
ControllerError    base of every driver error; ``port`` and ``command`` attributes
ControllerTimeout  no (valid) reply in time after every retry (also a ``TimeoutError``)
ProtocolError      replies arrive but make no sense (garbled, echoed, wrong command)
DeviceError        the controller refused the command (``NAK``); ``code`` is an :class:`~.protocol.ErrorCode`
ConnectionLost     the port went away and could not be reopened (also a ``ConnectionError``)
ControllerArgumentError   an argument found invalid before anything is sent (LED index, colour, exposure,
                          analyser state; also a ``ValueError``): the protocol's checks, the driver, the simulator
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import SkinpsError

if TYPE_CHECKING:  # protocol.py imports this module (its checks raise ControllerArgumentError)
    from .protocol import ErrorCode

__all__ = ["ConnectionLost", "ControllerArgumentError", "ControllerError", "ControllerTimeout", "DeviceError",
           "ProtocolError"]


class ControllerError(SkinpsError):
    """Base of the driver's errors; the message names the port and the command.

    Attributes ``port`` (URL or device path) and ``command`` (the request sent, e.g. ``"LED 0 R ON"``, or
    ``None`` when no command was involved).
    """

    def __init__(self, message: str, *, port: str | None = None, command: str | None = None):
        super().__init__(message)
        self.port, self.command = port, command


class ControllerArgumentError(ControllerError, ValueError):
    """An argument is invalid (LED index, colour, exposure, analyser state, a fault name); nothing was sent."""


class ControllerTimeout(ControllerError, TimeoutError):
    """No valid reply within the timeout, after every retry."""


class ProtocolError(ControllerError):
    """Replies arrive but are not valid frames answering the command (garbled, echoed, mismatched)."""


class ConnectionLost(ControllerError, ConnectionError):
    """The port failed (unplugged, reset) and could not be reopened within ``reconnect_timeout_s``."""


class DeviceError(ControllerError):
    """The controller answered ``NAK``: ``code`` (:class:`ErrorCode`, or int if unknown) and ``detail``."""

    def __init__(self, message: str, *, code: ErrorCode | int, detail: str = "", port: str | None = None,
                 command: str | None = None):
        super().__init__(message, port=port, command=command)
        self.code, self.detail = code, detail
