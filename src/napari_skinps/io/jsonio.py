"""One strict JSON writer for every file napari-skinps writes (reports, records, calibration).

Strict means what any JSON parser accepts: NaN and ±inf become ``null`` (never the ``NaN`` tokens Python's
``json`` writes by default), numpy scalars and arrays become numbers and lists, tuples lists, paths their
string (a file name's bytes that are not UTF-8 as ``\\xff`` escapes). Anything else is refused with its
type, so an unexpected object is noticed instead of written as its ``repr``.

Public objects
--------------
to_json_value   the JSON-safe copy of a value (dicts, lists, numbers, strings, None).
json_text       that copy as text (``allow_nan=False``: a non-finite number that slipped through raises).
write_json      atomically write it to a file (never over an existing file unless ``overwrite``).
"""

from __future__ import annotations

import enum
import json
import math
import os
from pathlib import Path, PurePath

import numpy as np

from ..errors import NotSerialisableError

__all__ = ["json_text", "to_json_value", "write_json"]


def to_json_value(value):
    """A copy of ``value`` that strict JSON can hold: non-finite floats → None, numpy → Python."""
    if isinstance(value, dict):
        return {_valid_text(str(k)): to_json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json_value(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str):
        return _valid_text(value)
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, enum.Enum):
        return to_json_value(value.value)
    if isinstance(value, PurePath):
        return _valid_text(str(value))
    raise NotSerialisableError(f"{type(value).__name__} is not JSON-serialisable: {value!r:.80}")


def _valid_text(s: str) -> str:
    """``s`` as valid Unicode: a file name's undecodable bytes (``os.fsdecode``'s lone surrogates, which UTF-8
    cannot encode) become ``\\xff`` escapes instead of failing the write."""
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return s.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return s


def json_text(value, *, indent: int | None = 2, sort_keys: bool = False) -> str:
    """Strict JSON text of ``value`` (see :func:`to_json_value`)."""
    return json.dumps(to_json_value(value), indent=indent, sort_keys=sort_keys, allow_nan=False,
                      ensure_ascii=False)


def write_json(path: str | os.PathLike, value, *, overwrite: bool = False, indent: int | None = 2) -> Path:
    """Write ``value`` as strict JSON (UTF-8) to ``path`` atomically; returns the path.

    The text is built before the file is opened, so an unserialisable value leaves no file behind.
    """
    from .native import atomic_write

    text = json_text(value, indent=indent)
    path = Path(path)
    with atomic_write(path, overwrite=overwrite) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path
