"""THE export policy: what of an acquisition's metadata and of the user's paths a derived file may carry.

Derived files (a reconstruction's ``report.json``, the measurement JSON and its X3P comment, correction and
validation outputs) carry by default only :data:`EXPORT_FIELDS` — the pseudonymous subject ID, body site, date,
device and the calibration *file name* — never the free-text ``notes``, the capture record or other ``extra``
fields, nor an absolute path (which names a user's home folder: ``/home/jane.doe/...``); paths become their file
name. The raw acquisition keeps everything. The user may opt in to the full record with one flag, the same for
every command: :data:`PROVENANCE_FLAG`.

Public objects
--------------
PROVENANCE_FLAG     ``"--include-provenance"``: the option name (and its help) every writing command uses.
PROVENANCE_HELP     that option's help text.
EXPORT_FIELDS       the metadata fields derived files carry by default.
export_metadata     the metadata dict a derived file may hold.
export_path         a path as a derived file may hold it: its name by default, the resolved path on opt-in.
export_calibration  the applied-calibration record (``extra["calibration_applied"]``) with its path reduced.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["EXPORT_FIELDS", "PROVENANCE_FLAG", "PROVENANCE_HELP", "export_calibration", "export_metadata",
           "export_path"]

PROVENANCE_FLAG = "--include-provenance"
PROVENANCE_HELP = ("also write the full acquisition record (free-text notes, capture record, absolute paths) "
                   "into derived files; by default they carry the subject ID, site, date, device and file names only")
#: Metadata fields a derived file carries by default (identifiers, never names, notes or the capture record).
EXPORT_FIELDS = ("subject_id", "body_site", "date", "device", "calibration")


def export_path(path: str | os.PathLike | None, *, include_provenance: bool = False) -> str | None:
    """``path`` as a derived file may hold it: its file name, or (opt-in) the resolved absolute path."""
    if path is None or str(path) == "":
        return None
    p = Path(path)
    return str(p.resolve()) if include_provenance else p.name


def export_metadata(metadata, *, include_provenance: bool = False) -> dict:
    """The acquisition metadata a derived file may carry.

    Parameters
    ----------
    metadata : AcquisitionMetadata or dict
    include_provenance : bool
        Everything as stored (the user opted in with :data:`PROVENANCE_FLAG`).

    Returns
    -------
    dict
        By default the non-empty :data:`EXPORT_FIELDS`, the calibration reference reduced to its file name.
    """
    d = metadata.to_dict() if hasattr(metadata, "to_dict") else dict(metadata or {})
    if include_provenance:
        return d
    out = {k: d[k] for k in EXPORT_FIELDS if d.get(k) not in (None, "")}
    if "calibration" in out:
        out["calibration"] = export_path(out["calibration"])
    return out


def export_calibration(applied: dict | None, *, include_provenance: bool = False) -> dict | None:
    """The applied-calibration record as a derived file may carry it (its ``reference`` path → file name)."""
    if not applied or include_provenance:
        return applied
    return {k: (export_path(v) if k == "reference" else v) for k, v in applied.items()}
