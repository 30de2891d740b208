"""The root of every error napari-skinps raises on purpose.

Each stage defines its own errors beside its code (``AcquisitionError`` in :mod:`.acquisition`,
``CalibrationError`` in :mod:`.calibration.errors`, ``IntegrationError`` in :mod:`.reconstruction.integration`,
...); all derive from :class:`SkinpsError`, so a caller can catch everything the package refuses with one
``except SkinpsError``. Most also derive from the built-in class a Python user would expect (``ValueError`` for
bad input, ``OSError`` subclasses for files, ``RuntimeError`` for a failed capture), so existing ``except
ValueError`` code keeps working.
"""

from __future__ import annotations

__all__ = ["SkinpsError", "UsageError"]


class SkinpsError(Exception):
    """Base class of the errors napari-skinps raises on purpose (bad input, a failed step)."""


class UsageError(SkinpsError, ValueError):
    """A command-line or dock option is missing, contradicts another one or has a bad value."""
