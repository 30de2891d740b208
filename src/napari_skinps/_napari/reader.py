"""napari reader: ``.skinps.tif`` files, DiLiGenT ``pmsData`` folders and UW psmImages list files.

The reader claims a path only when :func:`napari_skinps.io.native.detect_format` (the loader's own rule) names one of
these layouts, and, more narrowly than the loader, only ``.skinps.tif`` files among TIFFs and only ``.txt``
files whose first line is an integer image count followed by file names (not a lights file); for anything
else (including the generic image folders the loader also accepts) it returns ``None`` so napari can try
other readers. Loading goes through :func:`napari_skinps.io.native.load_acquisition`
and the layers come from :func:`napari_skinps._napari.layers.acquisition_layers`.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..io.native import SUFFIX, detect_format

__all__ = ["display_name", "get_reader", "is_diligent_folder", "is_uw_list_file", "read_path"]


def _format(path: Path) -> str | None:
    """:func:`napari_skinps.io.native.detect_format` of ``path``, ``None`` when it is not a supported layout at all."""
    try:
        return detect_format(path)
    except (ValueError, OSError):  # AcquisitionError (a ValueError), FileNotFoundError, unreadable path
        return None


def is_diligent_folder(path: Path) -> bool:
    """A DiLiGenT ``pmsData`` folder, as :func:`napari_skinps.io.native.detect_format` decides."""
    return _format(Path(path)) == "diligent"


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def is_uw_list_file(path: Path) -> bool:
    """A UW psmImages list: a ``.txt`` file whose first line is an integer image count followed by file names.

    The lights file beside it (``lights.txt``: the count, then ``x y z`` lines) is not a list file.
    """
    path = Path(path)
    if _format(path) != "uw_psm":  # the loader's rule first, then a look at the content
        return False
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            lines = [ln.strip() for _, ln in zip(range(20), f) if ln.strip()]
    except OSError:
        return False
    if len(lines) < 2 or not lines[0].isdigit() or int(lines[0]) < 1:
        return False
    return not all(_is_number(t) for t in lines[1].split())


def _claims(path: Path) -> bool:
    name = path.name.lower()
    if name.endswith((SUFFIX, SUFFIX + "f")):
        return _format(path) == "skinps"
    return is_diligent_folder(path) or is_uw_list_file(path)


def get_reader(path: str | os.PathLike | list):
    """npe2 reader hook: a function that reads ``path``, or ``None`` when ``path`` is not ours."""
    if isinstance(path, (list, tuple)):
        if len(path) != 1:
            return None
        path = path[0]
    return read_path if _claims(Path(path)) else None


def display_name(acq, path: str | os.PathLike) -> str:
    """Layer-name prefix: the acquisition's subject ID, else the file or folder name (``.skinps.tif`` dropped).

    The importers no longer take subject IDs from file names (they may hold a person's name, and the ID is
    saved with the data); a layer name is only shown in this session, to the user who opened that path.
    """
    if acq.metadata.subject_id:
        return acq.metadata.subject_id
    name = Path(path).name
    for suffix in (SUFFIX + "f", SUFFIX):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)] or name
    return Path(path).stem if Path(path).suffix.lower() == ".txt" else name


def read_path(path: str | os.PathLike | list) -> list[tuple]:
    """Read one acquisition into layer-data tuples (see :func:`napari_skinps._napari.layers.acquisition_layers`)."""
    from ..io.native import load_acquisition
    from .layers import acquisition_layers

    if isinstance(path, (list, tuple)):
        path = path[0]
    acq = load_acquisition(path)
    return acquisition_layers(acq, name=display_name(acq, path))
