"""The error the registration of a reference raises on purpose, and how a front end words a validation error.

Public objects
--------------
RegistrationError     invalid input to a registration (heights, markers, methods) or one that cannot be solved (a ``SkinpsError`` and ``ValueError``).
message_for           an error's message with the setting it names spelled as a front end spells it (CLI flag,
                      dock field).
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["RegistrationError", "message_for"]


class RegistrationError(SkinpsError, ValueError):
    """Invalid input to a registration; the message names the argument and the offending value."""


def message_for(exc: Exception, spelling: dict) -> str:
    """``str(exc)`` with the settings field it names (``exc.setting``) replaced by ``spelling[field]``.

    The library words its errors in the names of :class:`~napari_skinps.validation.workflow.ValidationSettings`;
    each front end keeps one ``{field: its own spelling}`` mapping (``skinps validate``: ``--reference-pixel-size-mm
    MM``; the Validation dock: its *reference px (mm)* field), so a dock user is never told about a CLI flag.
    """
    text = str(exc)
    field = getattr(exc, "setting", None)
    return text.replace(field, spelling[field]) if field in spelling else text
