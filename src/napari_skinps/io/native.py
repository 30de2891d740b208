"""Reading and writing acquisitions.

Public objects
--------------
write_acquisition   save an :class:`~napari_skinps.acquisition.Acquisition` as one ``.skinps.tif`` file.
read_acquisition    read a ``.skinps.tif`` file back.
load_acquisition    open any supported input: own format, DiLiGenT ``pmsData`` folder, UW psmImages list file,
                    or a folder of images with a lights file.
load_diligent       DiLiGenT ``pmsData`` object folder (Shi et al. 2016).
load_uw_psm         UW psmImages list file (``<obj>.txt`` + ``lights.txt``).
load_image_folder   generic folder of images + a lights file.
atomic_write        context manager: write to a temporary file, rename into place only on success.
detect_format       name of the layout a path holds.
write_height_tiff   a height map as float32 TIFF with its pixel size (resolution tags) and unit, atomically.
read_height_tiff    read it back: ``(height, pixel_size_mm, unit)``.
ExportError         bad input to a writer here, in :mod:`.x3p` or :mod:`.meshes` (a ``ValueError``).

The ``.skinps.tif`` format
--------------------------
One TIFF file (BigTIFF, zlib-compressed, lossless for uint8, uint16 and float32 images) with these series:

0. ``images``: (K, H, W, C) in the acquisition's dtype. Its ImageDescription is tifffile's JSON "shaped"
   description whose ``skinps`` entry is a JSON string with every other field: format version, channels,
   light_dirs, light_intensities, exposure_times_s, pixel_size_mm, polariser, saturation_level, metadata
   and the names of the series that follow.
1. optional ``mask``: (H, W) uint8 (0/255).
2. optional ``gt_normals``: (H, W, 3) float32; optional ``gt_height_mm``: (H, W) float32; optional ``gt_mask``.

Files are written to a temporary name in the target folder and linked into place only when complete, so a
crash leaves no half-written acquisition, and an existing file is never replaced unless ``overwrite=True``.

References
----------
.. [1] Shi B. et al., "A Benchmark Dataset and Evaluation for Non-Lambertian and Uncalibrated Photometric
       Stereo", CVPR 2016, doi:10.1109/CVPR.2016.403 (DiLiGenT layout).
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

__all__ = [
    "FORMAT_VERSION",
    "ExportError",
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

FORMAT_VERSION = 1
SUFFIX = ".skinps.tif"
# zlib level 1: lossless and ~10× faster to write than the default level, for files only ~10 % larger.
_COMPRESSION = {"compression": "zlib", "compressionargs": {"level": 1}}
_IMAGE_EXTS = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm")


class ExportError(SkinpsError, ValueError):
    """Bad input to a writer (height TIFF, X3P, mesh), or a damaged / unsupported exported file."""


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
        "format": "napari-skinps acquisition",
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

    An aborted or failed capture (``metadata.extra["capture"]["complete"]`` is false; its missing frames are
    zeros) is refused unless ``allow_incomplete``, so it is never reconstructed as if it were complete.
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such file")
    try:
        with tifffile.TiffFile(path) as tf:
            meta = tf.shaped_metadata
            if not meta or "skinps" not in meta[0]:
                raise AcquisitionError(f"{path}: not a napari-skinps acquisition (no 'skinps' header)")
            header = json.loads(meta[0]["skinps"])
            names = header.get("series", ["images"])
            if len(tf.series) < len(names):
                raise AcquisitionError(f"{path}: truncated file, {len(tf.series)} of {len(names)} series present")
            arrays = {name: tf.series[i].asarray() for i, name in enumerate(names)}
    except AcquisitionError:
        raise
    except Exception as exc:  # a damaged TIFF can fail in struct, zlib, numpy or tifffile: report them all alike
        raise AcquisitionError(f"{path}: cannot read acquisition ({exc})") from exc
    version = header.get("format_version")
    if version is None or version > FORMAT_VERSION:
        raise AcquisitionError(f"{path}: format version {version} is not supported (this reader: ≤ {FORMAT_VERSION})")
    images = arrays["images"]
    if images.ndim == 3:
        images = images[..., None]
    gt = None
    if any(n.startswith("gt_") for n in arrays):
        gt = GroundTruth(normals=arrays.get("gt_normals"), height_mm=arrays.get("gt_height_mm"),
                         mask=None if "gt_mask" not in arrays else arrays["gt_mask"] > 0)
    meta = AcquisitionMetadata.from_dict(header.get("metadata"), stored_in=path)
    capture = meta.extra.get("capture")
    if isinstance(capture, dict) and capture.get("complete") is False and not allow_incomplete:
        raise AcquisitionError(
            f"{path}: incomplete capture ({capture.get('frames_taken')} of {capture.get('frames_planned')} frames; "
            f"{capture.get('reason') or 'aborted'}); its missing frames are zeros — read it with "
            "allow_incomplete=True to inspect the frames that were taken")
    return Acquisition(
        images=images,
        channels=tuple(header["channels"]),
        light_dirs=header["light_dirs"],
        light_intensities=header.get("light_intensities"),
        exposure_times_s=header.get("exposure_times_s"),
        pixel_size_mm=header.get("pixel_size_mm"),
        mask=None if "mask" not in arrays else arrays["mask"] > 0,
        polariser=header.get("polariser"),
        metadata=meta,
        ground_truth=gt,
        saturation_level=header.get("saturation_level"),
    )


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


def read_height_tiff(path: str | os.PathLike) -> tuple[np.ndarray, float | None, str]:
    """``(height (H, W) float32, pixel_size_mm or None, unit)`` of a file from :func:`write_height_tiff`
    (uncompressed or zlib, as every version wrote)."""
    with tifffile.TiffFile(path) as tf:
        height = tf.asarray().astype(np.float32, copy=False)
        meta = (tf.shaped_metadata or [{}])[0] or {}
    return height, meta.get("pixel_size_mm"), meta.get("unit", "mm" if meta.get("pixel_size_mm") else "px")


# ---------------------------------------------------------------------------------------------- importers
def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read one image file keeping its bit depth: TIFF via tifffile, PNG/JPEG/BMP via OpenCV; colour as
    (H, W, 3) RGB (alpha dropped), grey as (H, W)."""
    return _read_image(Path(path))


