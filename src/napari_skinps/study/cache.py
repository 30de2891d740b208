"""What makes a study resumable: each finished acquisition's ``done.json`` and the key it was made with.

The key of an acquisition is ``sha256(input hash + settings hash)``: the input hash is the sha256 of the
acquisition's bytes (a file, or every file of a folder with its relative name), the settings hash that of the
study settings' canonical JSON (sorted keys; :data:`~.settings.RUNTIME_FIELDS` and
:data:`~.settings.PAIR_FIELDS` left out; the ROI template by its
content, not its path). ``--resume`` skips an acquisition whose ``done.json`` holds the same key and redoes one
whose input or settings changed. ``done.json`` is written inside the acquisition's temporary folder, which is
renamed into place only when everything in it is written: a folder with a ``done.json`` is complete.

Public objects
--------------
DONE_NAME        ``"done.json"``
content_hash     sha256 (hex) of a file or of a folder's files
settings_hash    sha256 (hex) of a StudySettings' results-relevant content
acquisition_key  the key of one acquisition from its two hashes
read_done        an acquisition folder's ``done.json`` (None when absent or unreadable)
is_done          whether a folder was finished with a given key
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["DONE_NAME", "acquisition_key", "content_hash", "is_done", "read_done", "settings_hash"]

DONE_NAME = "done.json"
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
