"""The root of every error napari-skinps raises on purpose.

Each stage defines its own errors beside its code (``AcquisitionError`` in :mod:`.acquisition`,
``CalibrationError`` in :mod:`.calibration.errors`, ``IntegrationError`` in :mod:`.reconstruction.integration`,
...); all derive from :class:`SkinpsError`, so a caller can catch everything the package refuses with one
``except SkinpsError``. Most also derive from the built-in class a Python user would expect (``ValueError`` for
bad input, ``OSError`` subclasses for files, ``RuntimeError`` for a failed capture), so existing ``except
ValueError`` code keeps working.

The classes below are the shared ones for refusals that are no stage's own (files and folders, JSON, lookups by
name); each also derives from the built-in class it replaces, so ``except FileExistsError`` etc. keep working.

Public objects
--------------
SkinpsError          the root.
UsageError           a bad, missing or contradictory option (``ValueError``).
OutputExistsError    an output exists, appeared meanwhile or is not ours to replace (``FileExistsError``).
InputNotFoundError   a file or folder a step needs — an input, or the folder an output goes into — is missing
                     (``FileNotFoundError``).
OutputWriteError     a writer reported failure without raising (``OSError``).
NotSerialisableError a value has no JSON form (``TypeError``).
UnknownNameError     a lookup by name (a parameter, a ROI) found nothing (``KeyError``).
"""

from __future__ import annotations

__all__ = ["InputNotFoundError", "MissingDependencyError", "NotSerialisableError", "OutputExistsError", "OutputWriteError", "SkinpsError",
           "UnknownNameError", "UsageError"]


class SkinpsError(Exception):
    """Base class of the errors napari-skinps raises on purpose (bad input, a failed step)."""


class UsageError(SkinpsError, ValueError):
    """A command-line or dock option is missing, contradicts another one or has a bad value."""


class OutputExistsError(SkinpsError, FileExistsError):
    """An output file or folder exists (or appeared while the work ran) and may not be replaced."""


class InputNotFoundError(SkinpsError, FileNotFoundError):
    """A file or folder a step needs does not exist: an input, or the folder an output is written into."""


class OutputWriteError(SkinpsError, OSError):
    """A writer that reports failure by its return value (OpenCV's ``imwrite``) did not write the file."""


class NotSerialisableError(SkinpsError, TypeError):
    """A value has no JSON form (the strict writer refuses it rather than guessing)."""


class MissingDependencyError(SkinpsError, ImportError):
    """An optional part (napari, a Qt binding, a camera SDK) is not installed; the message says what to install."""


class UnknownNameError(SkinpsError, KeyError):
    """A lookup by name found nothing; the message lists the names there are."""

    def __str__(self) -> str:  # KeyError's own str() quotes the message like a key
        return str(self.args[0]) if len(self.args) == 1 else super().__str__()