def _read_image(path: Path) -> np.ndarray:
    """Read one image keeping its bit depth; colour as (H, W, 3) RGB."""
    import cv2  # OpenCV keeps 16-bit PNGs (Pillow drops them to 8 bits)

    if not path.is_file():
        raise InputNotFoundError(f"{path}: image file not found")
    if path.suffix.lower() in (".tif", ".tiff"):
        img = tifffile.imread(path)
    else:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise AcquisitionError(f"{path}: cannot decode image")
        if img.ndim == 3:
            img = img[..., 2::-1] if img.shape[2] >= 3 else img[..., 0]  # BGR(A) → RGB
    return np.ascontiguousarray(img)


def _read_mask(path: Path, shape) -> np.ndarray:
    m = _read_image(path)
    if m.ndim == 3:
        m = m.max(axis=2)
    if m.shape != tuple(shape):
        raise AcquisitionError(f"{path}: mask is {m.shape}, images are {tuple(shape)}")
    return m > 0


def _read_vectors(path: Path, n: int | None = None, what: str = "light directions") -> np.ndarray:
    try:
        rows = np.loadtxt(path, ndmin=2, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise AcquisitionError(f"{path}: cannot parse {what} ({exc})") from exc
    if rows.shape[1] != 3:
        raise AcquisitionError(f"{path}: {what} need 3 numbers per line, got {rows.shape[1]}")
    if n is not None and rows.shape[0] != n:
        raise AcquisitionError(f"{path}: {rows.shape[0]} {what} for {n} images")
    return rows


def _natural_key(path: Path):
    """Sort ``img2`` before ``img10``: digit runs compare as numbers."""
    import re

    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _stack_rgb(images: list[np.ndarray], files: list[Path]) -> tuple[np.ndarray, tuple[str, ...]]:
    shapes = {im.shape for im in images}
    if len(shapes) != 1:
        details = ", ".join(f"{f.name}: {im.shape}" for f, im in zip(files, images))
        raise AcquisitionError(f"images differ in size or channel count ({details})")
    dtypes = {im.dtype for im in images}
    if len(dtypes) != 1:
        raise AcquisitionError(f"images differ in bit depth: {sorted(map(str, dtypes))}")
    stack = np.stack(images)
    if stack.ndim == 3:
        return stack[..., None], ("white",)
    return stack[..., :3], ("red", "green", "blue")


def load_diligent(folder: str | os.PathLike, **metadata) -> Acquisition:
    """Import a DiLiGenT ``pmsData`` object folder, keeping 16 bits.

    Reads ``filenames.txt``, ``light_directions.txt`` (frame x right, y up, z toward camera: ours),
    ``light_intensities.txt`` (RGB per image), ``mask.png`` and, when present, ``Normal_gt.mat`` as ground truth.
    """
    folder = Path(folder)
    for name in ("filenames.txt", "light_directions.txt"):
        if not (folder / name).is_file():
            raise AcquisitionError(f"{folder}: not a DiLiGenT folder ({name} missing)")
    names = [ln.strip() for ln in (folder / "filenames.txt").read_text().splitlines() if ln.strip()]
    files = [folder / n for n in names]
    images, channels = _stack_rgb([_read_image(f) for f in files], files)
    lights = _read_vectors(folder / "light_directions.txt", len(files))
    intens = None
    if (folder / "light_intensities.txt").is_file():
        intens = _read_vectors(folder / "light_intensities.txt", len(files), "light intensities")
        intens = intens[:, : len(channels)]
    mask = _read_mask(folder / "mask.png", images.shape[1:3]) if (folder / "mask.png").is_file() else None
    gt = None
    if (folder / "Normal_gt.mat").is_file():
        from scipy.io import loadmat

        mat = loadmat(folder / "Normal_gt.mat")
        if "Normal_gt" not in mat:
            raise AcquisitionError(f"{folder / 'Normal_gt.mat'}: no variable 'Normal_gt'")
        gt = GroundTruth(normals=mat["Normal_gt"].astype(np.float32), mask=mask)
    meta = AcquisitionMetadata(source=f"DiLiGenT pmsData: {folder.name}", device="DiLiGenT (Shi et al. 2016)",
                               **metadata)
    return Acquisition(images=images, channels=channels, light_dirs=lights, light_intensities=intens,
                       mask=mask, metadata=meta, ground_truth=gt)


def load_uw_psm(list_file: str | os.PathLike, *, lights_file: str | os.PathLike | None = None,
                **metadata) -> Acquisition:
    """Import a UW psmImages object from its list file (``<obj>.txt``).

    The list file names the 12 images (paths relative to its folder) and, last, the mask
    (``*.mask.png``). Lights come from ``lights.txt`` beside it (first line: count, then one direction per
    line, already in our frame: x right, y up, z toward the camera).
    """
    list_file = Path(list_file)
    if not list_file.is_file():
        raise InputNotFoundError(f"{list_file}: no such list file")
    lines = [ln.strip() for ln in list_file.read_text().splitlines() if ln.strip()]
    try:
        count = int(lines[0])
    except (IndexError, ValueError):
        raise AcquisitionError(f"{list_file}: first line must be the image count") from None
    entries = [list_file.parent / ln for ln in lines[1:]]
    mask_files = [p for p in entries if ".mask." in p.name]
    files = [p for p in entries if p not in mask_files][:count]
    if len(files) != count:
        raise AcquisitionError(f"{list_file}: says {count} images but lists {len(files)}")
    lights_file = Path(lights_file) if lights_file else list_file.parent / "lights.txt"
    if not lights_file.is_file():
        raise AcquisitionError(f"{list_file}: lights file {lights_file} not found")
    tokens = lights_file.read_text().split()[1:]
    try:
        lights = np.asarray(tokens, dtype=np.float64)
    except ValueError:
        raise AcquisitionError(f"{lights_file}: light directions must be numbers") from None
    if lights.size % 3:
        raise AcquisitionError(f"{lights_file}: {lights.size} numbers after the count; need 3 per light")
    lights = lights.reshape(-1, 3)
    if lights.shape[0] != count:
        raise AcquisitionError(f"{lights_file}: {lights.shape[0]} light directions for {count} images")
    images, channels = _stack_rgb([_read_image(f) for f in files], files)
    mask = _read_mask(mask_files[0], images.shape[1:3]) if mask_files else None
    meta = AcquisitionMetadata(source=f"UW psmImages: {list_file.name}", device="UW CSE 455 psmImages",
                               **metadata)
    return Acquisition(images=images, channels=channels, light_dirs=lights, mask=mask, metadata=meta)


def load_image_folder(folder: str | os.PathLike, *, lights_file: str | os.PathLike | None = None,
                      pixel_size_mm: float | None = None, mask_file: str | os.PathLike | None = None,
                      **metadata) -> Acquisition:
    """Import a folder of images (sorted by name) with a lights file (one ``x y z`` line per image).

    The lights file defaults to ``lights.txt`` or ``light_directions.txt`` in the folder; a first line holding
    only the count is allowed. Files whose name contains ``mask`` are taken as the mask.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputNotFoundError(f"{folder}: no such folder")
    if lights_file is None:
        for cand in ("lights.txt", "light_directions.txt"):
            if (folder / cand).is_file():
                lights_file = folder / cand
                break
        else:
            raise AcquisitionError(f"{folder}: no lights file (lights.txt or light_directions.txt) beside the images; "
                                   "add one (one 'x y z' direction per image), or pass lights_file= in Python")
    lights_file = Path(lights_file)
    all_images = sorted((p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_EXTS), key=_natural_key)
    masks = [p for p in all_images if "mask" in p.name.lower()]
    files = [p for p in all_images if p not in masks]
    if not files:
        raise AcquisitionError(f"{folder}: no images ({', '.join(_IMAGE_EXTS)})")
    tokens = lights_file.read_text().split()
    if len(tokens) % 3 == 1:  # leading count line
        tokens = tokens[1:]
    try:
        lights = np.asarray(tokens, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise AcquisitionError(f"{lights_file}: expected 3 numbers per light") from None
    if lights.shape[0] != len(files):
        raise AcquisitionError(f"{lights_file}: {lights.shape[0]} light directions for {len(files)} images")
    images, channels = _stack_rgb([_read_image(f) for f in files], files)
    mpath = Path(mask_file) if mask_file else (masks[0] if masks else None)
    mask = _read_mask(mpath, images.shape[1:3]) if mpath else None
    extra = {"files": [f.name for f in files], **metadata.pop("extra", {})}
    meta = AcquisitionMetadata(source=f"image folder: {folder.name}", extra=extra, **metadata)
    return Acquisition(images=images, channels=channels, light_dirs=lights, mask=mask,
                       pixel_size_mm=pixel_size_mm, metadata=meta)


def detect_format(path: str | os.PathLike) -> str:
    """``"skinps"``, ``"diligent"``, ``"uw_psm"`` or ``"folder"``; raises for anything else."""
    path = Path(path)
    if path.is_file():
        if path.name.endswith((".tif", ".tiff")):
            return "skinps"
        if path.suffix == ".txt":
            return "uw_psm"
        raise AcquisitionError(f"{path}: unsupported file type (expected {SUFFIX} or a UW list .txt)")
    if path.is_dir():
        if (path / "filenames.txt").is_file() and (path / "light_directions.txt").is_file():
            return "diligent"
        return "folder"
    raise InputNotFoundError(f"{path}: no such file or folder")


def load_acquisition(path: str | os.PathLike, **kwargs) -> Acquisition:
    """Open any supported acquisition: ``.skinps.tif``, DiLiGenT folder, UW list file, image folder."""
    fmt = detect_format(path)
    loader = {"skinps": read_acquisition, "diligent": load_diligent, "uw_psm": load_uw_psm,
              "folder": load_image_folder}[fmt]
    return loader(path, **kwargs)
