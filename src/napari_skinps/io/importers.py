"""Importers of other layouts (DiLiGenT, UW psmImages, a folder of images with a lights file), and a description
of any acquisition from its headers alone.

Each importer first makes a plan (files, lights, mask, metadata) from the small text files and the image
headers, checks the memory the images will take against what is available, and only then reads pixels; so
twelve 20000² PNGs are refused in a moment with the estimate, not after minutes with a ``MemoryError``.
:func:`describe_acquisition` (``skinps info``) uses the same plans and headers and reads no pixel at all.

Public objects
--------------
load_diligent         DiLiGenT ``pmsData`` object folder (Shi et al. 2016 [1]_).
load_uw_psm           UW psmImages list file (``<obj>.txt`` + ``lights.txt``).
load_image_folder     generic folder of images + a lights file.
detect_format         name of the layout a path holds.
load_acquisition      open any supported input.
describe_acquisition  what an input holds (lights, channels, size, dtype, pixel size, metadata), from headers.

References
----------
.. [1] Shi B. et al., "A Benchmark Dataset and Evaluation for Non-Lambertian and Uncalibrated Photometric
       Stereo", CVPR 2016, doi:10.1109/CVPR.2016.403 (DiLiGenT layout).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..acquisition import Acquisition, AcquisitionError, AcquisitionMetadata, GroundTruth
from ..errors import InputNotFoundError
from .imagefile import check_memory, image_header, read_image

__all__ = ["describe_acquisition", "detect_format", "load_acquisition", "load_diligent", "load_image_folder",
           "load_uw_psm"]

SUFFIX = ".skinps.tif"
_IMAGE_EXTS = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm", ".ppm")


def read_text(path: Path, what: str = "text file") -> str:
    """A small text file's content; undecodable bytes or a missing file are an error naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise AcquisitionError(f"{path}: {what} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except FileNotFoundError:
        raise InputNotFoundError(f"{path}: {what} not found") from None
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None


