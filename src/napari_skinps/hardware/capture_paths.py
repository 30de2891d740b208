"""Where a capture goes: the output path (``.skinps.tif`` appended, checked before the first frame) and the
``.incomplete`` file that keeps the frames of a failed or aborted capture (Qt-free).

Public objects
--------------
output_path_for        an output path with ``.skinps.tif`` appended as ``io.native.write_acquisition`` does
check_capture_output   that path checked before a capture: it must not exist, its folder must
incomplete_path_for    the unused ``<name>.incomplete[-N].skinps.tif`` beside an output path
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputNotFoundError, OutputExistsError

__all__ = ["INCOMPLETE_TAG", "SUFFIX", "check_capture_output", "incomplete_path_for", "output_path_for"]

SUFFIX = ".skinps.tif"  # io.native.SUFFIX, repeated so that importing the hardware package does not import tifffile
INCOMPLETE_TAG = ".incomplete"


def _stem(path: Path) -> Path:
    name = path.name[: -len(SUFFIX)] if path.name.endswith(SUFFIX) else path.name
    return path.with_name(name)


def output_path_for(path: str | os.PathLike) -> Path:
    """``path`` with ``.skinps.tif`` appended when it has another ending (as ``io.native.write_acquisition`` does)."""
    path = Path(path)
    return path if path.name.endswith(SUFFIX) else path.with_name(path.name + SUFFIX)


def check_capture_output(output: str | os.PathLike) -> Path:
    """The output path of a capture (:func:`output_path_for`), checked before the first frame: it must not exist
    (``FileExistsError``: captures are never overwritten) and its folder must (``FileNotFoundError``)."""
    out = output_path_for(output)
    if out.exists():
        raise OutputExistsError(f"{out} exists; refusing to overwrite a capture (choose another -o name)")
    if not out.parent.is_dir():
        raise InputNotFoundError(f"folder {out.parent} does not exist (for output {out.name})")
    return out


def incomplete_path_for(output: str | os.PathLike) -> Path:
    """``<name>.incomplete.skinps.tif`` beside ``output`` (``-2``, ``-3``, … if taken): never an existing file."""
    stem = _stem(output_path_for(output))
    n = 1
    while True:
        path = stem.with_name(f"{stem.name}{INCOMPLETE_TAG}{'' if n == 1 else f'-{n}'}{SUFFIX}")
        if not path.exists():
            return path
        n += 1
