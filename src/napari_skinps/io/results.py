"""Read back a reconstruction output folder (the public layout written by
:func:`napari_skinps.reconstruction.pipeline.write_reconstruction`, README "Output layout").

Later steps (measurement, interreflection correction, validation) start from such a folder, so they never need
the raw acquisition again.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SkinpsError
from ..acquisition import AcquisitionMetadata

__all__ = ["ResultsError", "SavedReconstruction", "read_reconstruction"]


class ResultsError(SkinpsError, ValueError):
    """A folder is not a readable napari-skinps reconstruction output."""


@dataclass(frozen=True, eq=False)
class SavedReconstruction:
    """Per-channel results of one reconstruction folder.

    Parameters
    ----------
    path : Path
        The folder.
    heights : dict of str to (H, W) float32 ndarray
        Height per channel, mm (px when ``pixel_size_mm`` is None), NaN outside the mask.
    masks : dict of str to (H, W) bool ndarray
    pixel_size_mm : float or None
    report : dict
        The parsed ``report.json``.
    metadata : AcquisitionMetadata
        The acquisition's metadata (subject ID, site, date, ...), from the report.
    """

    path: Path
    heights: dict = field(default_factory=dict)
    masks: dict = field(default_factory=dict)
    pixel_size_mm: float | None = None
    report: dict = field(default_factory=dict)
    metadata: AcquisitionMetadata = field(default_factory=AcquisitionMetadata)

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self.heights)

    @property
    def shape(self) -> tuple[int, int]:
        return next(iter(self.heights.values())).shape

    def normals(self, channel: str) -> np.ndarray:
        """(H, W, 3) float32 unit normals of ``channel`` (read on demand: they are large)."""
        if channel not in self.heights:
            raise ResultsError(f"{self.path}: no channel {channel!r}; it has {', '.join(self.channels)}")
        return np.load(self.path / channel / "normals.npy")


def read_reconstruction(path: str | os.PathLike, *, channels=None) -> SavedReconstruction:
    """Read the heights, masks and report of a reconstruction output folder.

    Parameters
    ----------
    path : path-like
        Folder holding ``report.json`` and one sub-folder per channel with ``height.tif`` and ``mask.png``.
    channels : sequence of str, optional
        Only these channels (default: every channel listed in the report).

    Raises
    ------
    ResultsError
        The folder, its report or a requested channel is missing or unreadable.
    """
    from .imagefile import read_image
    from .native import read_height_tiff

    path = Path(path)
    report_path = path / "report.json"
    if not path.is_dir():
        raise ResultsError(f"{path}: not a folder (expected a reconstruction output folder)")
    if not report_path.is_file():
        raise ResultsError(f"{path}: no report.json; run `skinps reconstruct` to make an output folder")
    try:
        report = json.loads(report_path.read_text())
    except (OSError, ValueError) as exc:  # ValueError: invalid JSON or bytes that are not UTF-8
        raise ResultsError(f"{report_path}: unreadable report ({exc})") from None
    if not isinstance(report, dict) or not isinstance(report.get("channels", {}), dict) \
            or not isinstance(report.get("input", {}), dict):
        raise ResultsError(f"{report_path}: not a reconstruction report ('channels' and 'input' must be objects)")
    available = list(report.get("channels", {}))
    wanted = list(available if channels is None else channels)
    missing = [c for c in wanted if c not in available or not (path / c / "height.tif").is_file()]
    if missing:
        raise ResultsError(f"{path}: missing channel(s) {', '.join(missing)}; it has {', '.join(available) or 'none'}")
    heights, masks, pixel_size = {}, {}, None
    for ch in wanted:
        h, ps, _unit = read_height_tiff(path / ch / "height.tif")
        m = read_image(path / ch / "mask.png") if (path / ch / "mask.png").is_file() else None
        if m is None or m.shape != h.shape:
            raise ResultsError(f"{path / ch / 'mask.png'}: missing or not {h.shape[1]}×{h.shape[0]} px")
        heights[ch], masks[ch] = h, m > 0
        pixel_size = ps if pixel_size is None else pixel_size
    md = AcquisitionMetadata.from_dict(report.get("input", {}).get("metadata"), stored_in=report_path)
    return SavedReconstruction(path=path, heights=heights, masks=masks, pixel_size_mm=pixel_size, report=report,
                               metadata=md)
