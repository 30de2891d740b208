"""Output folders that never lose data: checked before the work, written into a temporary folder, moved into
place at the end (every command that writes a folder uses this).

Public objects
--------------
check_output_folder   refuse a folder that would lose data (a file, an input, the home folder, a non-empty
                      folder unless ``overwrite`` — and then only a previous output of the same step).
move_into_place       rename a finished temporary folder to the output, keeping the previous one until then.
output_folder         context manager doing both around the writing: yields the temporary folder; on any error
                      it is removed and the output folder is untouched.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["check_output_folder", "move_into_place", "output_folder"]


def check_output_folder(out_dir: str | os.PathLike, *, overwrite: bool, inputs=(), not_ours=None,
                        what: str = "napari-skinps") -> Path:
    """Refuse an output folder that would lose data; call it before the work (and again before writing).

    Refused: a file; a folder that is or holds one of ``inputs``; the working, home or root folder; a non-empty
    folder unless ``overwrite`` — and even then one ``not_ours(folder)`` objects to (it returns why, or None for
    a previous output of this step, which may be replaced). Returns the resolved folder.
    """
    out_dir = Path(out_dir)
    res = out_dir.resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise FileExistsError(f"{out_dir} is a file, not a folder; choose an output folder")
    for p in inputs:
        p = Path(p).resolve()
        if res == p or res in p.parents:
            raise ValueError(f"output folder {out_dir} would contain or replace the input {p}; choose another")
    if res in (Path.cwd().resolve(), Path.home().resolve(), Path(res.anchor)):
        raise ValueError(f"output folder {out_dir} is the working, home or root folder; choose a new sub-folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{out_dir} exists and is not empty; choose another folder or pass --overwrite")
        why = not_ours(out_dir) if not_ours is not None else "it is not empty"
        if why:
            raise FileExistsError(f"{out_dir} is not a {what} output folder ({why}); refusing to replace it "
                                  "even with --overwrite")
    return res


def move_into_place(tmp: str | os.PathLike, out_dir: str | os.PathLike) -> None:
    """Move a finished temporary folder ``tmp`` to ``out_dir`` without ever losing the previous one.

    An empty ``out_dir`` is removed first. A non-empty one (a previous output that
    :func:`check_output_folder` allowed to replace) is moved aside under a fresh unique name, deleted only after
    the new folder is in place, and moved back when that fails. No existing folder other than ``out_dir`` is
    touched.
    """
    tmp, out_dir = Path(tmp), Path(out_dir)
    old = None
    if out_dir.is_dir() and any(out_dir.iterdir()):
        old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".old", dir=out_dir.parent))
        old.rmdir()  # a fresh name nobody else uses; os.replace onto a non-empty folder would fail anyway
        os.replace(out_dir, old)
    elif out_dir.is_dir():
        out_dir.rmdir()  # empty: only an empty folder is ever removed here
    try:
        os.replace(tmp, out_dir)  # fails if a non-empty folder appeared meanwhile: nothing is lost
    except BaseException:
        if old is not None:
            os.replace(old, out_dir)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def output_folder(out_dir: str | os.PathLike, *, overwrite: bool = False, inputs=(), not_ours=None,
                  what: str = "napari-skinps"):
    """Yield a fresh temporary folder beside ``out_dir``; move it into place when the block succeeds.

    :func:`check_output_folder` runs before (with the same arguments) and again just before the move, so a
    folder that appeared meanwhile is not replaced without ``overwrite``. On any error the temporary folder is
    removed and ``out_dir`` is as it was.
    """
    out_dir = Path(out_dir)
    check_output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=not_ours, what=what)
    out_dir = out_dir.resolve()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".part", dir=out_dir.parent))
    try:
        yield tmp
        check_output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=not_ours, what=what)
        move_into_place(tmp, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
