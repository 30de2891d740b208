"""The error the calibration stage raises on purpose.

Public objects
--------------
CalibrationError   invalid calibration input or a failed calibration step (a ``SkinpsError`` and ``ValueError``).

The steps' own errors derive from it: :class:`~.colour_checker.ChartError` (chart detection and patches) and
:class:`~.flatfield.FlatFieldError` (white target).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["CalibrationError"]


class CalibrationError(SkinpsError, ValueError):
    """Invalid calibration input or a failed calibration; the message names the argument and the value."""
