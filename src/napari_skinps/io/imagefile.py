"""Image files read and written by bytes, and the memory a read will need, known before any pixel is read.

OpenCV's ``imread`` / ``imwrite`` take the path as a C string and crash (signal 11) on a name that is not valid
UTF-8 (``$'\\xff.png'``); here Python opens the file (any name the OS accepts) and OpenCV only decodes or
encodes the bytes. Every image the package reads or writes outside TIFF goes through this module.

Public objects
--------------
read_image          one image keeping its bit depth: TIFF via tifffile, PNG/JPEG/BMP/PNM via OpenCV on the
                    file's bytes; colour as (H, W, 3) RGB (alpha dropped), grey as (H, W).
write_image         encode an (H, W) or (H, W, 3) RGB array by its file ending and write the bytes.
image_header        ``(shape, dtype)`` that :func:`read_image` will return, from the file's header only.
available_memory    bytes the system can still give this process (psutil, else ``os.sysconf``).
check_memory        refuse a job whose estimated size exceeds the available memory, saying both.
InsufficientMemoryError  that refusal (a ``MemoryError``).
HEIGHT_UNITS        the units a height file without one may be given (``--height-unit``).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError, OutputWriteError, SkinpsError

__all__ = ["HEIGHT_UNITS", "InsufficientMemoryError", "available_memory", "check_memory", "image_header", "read_image",
           "write_image"]

_TIFF = (".tif", ".tiff")
#: Units ``--height-unit`` accepts for height files that carry none (``px``: heights in pixels, no pixel size);
#: here, not in :mod:`.native`, so that a command's parser can offer them without importing tifffile.
HEIGHT_UNITS = ("mm", "um", "m", "px")
_ALWAYS_AVAILABLE = 256e6


class InsufficientMemoryError(SkinpsError, MemoryError):
    """A job would need more memory than the system has available (refused before allocating)."""


def _decode_error(path: Path, why: str) -> SkinpsError:
    from ..acquisition import AcquisitionError  # the importers' error, raised for any image that does not decode

    return AcquisitionError(f"{path}: cannot decode image ({why})")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read one image file keeping its bit depth; colour as (H, W, 3) RGB (alpha dropped), grey as (H, W).

    Raises
    ------
    InputNotFoundError
        No such file.
    AcquisitionError
        The bytes do not decode as an image.
    """
    import cv2  # OpenCV keeps 16-bit PNGs (Pillow drops them to 8 bits)
    import tifffile

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: image file not found")
    if path.suffix.lower() in _TIFF:
        try:
            img = tifffile.imread(path)
        except Exception as exc:  # noqa: BLE001 (a damaged TIFF fails in struct, zlib or tifffile alike)
            raise _decode_error(path, str(exc)) from exc
    else:
        buf = np.fromfile(path, dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise _decode_error(path, "not a PNG, JPEG, BMP or PNM image" if buf.size else "empty file")
        if img.ndim == 3:
            img = img[..., 2::-1] if img.shape[2] >= 3 else img[..., 0]  # BGR(A) → RGB
    return np.ascontiguousarray(img)


def write_image(path: str | os.PathLike, image: np.ndarray, params=()) -> Path:
    """Write an (H, W) grey or (H, W, 3) RGB image in the format of ``path``'s ending (``.png``, ...).

    ``params`` are OpenCV's encoder flags (e.g. ``(cv2.IMWRITE_PNG_COMPRESSION, 1)``). The file is written by
    Python, so any name the OS accepts works.

    Raises
    ------
    OutputWriteError
        OpenCV cannot encode the array in that format; the message names the file.
    """
    import cv2

    path = Path(path)
    img = np.ascontiguousarray(image[..., ::-1] if image.ndim == 3 else image)  # RGB → OpenCV's BGR
    try:
        ok, buf = cv2.imencode(path.suffix or ".png", img, list(params))
    except cv2.error as exc:
        raise OutputWriteError(f"{path}: cannot encode a {image.dtype} {image.shape} image ({exc})") from None
    if not ok:
        raise OutputWriteError(f"{path}: cannot encode a {image.dtype} {image.shape} image")
    buf.tofile(path)
    return path


# PNG colour type → samples per pixel as read_image returns them (alpha dropped, palette expanded to RGB)
_PNG_SAMPLES = {0: 1, 2: 3, 3: 3, 4: 1, 6: 3}


def image_header(path: str | os.PathLike) -> tuple[tuple[int, ...], np.dtype]:
    """The ``(shape, dtype)`` :func:`read_image` returns for ``path``, read from the header (no pixels).

    PNG from its IHDR chunk, TIFF from tifffile's series, other formats from Pillow's lazy open.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: image file not found")
    try:
        if path.suffix.lower() in _TIFF:
            import tifffile

            with tifffile.TiffFile(path) as tf:
                s = tf.series[0]
                return tuple(int(n) for n in s.shape), np.dtype(s.dtype)
        with open(path, "rb") as f:
            head = f.read(26)
        # PNG's IHDR by hand: Pillow opens a 16-bit RGB PNG (our cameras' format) as 8-bit "RGB", losing depth
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            w, h = struct.unpack(">II", head[16:24])
            depth, colour = head[24], head[25]
            c = _PNG_SAMPLES[colour]
            return ((h, w) if c == 1 else (h, w, c)), np.dtype(np.uint16 if depth == 16 else np.uint8)
        from PIL import Image

        with Image.open(path) as im:
            c = 1 if len(im.getbands()) < 3 and im.mode != "P" else 3  # OpenCV expands a palette to colour
            dtype = np.uint16 if im.mode.startswith("I") else np.uint8  # 16-bit PGM: "I;16" / "I"
            return ((im.height, im.width) if c == 1 else (im.height, im.width, c)), np.dtype(dtype)
    except InputNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 (any unreadable header is the file's fault)
        raise _decode_error(path, f"unreadable header: {exc}") from exc


def available_memory() -> int:
    """Bytes of memory available to a new allocation (psutil's estimate; else free physical pages)."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:  # pragma: no cover (psutil comes with napari)
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_memory(nbytes: float, what: str) -> None:
    """Refuse, before allocating, a job estimated to need ``nbytes`` when the system has less available.

    Raises
    ------
    InsufficientMemoryError
        With the estimate and the available memory, e.g. ``"x.skinps.tif: reading 4 × 8000×8000 × 3 uint16
        needs about 4.6 GB, 1.0 GB available"``.
    """
    if nbytes < _ALWAYS_AVAILABLE:  # any machine that runs this has it: no psutil import for small jobs
        return
    avail = available_memory()
    if nbytes > avail:
        raise InsufficientMemoryError(f"{what} needs about {_gb(nbytes)}, but only {_gb(avail)} of memory is "
                                      "available; crop or bin the images, or use a machine with more memory")
