"""The error the wrinkle stage raises on purpose.

Public objects
--------------
SegmentationError     invalid input to the wrinkle segmentation or the per-wrinkle metrics (a ``SkinpsError`` and ``ValueError``).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["SegmentationError"]


class SegmentationError(SkinpsError, ValueError):
    """Invalid input to the wrinkle segmentation; the message names the argument and the problem."""
