"""Output folders that never lose data: checked before the work, written into a temporary folder, moved into
place at the end (every command that writes a folder uses this).

Public objects
--------------
check_not_inputs      refuse outputs that are, hold or lie inside one of the command's inputs (every command that
                      writes, with or without ``--overwrite``).
check_output_folder   refuse a folder that would lose data (a file, an input, the home folder, a non-empty
                      folder unless ``overwrite`` — and then only a previous output of the same step).
move_into_place       rename a finished temporary folder to the output atomically; without ``overwrite`` only
                      onto nothing or an empty folder, with it keeping the previous one until the end.
output_folder         context manager doing both around the writing: yields the temporary folder; on any error
                      it is removed and the output folder is untouched.
write_errors_named    context manager: an OS error naming no file (disk full) becomes one naming the output.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
from pathlib import Path

from ..errors import OutputExistsError, OutputWriteError, SkinpsError, UsageError

__all__ = ["check_not_inputs", "check_output_folder", "move_into_place", "output_folder", "write_errors_named"]


def check_not_inputs(outputs, inputs, *, folder: bool = False) -> None:
    """Refuse any output that would replace, contain or write into one of the inputs.

    An output may not be an input, a folder holding one, or a path inside an input folder (``skinps measure R
    -o R/report.csv`` would replace the reconstruction's own ``R/report.json`` and add foreign files to it).
    Beside an input file is fine. ``--overwrite`` does not change this. ``folder``: the outputs are folders
    (the message says so).

    Raises
    ------
    UsageError
        Naming the output and the input.
    """
    ins = [(Path(p), Path(p).resolve()) for p in inputs if p is not None]
    for out in outputs:
        res = Path(out).resolve()
        for given, p in ins:
            if res == p and not folder:
                raise UsageError(f"{given}: an output would replace the input; choose another output name")
            if res == p or res in p.parents:
                raise UsageError(f"output folder {out} would contain or replace the input {given}; choose another")
            if p in res.parents and p.is_dir():
                raise UsageError(f"output {out} is inside the input folder {given}; inputs are never written "
                                 "into — choose an output outside it")


def check_output_folder(out_dir: str | os.PathLike, *, overwrite: bool, inputs=(), not_ours=None,
                        what: str = "napari-skinps") -> Path:
    """Refuse an output folder that would lose data; call it before the work (and again before writing).

    Refused: a file; a folder that is, holds or lies inside one of ``inputs`` (:func:`check_not_inputs`); the
    working, home or root folder; a non-empty folder unless ``overwrite`` — and even then one ``not_ours(folder)``
    objects to (it returns why, or None for a previous output of this step, which may be replaced). Returns the
    resolved folder.

    Raises
    ------
    OutputExistsError
        A file, a non-empty folder without ``overwrite``, or one that is not ours (also a ``FileExistsError``).
    UsageError
        The folder is, holds or lies inside an input, or is the working, home or root folder (a ``ValueError``).
    """
    out_dir = Path(out_dir)
    res = out_dir.resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputExistsError(f"{out_dir} is a file, not a folder; choose an output folder")
    check_not_inputs([out_dir], inputs, folder=True)
    if res in (Path.cwd().resolve(), Path.home().resolve(), Path(res.anchor)):
        raise UsageError(f"output folder {out_dir} is the working, home or root folder; choose a new sub-folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not overwrite:
            raise OutputExistsError(f"{out_dir} exists and is not empty; choose another folder or pass --overwrite")
        why = not_ours(out_dir) if not_ours is not None else "it is not empty"
        if why:
            raise OutputExistsError(f"{out_dir} is not a {what} output folder ({why}); refusing to replace it "
                                    "even with --overwrite")
    return res


def _fresh_folder(parent: Path, name: str, suffix: str) -> Path:
    """Create a new folder ``.<name>.<random><suffix>`` in ``parent`` with the umask's normal permissions.

    ``tempfile.mkdtemp`` makes it 0700, which would leave a finished output unreadable to colleagues; a plain
    ``os.mkdir`` applies the umask like any other folder and fails (so we retry) on a name already taken.
    """
    for _ in range(100):
        path = parent / f".{name}.{secrets.token_hex(4)}{suffix}"
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise OutputExistsError(f"no free temporary name for {parent / name} after 100 tries")  # pragma: no cover


def move_into_place(tmp: str | os.PathLike, out_dir: str | os.PathLike, *, overwrite: bool = False,
                    not_ours=None, what: str = "napari-skinps") -> None:
    """Rename a finished temporary folder ``tmp`` to ``out_dir``, atomically and exclusively.

    Without ``overwrite`` the one rename succeeds only if ``out_dir`` does not exist or is an empty folder: a
    non-empty folder or a file there, even one that appeared a moment ago, makes it fail (POSIX ``rename`` of a
    folder onto a non-empty one is refused) and nothing is touched. With ``overwrite`` a non-empty ``out_dir``
    is first moved aside under a fresh unique name, checked there with ``not_ours`` (so what is replaced is
    the folder that was checked; a foreign one is moved back and refused; None: the caller has checked),
    deleted only after the new folder is in place, and moved back when that fails. No folder other than
    ``out_dir`` is touched.

    Raises
    ------
    OutputExistsError
        ``out_dir`` is not empty (without ``overwrite``) or not a ``what`` output (with it); it names the folder.
    """
    tmp, out_dir = Path(tmp), Path(out_dir)
    if not overwrite:
        _rename_exclusive(tmp, out_dir)
        return
    old = None
    if out_dir.is_dir() and any(out_dir.iterdir()):
        old = _fresh_folder(out_dir.parent, out_dir.name, ".old")
        old.rmdir()  # only its fresh name is wanted; os.replace onto a non-empty folder would fail anyway
        os.replace(out_dir, old)
        why = not_ours(old) if not_ours is not None else None
        if why:
            os.replace(old, out_dir)
            raise OutputExistsError(f"{out_dir} is not a {what} output folder ({why}); refusing to replace it "
                                    "even with --overwrite")
    try:
        _rename_exclusive(tmp, out_dir)  # fails if a non-empty folder appeared meanwhile: nothing is lost
    except BaseException:
        if old is not None:
            os.replace(old, out_dir)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _rename_exclusive(tmp: Path, out_dir: Path) -> None:
    """``os.rename`` that replaces nothing but an empty folder; refusal is an :class:`OutputExistsError`."""
    try:
        os.rename(tmp, out_dir)  # atomic; onto an empty folder it replaces it, onto anything else it fails
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
            raise
        if os.name == "nt" and out_dir.is_dir() and not any(out_dir.iterdir()):  # pragma: no cover
            out_dir.rmdir()  # Windows renames onto nothing at all; not atomic here, but still never loses data
            return _rename_exclusive(tmp, out_dir)
        kind = "a file" if out_dir.exists() and not out_dir.is_dir() else "a non-empty folder"
        raise OutputExistsError(f"{out_dir} is {kind} now (it appeared while the work ran?); refusing to replace "
                                "it — choose another folder or pass --overwrite") from None


@contextlib.contextmanager
def output_folder(out_dir: str | os.PathLike, *, overwrite: bool = False, inputs=(), not_ours=None,
                  what: str = "napari-skinps"):
    """Yield a fresh temporary folder beside ``out_dir``; move it into place when the block succeeds.

    :func:`check_output_folder` runs before (with the same arguments) and again just before the move, and the
    move itself is exclusive (:func:`move_into_place`), so a folder that appeared meanwhile is never replaced
    without ``overwrite``, nor with it unless it is ours. The temporary folder gets the umask's permissions (not
    ``mkdtemp``'s 0700). On any error it is removed and ``out_dir`` is as it was.
    """
    out_dir = Path(out_dir)
    check_output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=not_ours, what=what)
    out_dir = out_dir.resolve()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = _fresh_folder(out_dir.parent, out_dir.name, ".part")
    try:
        with write_errors_named(out_dir):
            yield tmp
        check_output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=not_ours, what=what)
        move_into_place(tmp, out_dir, overwrite=overwrite, not_ours=not_ours, what=what)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def write_errors_named(target: str | os.PathLike):
    """Turn an operating-system error that names no file (a full disk, a quota: ``[Errno 28] No space left on
    device`` from a library's ``write``) into an :class:`OutputWriteError` naming ``target``."""
    try:
        yield
    except OSError as exc:
        if isinstance(exc, SkinpsError) or exc.filename:
            raise
        raise OutputWriteError(f"{target}: cannot write ({exc.strerror or exc}); nothing was written") from exc
