"""The study stage's errors: :class:`StudyError` (its root), :class:`ManifestError` (every manifest problem) and
:func:`one_line_reason` (a failure as ``failures.csv`` records it)."""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import SkinpsError

__all__ = ["ManifestError", "StudyError", "one_line_reason"]


class StudyError(SkinpsError, ValueError):
    """A study cannot run as asked (settings, study folder, a step of the run); the message names what and why."""


class ManifestError(StudyError):
    """A manifest with problems; ``problems`` lists every one (each names its line and column).

    The message's first line counts them and names the manifest (what the CLI prints in one line); the
    following lines are the problems, one per line.
    """

    def __init__(self, path, problems):
        self.path = path
        self.problems = tuple(problems)
        n = len(self.problems)
        head = f"{path}: {n} problem{'s' if n != 1 else ''} in the manifest (skinps study check lists them)"
        super().__init__("\n".join([head, *(f"  {p}" for p in self.problems)]))


_ABSOLUTE = re.compile(r"(?<![\w.])(/[^\s:'\"(),]+)+")


def one_line_reason(exc: BaseException, *known: tuple[str, str]) -> str:
    """The first line of an error for ``failures.csv``: the given ``(absolute, shown)`` paths replaced, any other
    absolute path reduced to its file name (:mod:`napari_skinps.io.privacy`: no absolute paths in outputs)."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    for absolute, shown in known:
        text = text.replace(absolute, shown)
    text = _ABSOLUTE.sub(lambda m: Path(m.group(0)).name, text)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
