"""Reading and writing acquisitions.

Public objects
--------------
write_acquisition   save an :class:`~napari_skinps.acquisition.Acquisition` as one ``.skinps.tif`` file.
read_acquisition    read a ``.skinps.tif`` file back (header checked, memory checked, then pixels).
atomic_write        context manager: write to a temporary file, rename into place only on success.
load_acquisition, load_diligent, load_uw_psm, load_image_folder, detect_format
                    the importers of :mod:`.importers`, re-exported; ``read_image`` of :mod:`.imagefile`.
write_height_tiff   a height map as float32 TIFF with its pixel size (resolution tags) and unit, atomically.
read_height_tiff    read it back: ``(height, pixel_size_mm, unit)``; a plain TIFF needs ``height_unit`` (HEIGHT_UNITS).
ExportError         bad input to a writer here, in :mod:`.x3p` or :mod:`.meshes` (a ``ValueError``).

The ``.skinps.tif`` format
--------------------------
One TIFF file (BigTIFF, zlib-compressed, lossless for uint8, uint16 and float32 images) with these series:

0. ``images``: (K, H, W, C) in the acquisition's dtype. Its ImageDescription is tifffile's JSON "shaped"
   description whose ``skinps`` entry is a JSON string with every other field: format name and version,
   channels, light_dirs, light_intensities, exposure_times_s, pixel_size_mm, polariser, saturation_level,
   metadata and the names of the series that follow (the schema: :mod:`.header`).
1. optional ``mask``: (H, W) uint8 (0/255).
2. optional ``gt_normals``: (H, W, 3) float32; optional ``gt_height_mm``: (H, W) float32; optional ``gt_mask``.

Files are written to a temporary name in the target folder and linked into place only when complete, so a
crash leaves no half-written acquisition, and an existing file is never replaced unless ``overwrite=True``.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import tifffile

from ..acquisition import Acquisition, AcquisitionError, AcquisitionMetadata, GroundTruth
from ..errors import InputNotFoundError, OutputExistsError, SkinpsError
from .header import FORMAT_NAME, FORMAT_VERSION, read_header
from .imagefile import HEIGHT_UNITS, check_memory, read_image
from .output import write_errors_named
from .importers import detect_format, load_acquisition, load_diligent, load_image_folder, load_uw_psm

__all__ = [
    "FORMAT_VERSION",
    "HEIGHT_UNITS",
    "ExportError",
    "HeightUnitError",
    "SUFFIX",
    "atomic_write",
    "read_height_tiff",
    "read_image",
    "write_height_tiff",
    "detect_format",
    "load_acquisition",
    "load_diligent",
    "load_image_folder",
    "load_uw_psm",
    "read_acquisition",
    "write_acquisition",
]

SUFFIX = ".skinps.tif"
# zlib level 1: lossless and ~10× faster to write than the default level, for files only ~10 % larger.
_COMPRESSION = {"compression": "zlib", "compressionargs": {"level": 1}}


class ExportError(SkinpsError, ValueError):
    """Bad input to a writer (height TIFF, X3P, mesh), or a damaged / unsupported exported file."""


class HeightUnitError(ExportError):
    """A height file does not say the unit of its values, and none was given (``--height-unit``)."""


# height units → factor to mm (px and unknown ones, e.g. "1" for a ratio map, are returned unchanged)
_TO_MM = {"mm": 1.0, "um": 1e-3, "µm": 1e-3, "micron": 1e-3, "microns": 1e-3, "m": 1e3, "nm": 1e-6}


# ---------------------------------------------------------------------------------------------- atomic writes
@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, *, overwrite: bool = False):
    """Yield a temporary path beside ``path``; move it into place when the block succeeds.

    Without ``overwrite`` the final step is a hard link, which fails if ``path`` appeared meanwhile, so an
    existing file is never replaced. On any error the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path} exists; refusing to overwrite it (pass overwrite=True / --overwrite)")
    if not path.parent.is_dir():
        raise InputNotFoundError(f"folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the permissions of a normal one
    try:
        with write_errors_named(path):
            yield tmp
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise OutputExistsError(f"{path} appeared while writing; refusing to overwrite it") from None
            except OSError:  # file systems without hard links
                if path.exists():
                    raise OutputExistsError(f"{path} exists; refusing to overwrite it") from None
                os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------- own format
def write_acquisition(acq: Acquisition, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Save an acquisition losslessly as one ``.skinps.tif`` file (see the module docstring).

    Parameters
    ----------
    acq : Acquisition
    path : path-like
        Target file; ``.skinps.tif`` is appended when the name has another ending.
    overwrite : bool
        Replace an existing file. Default False. Even with ``overwrite``, a raw capture (a file whose metadata
        holds the capture record, ``extra["capture"]``) is never replaced.

    Returns
    -------
    Path of the written file.
    """
    path = Path(path)
    if not path.name.endswith(SUFFIX):
        path = path.with_name(path.name + SUFFIX)
    if overwrite and path.is_file() and _is_raw_capture(path):
        raise OutputExistsError(f"{path} is a raw capture; it is never overwritten — write to another file")
    extra_series = []
    if acq.mask is not None:
        extra_series.append(("mask", acq.mask.astype(np.uint8) * 255))
    gt = acq.ground_truth
    if gt is not None:
        for name, arr in (("gt_normals", gt.normals), ("gt_height_mm", gt.height_mm), ("gt_mask", gt.mask)):
            if arr is not None:
                extra_series.append((name, arr.astype(np.uint8) * 255 if arr.dtype == bool else arr))
    header = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "channels": list(acq.channels),
        "light_dirs": acq.light_dirs.tolist(),
        "light_intensities": None if acq.light_intensities is None else acq.light_intensities.tolist(),
        "exposure_times_s": acq.exposure_times_s,
        "pixel_size_mm": acq.pixel_size_mm,
        "polariser": None if acq.polariser is None else list(acq.polariser),
        "saturation_level": acq.saturation_level,
        "metadata": acq.metadata.to_dict(),
        "series": ["images"] + [name for name, _ in extra_series],
    }
    with atomic_write(path, overwrite=overwrite) as tmp:
        with tifffile.TiffWriter(tmp, bigtiff=True) as tw:
            # one channel is stored as (K, H, W) (TIFF has no one-sample "contig" layout); the reader adds C back
            images = acq.images if acq.images.shape[3] > 1 else acq.images[..., 0]
            tw.write(np.ascontiguousarray(images), photometric="minisblack",
                     planarconfig="contig" if images.ndim == 4 else None,
                     **_COMPRESSION, metadata={"skinps": json.dumps(header)})
            for name, arr in extra_series:
                tw.write(np.ascontiguousarray(arr), photometric="minisblack", **_COMPRESSION,
                         metadata={"skinps_series": name})
    return path


def _is_raw_capture(path: Path) -> bool:
    """True when ``path`` is what :mod:`napari_skinps.hardware` saved: a capture record, not a derived copy."""
    try:
        with tifffile.TiffFile(path) as tf:
            meta = tf.shaped_metadata
            header = json.loads(meta[0]["skinps"]) if meta and "skinps" in meta[0] else {}
    except Exception:  # noqa: BLE001 (not readable as ours: not a raw capture of ours either)
        return False
    extra = (header.get("metadata") or {}).get("extra") or {}
    # a calibrated or calibration-attached copy (skinps calibrate apply/attach) keeps the capture record but is
    # derived: only the file the capture wrote is raw
    return "capture" in extra and not ({"calibration_applied", "attached_calibration"} & set(extra))


def read_acquisition(path: str | os.PathLike, *, allow_incomplete: bool = False) -> Acquisition:
    """Read a ``.skinps.tif`` file written by :func:`write_acquisition`.

    The header is checked against the schema first (:func:`.header.read_header`, naming a bad field) and the
    memory the arrays need is compared with what is available before any pixel is read. An aborted or failed
    capture (``metadata.extra["capture"]["complete"]`` is false; its missing frames are zeros) is refused unless
    ``allow_incomplete``, so it is never reconstructed as if it were complete.
    """
    head = read_header(path)
    path, header = head.path, head.header
    k, h, w, c = head.images_shape
    check_memory(head.read_bytes, f"{path}: reading {k} × {w}×{h} px × {c} channel(s) {head.series['images'][1]}")
    try:
        meta = AcquisitionMetadata.from_dict(header.get("metadata"), stored_in=path)
    except AcquisitionError as exc:
        raise AcquisitionError(f"{path}: header field 'metadata': {exc}") from None
    capture = meta.extra.get("capture")
    if isinstance(capture, dict) and capture.get("complete") is False and not allow_incomplete:
        raise AcquisitionError(
            f"{path}: incomplete capture ({capture.get('frames_taken')} of {capture.get('frames_planned')} frames; "
            f"{capture.get('reason') or 'aborted'}); its missing frames are zeros — read it with "
            "allow_incomplete=True to inspect the frames that were taken")
    try:
        with tifffile.TiffFile(path) as tf:
            arrays = {name: tf.series[i].asarray() for i, name in enumerate(head.series)}
    except Exception as exc:  # a damaged TIFF can fail in struct, zlib, numpy or tifffile: report them all alike
        raise AcquisitionError(f"{path}: cannot read acquisition ({exc})") from exc
    images = arrays["images"]
    if images.ndim == 3:
        images = images[..., None]
    try:
        gt = None
        if any(n.startswith("gt_") for n in arrays):
            gt = GroundTruth(normals=arrays.get("gt_normals"), height_mm=arrays.get("gt_height_mm"),
                             mask=None if "gt_mask" not in arrays else arrays["gt_mask"] > 0)
        return Acquisition(
            images=images, channels=tuple(header["channels"]), light_dirs=header["light_dirs"],
            light_intensities=header.get("light_intensities"), exposure_times_s=header.get("exposure_times_s"),
            pixel_size_mm=header.get("pixel_size_mm"), mask=None if "mask" not in arrays else arrays["mask"] > 0,
            polariser=header.get("polariser"), metadata=meta, ground_truth=gt,
            saturation_level=header.get("saturation_level"))
    except AcquisitionError as exc:
        raise AcquisitionError(f"{path}: {exc}") from None


# ---------------------------------------------------------------------------------------------- height maps
def write_height_tiff(path: str | os.PathLike, height: np.ndarray, *, pixel_size_mm: float | None,
                      unit: str | None = None, overwrite: bool = False, extra: dict | None = None,
                      compress: bool = False) -> Path:
    """Write a (H, W) height map as float32 TIFF, atomically.

    The pixel size goes into the TIFF resolution tags (pixels per cm) so that Fiji/ImageJ and other readers
    show mm; the JSON description holds ``unit``, ``pixel_size_mm`` and ``extra``. NaN (outside the mask) is
    kept. Uncompressed by default, readable by any TIFF reader: zlib saves ~8 % on a float32 height map at
    ~50× the write time (``benchmarks/results/process.md``); ``compress=True`` writes zlib level 1 (files
    written either way, and those of earlier versions, read back alike).
    """
    height = np.asarray(height, dtype=np.float32)
    if height.ndim != 2:
        raise ExportError(f"height must be (H, W), got shape {height.shape}")
    unit = unit or ("mm" if pixel_size_mm else "px")
    tags = {}
    if pixel_size_mm:
        tags = {"resolution": (10.0 / pixel_size_mm, 10.0 / pixel_size_mm), "resolutionunit": "CENTIMETER"}
    with atomic_write(path, overwrite=overwrite) as tmp:
        tifffile.imwrite(tmp, height, photometric="minisblack", **(_COMPRESSION if compress else {}), **tags,
                         metadata={"unit": unit, "pixel_size_mm": pixel_size_mm, **(extra or {})})
    return Path(path)


def read_height_tiff(path: str | os.PathLike, *, height_unit: str | None = None
                     ) -> tuple[np.ndarray, float | None, str]:
    """``(height (H, W) float32, pixel_size_mm or None, unit)`` of a height TIFF.

    A file from :func:`write_height_tiff` (uncompressed or zlib, as every version wrote) says its unit. A plain
    TIFF from another tool (a profilometer export, Gwyddion) carries none, unless ImageJ's value unit
    (``vunit``); then ``height_unit`` (one of :data:`HEIGHT_UNITS`, the ``--height-unit`` option) must say it,
    because guessing makes heights 1000× wrong. Heights in m or µm are returned in mm (unit ``"mm"``).

    Raises
    ------
    HeightUnitError
        A file without a unit and no ``height_unit``, or an unknown unit; the message names the file.
    InsufficientMemoryError
        The declared size does not fit in the available memory (checked before reading).
    """
    path = Path(path)
    if height_unit is not None and height_unit not in HEIGHT_UNITS:
        raise HeightUnitError(f"--height-unit {height_unit!r}: must be one of {', '.join(HEIGHT_UNITS)}")
    try:
        with tifffile.TiffFile(path) as tf:
            s = tf.series[0]
            check_memory(np.prod(s.shape, dtype=float) * (s.dtype.itemsize + 4),
                         f"{path}: reading {s.shape} {s.dtype}")
            meta = (tf.shaped_metadata or [{}])[0] or {}
            unit = meta.get("unit") or (tf.imagej_metadata or {}).get("vunit") or height_unit
            height = tf.asarray().astype(np.float32, copy=False)
    except (SkinpsError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 (a damaged TIFF fails in struct, zlib, numpy or tifffile alike)
        raise ExportError(f"{path}: cannot read the height TIFF ({exc})") from exc
    if unit is None:
        raise HeightUnitError(f"{path}: the file does not say the unit of its heights (a plain TIFF from another "
                              f"tool?); give it: --height-unit {'|'.join(HEIGHT_UNITS)}")
    factor = _TO_MM.get(str(unit).lower())
    if factor is not None:
        height, unit = (height if factor == 1.0 else height * np.float32(factor)), "mm"
    return height, meta.get("pixel_size_mm"), str(unit)
