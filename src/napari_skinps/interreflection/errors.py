"""The error the interreflection stage raises on purpose.

Public objects
--------------
InterreflectionError  invalid input to a correction (gradients, masks, labels, parameters, a weight calibration) (a ``SkinpsError`` and ``ValueError``).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["InterreflectionError"]


class InterreflectionError(SkinpsError, ValueError):
    """Invalid input to the interreflection correction; the message names the argument and the problem."""
