"""The error the pigmentation stage raises on purpose.

Public objects
--------------
PigmentationError  invalid input to the chromophore analysis (albedo, masks, method, settings, ROIs) (a ``SkinpsError`` and ``ValueError``).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["PigmentationError"]


class PigmentationError(SkinpsError, ValueError):
    """Invalid input to the pigmentation analysis; the message names the input and what is wrong."""
