"""The ``"replay"`` camera backend: frames from disk (an image folder or a ``.skinps.tif`` acquisition) or memory.

Public objects
--------------
ReplayCamera   returns stored frames in order, to re-run a capture without the rig
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .camera_base import DEFAULT_EXPOSURE_US, Camera, CameraError, CameraInfo, CameraSettingError, ReplayExhausted
from .protocol import check_colour

__all__ = ["ReplayCamera"]


class ReplayCamera(Camera):
    """Frames from disk (or memory) in their stored order, to re-run a capture.

    Parameters
    ----------
    source : path or sequence of arrays
        An image folder (every ``.png``/``.tif``/… file sorted by name with numbers in natural order, files
        named ``*mask*`` skipped), a ``.skinps.tif`` acquisition (frames light by light, channel by channel:
        (0, red), (0, green), …, each an (H, W) plane labelled with its colour and exposure), or arrays.
    colours : sequence of str, optional
        Colour of each frame of a folder or array list (checked by ``grab(colour=…)``).
    loop : bool
        Start again after the last frame instead of raising :class:`ReplayExhausted`.
    bit_depth : int, optional
        Significant bits reported in :attr:`info` (e.g. 12 for a 12-bit camera's uint16 files); default: from
        an acquisition's ``saturation_level``, else the dtype's size.
    """

    backend = "replay"

    def __init__(self, source: str | os.PathLike | Sequence[np.ndarray], *, colours: Sequence[str] | None = None,
                 loop: bool = False, bit_depth: int | None = None, exposure_us: float = DEFAULT_EXPOSURE_US):
        super().__init__(exposure_us=exposure_us)
        self.source, self.loop, self.bit_depth = source, bool(loop), bit_depth
        self._saturation_level: float | None = None
        self._colours = None if colours is None else [None if c is None else check_colour(c) for c in colours]
        self._frames: list[tuple[np.ndarray, str | None, float | None]] = []
        self._position = 0

    def _device_name(self) -> str:
        if isinstance(self.source, (str, os.PathLike)):
            return f"replay of {os.fspath(self.source)}"
        return f"replay of {len(self.source)} in-memory frames"

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    @property
    def position(self) -> int:
        """Index of the next frame to be returned."""
        return self._position

    def rewind(self) -> None:
        self._position = 0

    def _load(self, name: str) -> tuple[list, str]:
        src = self.source
        if not isinstance(src, (str, os.PathLike)):
            return [(np.asarray(a), None, None) for a in src], "in-memory frames"
        from ..io import importers, native as io  # lazy: tifffile / cv2 only when replaying from disk

        path = Path(src)
        if path.is_dir():
            files = sorted((p for p in path.iterdir() if p.suffix.lower() in importers._IMAGE_EXTS
                            and "mask" not in p.name.lower()), key=importers._natural_key)
            return [(io.read_image(f), None, None) for f in files], f"image folder {path.name}"
        if path.is_file() and path.name.endswith((".tif", ".tiff")):
            acq = io.read_acquisition(path)
            self._saturation_level = acq.saturation_level
            ex = acq.exposure_times_s or {}
            frames = [(acq.images[k, ..., c], ch, ex[ch] * 1e6 if ch in ex else None)
                      for k in range(acq.n_lights) for c, ch in enumerate(acq.channels)]
            return frames, f"acquisition {path.name}"
        raise CameraError(f"{name}: not an image folder or a .skinps.tif acquisition (no such folder or file?)",
                          device=name)

    def _open(self) -> CameraInfo:
        name = self._device_name()
        try:
            frames, model = self._load(name)
        except CameraError:
            raise
        except Exception as exc:  # AcquisitionError, OSError, decoding errors
            raise CameraError(f"{name}: cannot read ({exc})", device=name) from exc
        if not frames:
            raise CameraError(f"{name}: no frames to replay", device=name)
        shapes = {f[0].shape for f in frames}
        dtypes = {f[0].dtype for f in frames}
        if len(shapes) != 1 or len(dtypes) != 1 or frames[0][0].ndim not in (2, 3):
            raise CameraError(f"{name}: frames differ in shape or dtype or are not images "
                              f"(shapes {sorted(shapes)}, dtypes {sorted(map(str, dtypes))})", device=name)
        if self._colours is not None:
            if len(self._colours) != len(frames):
                raise CameraSettingError(f"colours lists {len(self._colours)} names for {len(frames)} frames of {name}")
            frames = [(a, c, e) for (a, _, e), c in zip(frames, self._colours)]
        self._frames, self._position = frames, 0
        first = frames[0][0]
        bits = first.dtype.itemsize * 8 if first.dtype.kind in "ui" else 32
        if self._saturation_level:
            bits = max(1, math.ceil(math.log2(float(self._saturation_level) + 1)))
        if self.bit_depth is not None:
            bits = int(self.bit_depth)
        return CameraInfo(self.backend, f"replay of {model}", "", tuple(first.shape[:2]),
                          1 if first.ndim == 2 else first.shape[2], str(first.dtype), bits, name)

    def _grab(self, colour):
        name = self._device_name()
        if self._position >= len(self._frames):
            if not self.loop:
                raise ReplayExhausted(f"{name}: all {len(self._frames)} frames have been returned "
                                      "(rewind() to start again)", device=name)
            self._position = 0
        index = self._position
        image, stored_colour, exposure = self._frames[index]
        if colour is not None and stored_colour is not None and colour != stored_colour:
            raise CameraError(f"{name}: frame {index} was taken in {stored_colour}, not {colour}; the replayed "
                              "sequence differs from the recorded one", device=name)
        self._position += 1
        image = self._select(image, colour if stored_colour is None else None, name)
        return (image, time.monotonic(), exposure if exposure is not None else self._exposure_us,
                stored_colour or colour, {"source_index": index})
