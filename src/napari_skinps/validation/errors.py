"""The error the registration of a reference raises on purpose.

Public objects
--------------
RegistrationError     invalid input to a registration (heights, markers, methods) or one that cannot be solved (a ``SkinpsError`` and ``ValueError``).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["RegistrationError"]


class RegistrationError(SkinpsError, ValueError):
    """Invalid input to a registration; the message names the argument and the offending value."""
