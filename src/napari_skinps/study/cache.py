"""What makes a study resumable: each finished acquisition's ``done.json`` and the key it was made with.

The key of an acquisition is ``sha256(input hash + settings hash)``: the input hash is the sha256 of the
acquisition's bytes (a file, or every file of a folder with its relative name), the settings hash that of the
study settings' canonical JSON (sorted keys; :data:`~.settings.RUNTIME_FIELDS` and
:data:`~.settings.PAIR_FIELDS` left out; the ROI template by its
content, not its path). ``--resume`` skips an acquisition whose ``done.json`` holds the same key and redoes one
whose input or settings changed. ``done.json`` is written inside the acquisition's temporary folder, which is
renamed into place only when everything in it is written: a folder with a ``done.json`` is complete.

A failure is recorded with its key too, in ``STUDY_DIR/failed.json`` (:class:`FailureLedger`: per kind —
acquisition, pair — and ``subject/zone/visit``, the key and the one-line reason), so that ``--resume`` with
nothing changed skips it (listed again in ``failures.csv`` with its reason) instead of failing it again; a changed
input or settings (another key), or ``--retry-failed``, runs it again, and a success removes its entry.

Public objects
--------------
DONE_NAME        ``"done.json"``
content_hash     sha256 (hex) of a file or of a folder's files
settings_hash    sha256 (hex) of a StudySettings' results-relevant content
acquisition_key  the key of one acquisition from its two hashes
read_done        an acquisition folder's ``done.json`` (None when absent or unreadable)
is_done          whether a folder was finished with a given key
FailureLedger    the failures of a study folder with their keys (``failed.json``)
FAILED_NAME      ``"failed.json"``
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["DONE_NAME", "FAILED_NAME", "FailureLedger", "acquisition_key", "content_hash", "is_done", "read_done",
           "settings_hash"]

DONE_NAME = "done.json"
FAILED_NAME = "failed.json"
_FAILED_SCHEMA = "napari-skinps/study-failures/1"
_CHUNK = 1 << 20


def _update_file(h, path: Path) -> None:
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)


def content_hash(path: str | os.PathLike) -> str:
    """sha256 (hex) of a file's bytes, or of a folder's files (sorted, each with its relative name)."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(p.relative_to(path).as_posix().encode("utf-8", "surrogateescape") + b"\0")
            _update_file(h, p)
    else:
        _update_file(h, path)
    return h.hexdigest()


def settings_hash(settings) -> str:
    """sha256 (hex) of what in ``settings`` changes results (module docstring)."""
    from ..io.jsonio import json_text
    from .settings import PAIR_FIELDS, RUNTIME_FIELDS, settings_to_dict

    d = {k: v for k, v in settings_to_dict(settings).items() if k not in RUNTIME_FIELDS + PAIR_FIELDS}
    if d.get("roi_template"):
        d["roi_template"] = content_hash(d["roi_template"])
    return hashlib.sha256(json_text(d, indent=None, sort_keys=True).encode("utf-8")).hexdigest()


def acquisition_key(input_hash: str, settings_digest: str) -> str:
    """The key ``done.json`` records: sha256 of the two hashes."""
    return hashlib.sha256(f"{input_hash}:{settings_digest}".encode()).hexdigest()


def read_done(folder: str | os.PathLike) -> dict | None:
    """The ``done.json`` of an acquisition folder, or None (absent, unreadable, not an object)."""
    try:
        d = json.loads((Path(folder) / DONE_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def is_done(folder: str | os.PathLike, key: str) -> bool:
    """Whether ``folder`` holds a finished acquisition made with ``key``."""
    d = read_done(folder)
    return d is not None and d.get("key") == key


class FailureLedger:
    """The failures of a study folder with the keys they failed with (``failed.json``, module docstring).

    Read once, written (atomically, :func:`napari_skinps.io.jsonio.write_json`) at each change; ``kind`` is
    ``"acquisition"`` or ``"pair"``, ``where`` the row's ``subject/zone/visit``. Only the process that runs the
    study writes it (the client, not the workers)."""

    def __init__(self, out_dir: str | os.PathLike):
        self.path = Path(out_dir) / FAILED_NAME
        try:
            d = json.loads(self.path.read_text(encoding="utf-8"))
            entries = d.get("failures") if isinstance(d, dict) else None
        except (OSError, ValueError):
            entries = None
        self.entries = entries if isinstance(entries, dict) else {}

    def earlier(self, kind: str, where: str, key: str | None) -> str | None:
        """The reason ``where`` failed with this very ``key`` (None: not failed, or failed with another key)."""
        e = self.entries.get(kind, {}).get(where)
        if isinstance(e, dict) and key and e.get("key") == key:
            return e.get("reason") or "failed earlier"
        return None

    def note(self, kind: str, where: str, key: str | None, reason: str | None) -> None:
        """Record a failure of ``where`` with ``key`` and its reason, or forget it (``reason`` None: it succeeded)."""
        from ..io.jsonio import write_json

        by_kind = self.entries.setdefault(kind, {})
        new = None if reason is None else {"key": key, "reason": reason}
        if by_kind.get(where) == new or (new is None and where not in by_kind):
            return
        if new is None:
            del by_kind[where]
        else:
            by_kind[where] = new
        try:
            write_json(self.path, {"schema": _FAILED_SCHEMA, "failures": self.entries}, overwrite=True)
        except OSError:
            pass  # the failure is still reported; the next resume runs it again
