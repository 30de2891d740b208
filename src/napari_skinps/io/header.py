"""The ``.skinps.tif`` header, read and checked without reading a pixel; memory estimates from it.

Public objects
--------------
FORMAT_NAME              the ``format`` every header names.
FORMAT_VERSION           the newest ``format_version`` this reader knows.
AcquisitionHeader        the checked header dict, the series' shapes and dtypes, the bytes reading them needs.
read_header              open a ``.skinps.tif``, parse and check its header (:func:`validate_header`), no pixels.
validate_header          check a header dict against the schema; :class:`AcquisitionError` naming the field.
reconstruction_bytes     memory a reconstruction of (K, H, W, C) images will take (estimate, for refusing early).

The schema is a small table of field → allowed JSON types (plus element rules for the lists), checked before any
value is used, so a damaged or foreign header fails with the field's name instead of a ``KeyError`` or
``TypeError``. (jsonschema would do the same at ~80 ms of import per run; these dozen fields do not need it.)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..acquisition import AcquisitionError
from ..errors import InputNotFoundError

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "AcquisitionHeader", "read_header", "reconstruction_bytes",
           "validate_header"]

FORMAT_NAME = "napari-skinps acquisition"
FORMAT_VERSION = 1
_SERIES = ("images", "mask", "gt_normals", "gt_height_mm", "gt_mask")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(v) -> bool:
    return isinstance(v, list) and all(_is_number(x) for x in v)


def _light_dirs(v):
    if not isinstance(v, list) or not v or not all(_numbers(r) and len(r) == 3 for r in v):
        return "a non-empty list of [x, y, z] number triples"
    return None


def _intensities(v):
    if not isinstance(v, list) or not (_numbers(v) or all(_numbers(r) for r in v)):
        return "a list of numbers, or of one list of numbers per light"
    if not _numbers(v) and len({len(r) for r in v}) > 1:
        return "rows of one length (one value per channel)"
    return None


def _exposures(v):
    if isinstance(v, dict):
        return None if all(isinstance(k, str) and _is_number(t) for k, t in v.items()) else \
            "a {channel: seconds} object of numbers"
    return None if _numbers(v) else "a {channel: seconds} object or a list of numbers"


def _strings(v):
    return None if isinstance(v, list) and v and all(isinstance(x, str) for x in v) else \
        "a non-empty list of strings"


def _series(v):
    if _strings(v) or v[0] != "images" or len(set(v)) != len(v) or set(v) - set(_SERIES):
        return f"a list of distinct series names starting with 'images' (known: {', '.join(_SERIES)})"
    return None


def _polariser(v):
    return None if isinstance(v, str) or (isinstance(v, list) and all(isinstance(x, str) for x in v)) else \
        "a string or a list of strings"


def _multiplex(v):
    """``metadata.extra.multiplex`` of a multiplexed capture (absent elsewhere): per frame its lit dies."""
    die = lambda d: (isinstance(d, list) and len(d) == 3 and isinstance(d[0], int) and isinstance(d[1], str)  # noqa: E731
                     and _is_number(d[2]))
    if v is None or isinstance(v, dict) and isinstance(v.get("frames"), list) and v["frames"] and all(
            isinstance(f, list) and f and all(die(d) for d in f) for f in v["frames"]):
        return None
    return "an object whose extra.multiplex.frames lists, per frame, [LED, colour, drive] triples"


# field → (required, nullable, type check returning why it is wrong or None)
_SCHEMA = {
    "format": (True, False, lambda v: None if v == FORMAT_NAME else f"{FORMAT_NAME!r}"),
    "format_version": (True, False, lambda v: None if isinstance(v, int) and not isinstance(v, bool)
                       and 1 <= v <= FORMAT_VERSION else f"an integer 1 … {FORMAT_VERSION} (this reader's newest)"),
    "channels": (True, False, _strings),
    "light_dirs": (True, False, _light_dirs),
    "light_intensities": (False, True, _intensities),
    "exposure_times_s": (False, True, _exposures),
    "pixel_size_mm": (False, True, lambda v: None if _is_number(v) else "a number (mm)"),
    "polariser": (False, True, _polariser),
    "saturation_level": (False, True, lambda v: None if _is_number(v) else "a number"),
    "metadata": (False, True, lambda v: ("an object" if not isinstance(v, dict) else
                                         "an object whose extra is an object" if not isinstance(
                                             v.get("extra") or {}, dict) else
                                         _multiplex((v.get("extra") or {}).get("multiplex")))),
    "series": (False, False, _series),
}


def validate_header(header, where: str | os.PathLike = "header") -> dict:
    """Check a ``.skinps.tif`` header dict against the schema; returns it.

    Raises
    ------
    AcquisitionError
        ``"<file>: header field 'channels' is missing"`` / ``"... must be a non-empty list of strings, got
        []"``; a different ``format`` or a newer ``format_version`` is refused the same way.
    """
    if not isinstance(header, dict):
        raise AcquisitionError(f"{where}: the header must be a JSON object, got {type(header).__name__}")
    for name, (required, nullable, check) in _SCHEMA.items():
        if name not in header:
            if required:
                raise AcquisitionError(f"{where}: header field {name!r} is missing")
            continue
        value = header[name]
        if value is None and nullable:
            continue
        why = "not null" if value is None else check(value)
        if why:
            raise AcquisitionError(f"{where}: header field {name!r} must be {why}, got {json.dumps(value)[:80]}")
    return header


@dataclass(frozen=True)
class AcquisitionHeader:
    """A ``.skinps.tif`` header as read without pixels: ``header`` (checked), ``series`` name → (shape, dtype)."""

    path: Path
    header: dict
    series: dict = field(default_factory=dict)

    @property
    def images_shape(self) -> tuple[int, int, int, int]:
        """(K, H, W, C) of the images (a one-channel file stores (K, H, W))."""
        shape = self.series["images"][0]
        return tuple(shape) if len(shape) == 4 else (*shape, 1)

    @property
    def read_bytes(self) -> int:
        """Bytes the arrays take once read."""
        return sum(math.prod(s) * np.dtype(d).itemsize for s, d in self.series.values())


def read_header(path: str | os.PathLike) -> AcquisitionHeader:
    """Parse and check the header of a ``.skinps.tif`` and the shapes of its series; no pixel is read.

    Raises
    ------
    InputNotFoundError
        No such file.
    AcquisitionError
        Not ours, a header that breaks the schema (naming the field), too few series, or images whose shape
        does not match the header.
    """
    import tifffile

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such file")
    try:
        with tifffile.TiffFile(path) as tf:
            meta = tf.shaped_metadata
            text = meta[0].get("skinps") if meta and isinstance(meta[0], dict) else None
            shapes = [(tuple(int(n) for n in s.shape), np.dtype(s.dtype)) for s in tf.series]
    except Exception as exc:  # noqa: BLE001 (a damaged TIFF fails in struct, zlib, numpy or tifffile alike)
        raise AcquisitionError(f"{path}: cannot read acquisition ({exc})") from exc
    if not isinstance(text, str):
        raise AcquisitionError(f"{path}: not a napari-skinps acquisition (no 'skinps' header)")
    try:
        header = json.loads(text)
    except ValueError as exc:
        raise AcquisitionError(f"{path}: the header is not valid JSON ({exc})") from None
    validate_header(header, path)
    names = header.get("series", ["images"])
    if len(shapes) < len(names):
        raise AcquisitionError(f"{path}: truncated file, {len(shapes)} of {len(names)} series present")
    series = dict(zip(names, shapes))
    shape = series["images"][0]
    if len(shape) not in (3, 4) or len(shape) == 3 and len(header["channels"]) != 1:
        raise AcquisitionError(f"{path}: images are stored as {shape}; expected (K, H, W, C) for "
                               f"{len(header['channels'])} channel(s)")
    return AcquisitionHeader(path=path, header=header, series=series)


def reconstruction_bytes(k: int, h: int, w: int, c: int, itemsize: int) -> int:
    """Peak memory a reconstruction of (K, H, W, C) images takes: the images, one channel's float32 stack and
    its working copy, and per channel ~12 float32 maps (normals 3, gradients 2, albedo, height, mask, lights,
    the integrator's work arrays)."""
    return k * h * w * c * itemsize + 2 * k * h * w * 4 + 12 * c * h * w * 4