def _vectors(path: Path, n: int | None, what: str, *, count_line: bool = False) -> np.ndarray:
    """Rows of 3 numbers (``count_line``: after a first line holding their count, which must match)."""
    lines = [ln.split() for ln in read_text(path, what).splitlines() if ln.strip()]
    if count_line and lines and len(lines[0]) == 1:
        try:
            declared = int(lines[0][0])
        except ValueError:
            raise AcquisitionError(f"{path}: first line {lines[0][0]!r} must be the count of {what}") from None
        lines = lines[1:]
        if declared != len(lines):
            raise AcquisitionError(f"{path}: says {declared} {what} but holds {len(lines)}")
    if any(len(r) != 3 for r in lines):
        raise AcquisitionError(f"{path}: {what} need 3 numbers per line")
    try:
        rows = np.asarray(lines, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise AcquisitionError(f"{path}: {what} must be numbers") from None
    if n is not None and rows.shape[0] != n:
        raise AcquisitionError(f"{path}: {rows.shape[0]} {what} for {n} images")
    return rows


def _natural_key(path: Path):
    """Sort ``img2`` before ``img10``: digit runs compare as numbers."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


@dataclass
class _Plan:
    """What an import will read: image files, lights, mask, metadata (no pixels yet)."""

    files: list
    lights: np.ndarray
    metadata: AcquisitionMetadata
    intensities_file: Path | None = None
    mask_file: Path | None = None
    gt_file: Path | None = None
    pixel_size_mm: float | None = None
    headers: list = field(default_factory=list)

    def read_headers(self) -> list:
        """(shape, dtype) of every image, from the headers; they must agree."""
        if not self.files:
            raise AcquisitionError("no image files to read")
        heads = [image_header(f) for f in self.files]
        if len(set(heads)) != 1:
            details = ", ".join(f"{f.name}: {s} {d}" for f, (s, d) in zip(self.files, heads))
            raise AcquisitionError(f"images differ in size, channel count or bit depth ({details})")
        self.headers = heads
        return heads

    def image_bytes(self) -> int:
        shape, dtype = self.headers[0]
        return len(self.files) * math.prod(shape) * dtype.itemsize

    def load(self) -> Acquisition:
        (shape, dtype), k = self.read_headers()[0], len(self.files)
        check_memory(self.image_bytes(), f"{self.files[0].parent}: reading {k} images of {shape} {dtype}")
        stack = np.empty((k, *shape), dtype=dtype)
        for i, f in enumerate(self.files):
            img = read_image(f)
            if img.shape != shape or img.dtype != dtype:
                raise AcquisitionError(f"{f}: decodes as {img.shape} {img.dtype}, its header says {shape} {dtype}")
            stack[i] = img
        if stack.ndim == 3:
            images, channels = stack[..., None], ("white",)
        else:
            images, channels = stack[..., :3], ("red", "green", "blue")
        intens = None
        if self.intensities_file is not None:
            intens = _vectors(self.intensities_file, k, "light intensities")[:, : len(channels)]
        mask = None
        if self.mask_file is not None:
            m = read_image(self.mask_file)
            m = m.max(axis=2) if m.ndim == 3 else m
            if m.shape != shape[:2]:
                raise AcquisitionError(f"{self.mask_file}: mask is {m.shape}, images are {shape[:2]}")
            mask = m > 0
        gt = None
        if self.gt_file is not None:
            from scipy.io import loadmat

            mat = loadmat(self.gt_file)
            if "Normal_gt" not in mat:
                raise AcquisitionError(f"{self.gt_file}: no variable 'Normal_gt'")
            gt = GroundTruth(normals=mat["Normal_gt"].astype(np.float32), mask=mask)
        return Acquisition(images=images, channels=channels, light_dirs=self.lights, light_intensities=intens,
                           mask=mask, metadata=self.metadata, ground_truth=gt, pixel_size_mm=self.pixel_size_mm)


def _plan_diligent(folder: str | os.PathLike, **metadata) -> _Plan:
    folder = Path(folder)
    for name in ("filenames.txt", "light_directions.txt"):
        if not (folder / name).is_file():
            raise AcquisitionError(f"{folder}: not a DiLiGenT folder ({name} missing)")
    names = [ln.strip() for ln in read_text(folder / "filenames.txt", "file list").splitlines() if ln.strip()]
    files = [folder / n for n in names]
    meta = AcquisitionMetadata(source=f"DiLiGenT pmsData: {folder.name}", device="DiLiGenT (Shi et al. 2016)",
                               **metadata)
    opt = {n: folder / n if (folder / n).is_file() else None
           for n in ("light_intensities.txt", "mask.png", "Normal_gt.mat")}
    return _Plan(files, _vectors(folder / "light_directions.txt", len(files), "light directions"), meta,
                 intensities_file=opt["light_intensities.txt"], mask_file=opt["mask.png"],
                 gt_file=opt["Normal_gt.mat"])


def load_diligent(folder: str | os.PathLike, **metadata) -> Acquisition:
    """Import a DiLiGenT ``pmsData`` object folder, keeping 16 bits.

    Reads ``filenames.txt``, ``light_directions.txt`` (frame x right, y up, z toward camera: ours),
    ``light_intensities.txt`` (RGB per image), ``mask.png`` and, when present, ``Normal_gt.mat`` as ground truth.
    """
    return _plan_diligent(folder, **metadata).load()


def _plan_uw(list_file: str | os.PathLike, *, lights_file: str | os.PathLike | None = None, **metadata) -> _Plan:
    list_file = Path(list_file)
    if not list_file.is_file():
        raise InputNotFoundError(f"{list_file}: no such list file")
    lines = [ln.strip() for ln in read_text(list_file, "list file").splitlines() if ln.strip()]
    try:
        count = int(lines[0])
    except (IndexError, ValueError):
        raise AcquisitionError(f"{list_file}: first line must be the image count") from None
    entries = [list_file.parent / ln for ln in lines[1:]]
    mask_files = [p for p in entries if ".mask." in p.name]
    files = [p for p in entries if p not in mask_files]
    if len(files) != count:  # more or fewer: either way the list is not what its count line says
        raise AcquisitionError(f"{list_file}: says {count} images but lists {len(files)}")
    lights_file = Path(lights_file) if lights_file else list_file.parent / "lights.txt"
    if not lights_file.is_file():
        raise AcquisitionError(f"{list_file}: lights file {lights_file} not found")
    lights = _vectors(lights_file, count, "light directions", count_line=True)
    meta = AcquisitionMetadata(source=f"UW psmImages: {list_file.name}", device="UW CSE 455 psmImages", **metadata)
    return _Plan(files, lights, meta, mask_file=mask_files[0] if mask_files else None)


def load_uw_psm(list_file: str | os.PathLike, *, lights_file: str | os.PathLike | None = None,
                **metadata) -> Acquisition:
    """Import a UW psmImages object from its list file (``<obj>.txt``).

    The list file names the images (paths relative to its folder; its first line is their count, which must
    match) and, last, the mask (``*.mask.png``). Lights come from ``lights.txt`` beside it (first line: count,
    which must match too, then one direction per line, already in our frame: x right, y up, z toward the camera).
    """
    return _plan_uw(list_file, lights_file=lights_file, **metadata).load()


def _plan_folder(folder: str | os.PathLike, *, lights_file: str | os.PathLike | None = None,
                 pixel_size_mm: float | None = None, mask_file: str | os.PathLike | None = None,
                 **metadata) -> _Plan:
    folder = Path(folder)
    if not folder.is_dir():
        raise InputNotFoundError(f"{folder}: no such folder")
    if lights_file is None:
        lights_file = next((folder / c for c in ("lights.txt", "light_directions.txt") if (folder / c).is_file()),
                           None)
        if lights_file is None:
            raise AcquisitionError(f"{folder}: no lights file (lights.txt or light_directions.txt) beside the images; "
                                   "add one (one 'x y z' direction per image), or pass lights_file= in Python")
    all_images = sorted((p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_EXTS), key=_natural_key)
    masks = [p for p in all_images if "mask" in p.name.lower()]
    files = [p for p in all_images if p not in masks]
    if not files:
        raise AcquisitionError(f"{folder}: no images ({', '.join(_IMAGE_EXTS)})")
    lights = _vectors(Path(lights_file), len(files), "light directions", count_line=True)
    extra = {"files": [f.name for f in files], **metadata.pop("extra", {})}
    meta = AcquisitionMetadata(source=f"image folder: {folder.name}", extra=extra, **metadata)
    mpath = Path(mask_file) if mask_file else (masks[0] if masks else None)
    return _Plan(files, lights, meta, mask_file=mpath, pixel_size_mm=pixel_size_mm)


def load_image_folder(folder: str | os.PathLike, *, lights_file: str | os.PathLike | None = None,
                      pixel_size_mm: float | None = None, mask_file: str | os.PathLike | None = None,
                      **metadata) -> Acquisition:
    """Import a folder of images (sorted by name) with a lights file (one ``x y z`` line per image).

    The lights file defaults to ``lights.txt`` or ``light_directions.txt`` in the folder; a first line holding
    only the count is allowed (it must match). Files whose name contains ``mask`` are taken as the mask.
    """
    return _plan_folder(folder, lights_file=lights_file, pixel_size_mm=pixel_size_mm, mask_file=mask_file,
                        **metadata).load()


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


_PLANS = {"diligent": _plan_diligent, "uw_psm": _plan_uw, "folder": _plan_folder}


def load_acquisition(path: str | os.PathLike, **kwargs) -> Acquisition:
    """Open any supported acquisition: ``.skinps.tif``, DiLiGenT folder, UW list file, image folder."""
    fmt = detect_format(path)
    if fmt == "skinps":
        from .native import read_acquisition

        return read_acquisition(path, **kwargs)
    return _PLANS[fmt](path, **kwargs).load()


def describe_acquisition(path: str | os.PathLike, **kwargs) -> dict:
    """What an acquisition holds, from its headers and text files only (no pixel is read).

    Returns
    -------
    dict
        ``format``, ``shape`` (K, H, W, C), ``dtype``, ``channels``, ``pixel_size_mm``, ``mask`` (bool),
        ``ground_truth`` (bool), ``metadata`` (:class:`AcquisitionMetadata`), ``bytes`` (the images once read).
    """
    fmt = detect_format(path)
    if fmt == "skinps":
        from .header import read_header

        head = read_header(path)
        h = head.header
        return {"format": fmt, "shape": head.images_shape, "dtype": head.series["images"][1],
                "channels": tuple(h["channels"]), "pixel_size_mm": h.get("pixel_size_mm"),
                "mask": "mask" in head.series, "ground_truth": any(n.startswith("gt_") for n in head.series),
                "metadata": AcquisitionMetadata.from_dict(h.get("metadata"), stored_in=path),
                "bytes": head.read_bytes}
    plan = _PLANS[fmt](path, **kwargs)
    shape, dtype = plan.read_headers()[0]
    c = 1 if len(shape) == 2 else 3
    return {"format": fmt, "shape": (len(plan.files), *shape[:2], c), "dtype": dtype,
            "channels": ("white",) if c == 1 else ("red", "green", "blue"), "pixel_size_mm": plan.pixel_size_mm,
            "mask": plan.mask_file is not None, "ground_truth": plan.gt_file is not None,
            "metadata": plan.metadata, "bytes": plan.image_bytes()}
