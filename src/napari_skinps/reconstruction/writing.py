"""Writing a reconstruction: the public output layout (README "Output layout"), at once or channel by channel.

Public objects
--------------
write_reconstruction    write a :class:`~napari_skinps.reconstruction.pipeline.Reconstruction` atomically.
reconstruct_to_folder   reconstruct and write each channel as it is done (``skinps reconstruct``): the same files,
                        without holding every channel's maps at once.

Both are re-exported by :mod:`napari_skinps.reconstruction.pipeline`.
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from .. import __version__
from ..acquisition import CHANNELS, DERIVED_GREY

if TYPE_CHECKING:
    from ..acquisition import Acquisition
    from .pipeline import ChannelResult, Reconstruction, ReconstructionSettings

__all__ = ["reconstruct_to_folder", "write_reconstruction"]

_FIGURES = ("albedo.png", "normals.png", "height.png", "relief.png", "error.png")


def _versions() -> dict:
    import importlib.metadata as md

    out = {"napari-skinps": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "scikit-image", "tifffile", "opencv-python-headless"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def _looks_like_output(folder: Path) -> bool:
    """A folder written by :func:`write_reconstruction` (its report names us; only our entries inside)."""
    try:
        report = json.loads((folder / "report.json").read_text())
    except (OSError, ValueError):
        return False
    known = {"report.json", *_FIGURES, *CHANNELS, DERIVED_GREY}
    return "napari-skinps" in (report.get("software") or {}) and all(p.name in known for p in folder.iterdir())


def _not_ours(folder: Path) -> str | None:
    return None if _looks_like_output(folder) else "other files in it"


def _check_output_dir(out_dir: Path, *, overwrite: bool, protect) -> None:
    from ..io.output import check_output_folder

    check_output_folder(out_dir, overwrite=overwrite, inputs=protect, not_ours=_not_ours)


def _write_channel(d: Path, res, pixel_size_mm: float | None) -> dict:
    """Write one channel's files into the new folder ``d``; returns its entry of the report's ``"channels"``."""
    import tifffile

    from ..io.imagefile import write_image
    from ..io.native import write_height_tiff

    d.mkdir()
    # uncompressed: zlib saved ~8 % on these float maps at ~50× the write time (benchmarks/bench_process.py)
    np.save(d / "normals.npy", np.asarray(res.normals, dtype=np.float32))
    tifffile.imwrite(d / "albedo.tif", np.asarray(res.albedo, dtype=np.float32), photometric="minisblack")
    write_height_tiff(d / "height.tif", res.height, pixel_size_mm=pixel_size_mm, unit=res.height_unit,
                      extra={"channel": res.channel, "integrator": res.integrator})
    tifffile.imwrite(d / "n_lights.tif", np.asarray(res.normal_map.n_lights, dtype=np.uint16),
                     photometric="minisblack")
    write_image(d / "mask.png", res.mask.astype(np.uint8) * 255)
    return {"valid_pixels": int(res.mask.sum()),
            "height_range": [float(np.nanmin(res.height)), float(np.nanmax(res.height))],
            "mean_lights_used": float(res.normal_map.n_lights[res.mask].mean()), "integrator": res.integrator}


def _write_report(tmp: Path, rec: Reconstruction, channels: dict, errors: dict, *, source: str,
                  extra_report: dict | None, figures, include_provenance: bool) -> None:
    """``report.json`` (and the figures it names) of ``rec`` with the per-channel entries already computed."""
    from ..io.jsonio import json_text
    from ..io.privacy import export_calibration, export_metadata
    from .pipeline import RELIEF_SIGMA_MM

    acq = rec.acquisition
    report = {
        "software": _versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "input": {"source": source or acq.metadata.source, "shape": list(acq.shape),
                  "n_lights": acq.n_lights, "channels": list(acq.channels), "dtype": str(acq.images.dtype),
                  "pixel_size_mm": acq.pixel_size_mm,
                  "metadata": export_metadata(acq.metadata, include_provenance=include_provenance)},
        "parameters": rec.parameters,
        "calibration": export_calibration(acq.metadata.extra.get("calibration_applied"),
                                          include_provenance=include_provenance),
        "height_unit": rec.parameters.get("height_unit"),
        "timings_s": {"total": rec.timings_s.get("total"), **{ch: r.timings_s for ch, r in rec.results.items()}},
        "channels": channels,
        "errors_vs_ground_truth": errors,
        "relief_sigma_mm": RELIEF_SIGMA_MM,
    }
    if extra_report:
        report.update(extra_report)
    if figures is not None:
        report["figures"] = figures(rec, tmp)
    (tmp / "report.json").write_text(json_text(report), encoding="utf-8")


def write_reconstruction(rec: Reconstruction, out_dir: str | os.PathLike, *, overwrite: bool = False,
                         source: str = "", inputs=(), extra_report: dict | None = None,
                         figures: Callable[[Reconstruction, Path], list[str]] | None = None,
                         include_provenance: bool = False) -> Path:
    """Write the public output layout into ``out_dir`` (see README "Output layout").

    ``out_dir/<channel>/normals.npy`` (H, W, 3) float32, ``albedo.tif`` float32, ``height.tif`` float32 (pixel
    size in the resolution tags, unit in its description), ``n_lights.tif`` uint16 (the TIFFs uncompressed),
    ``mask.png``; ``out_dir/report.json``; with ``figures`` (e.g. :func:`napari_skinps.io.figures.write_figures`)
    the PNGs it writes, named in the report. Everything is written into a temporary folder beside ``out_dir`` and renamed into
    place at the end, so a failure leaves nothing half-written. Safety: a non-empty ``out_dir`` is refused
    unless ``overwrite``; even then only a previous napari-skinps output folder is replaced (swapped out,
    then deleted), never a folder holding anything else, one of ``inputs``, or the working/home folder.
    ``report.json`` carries the export policy's metadata (subject ID, site, date, device, file names:
    :mod:`napari_skinps.io.privacy`); ``include_provenance=True`` (``--include-provenance``) the full record.

    Returns the resolved output folder.
    """
    from ..io.output import output_folder
    from .pipeline import evaluate

    out_dir = Path(out_dir).resolve()
    _check_output_dir(out_dir, overwrite=overwrite, protect=inputs)  # before the work: fail fast
    with output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=_not_ours) as tmp:
        channels = {ch: _write_channel(tmp / ch, res, rec.pixel_size_mm) for ch, res in rec.results.items()}
        _write_report(tmp, rec, channels, evaluate(rec), source=source, extra_report=extra_report,
                      figures=figures, include_provenance=include_provenance)
    return out_dir


@dataclass(frozen=True, eq=False)
class _WrittenChannel:
    """What stays of a channel written by :func:`reconstruct_to_folder`: its full mask, timings and integrator, and
    its albedo, normals and height resampled to the figures' panel size when that is smaller (the figures resample
    them to the same size again, an exact copy, so they are drawn from the same pixels as from the full maps)."""

    channel: str
    normals: np.ndarray
    albedo: np.ndarray
    height: np.ndarray
    mask: np.ndarray
    height_unit: str
    timings_s: dict = field(default_factory=dict)
    integrator: str = ""


def reconstruct_to_folder(acq: Acquisition, settings: ReconstructionSettings | None, out_dir: str | os.PathLike, *,
                          progress=None, overwrite: bool = False, source: str = "", inputs=(),
                          extra_report: dict | None = None, figures: bool = True,
                          include_provenance: bool = False) -> tuple[Reconstruction, Path]:
    """:func:`~napari_skinps.reconstruction.pipeline.reconstruct` then :func:`write_reconstruction` (with
    :func:`~napari_skinps.io.figures.write_figures` when ``figures``), writing each channel into the temporary
    output folder as soon as it is done and keeping only what the report, the figures and the summary need: the
    peak memory is the input plus one channel's working set instead of every channel's maps
    (``benchmarks/bench_process.py``). The files are those :func:`write_reconstruction` writes; the output stays
    atomic. An acquisition with ground truth keeps every channel (its errors and error figure need the full
    normals).

    Returns
    -------
    (Reconstruction, Path)
        The reconstruction — without ground truth its channels hold the full masks, timings and integrators, and
        albedo, normals and height at the figures' panel size only (the full maps are in the folder) — and the
        resolved output folder.
    """
    from ..io.figures import _panel_shape, _resample, write_figures
    from ..io.output import output_folder
    from .pipeline import reconstruct

    draw = write_figures if figures else None
    if acq.ground_truth is not None:
        rec = reconstruct(acq, settings, progress=progress)
        return rec, write_reconstruction(rec, out_dir, overwrite=overwrite, source=source, inputs=inputs,
                                         extra_report=extra_report, figures=draw,
                                         include_provenance=include_provenance)
    out_dir = Path(out_dir).resolve()
    _check_output_dir(out_dir, overwrite=overwrite, protect=inputs)  # before the work: fail fast
    with output_folder(out_dir, overwrite=overwrite, inputs=inputs, not_ours=_not_ours) as tmp:
        channels = {}

        def written(res: ChannelResult, pixel_size_mm: float | None) -> _WrittenChannel:
            channels[res.channel] = _write_channel(tmp / res.channel, res, pixel_size_mm)
            shape = res.mask.shape
            small = (lambda a: _resample(a, shape)) if np.prod(_panel_shape(shape)) < np.prod(shape) else np.asarray
            return _WrittenChannel(res.channel, small(res.normals), small(res.albedo), small(res.height), res.mask,
                                   res.height_unit, res.timings_s, res.integrator)

        rec = reconstruct(acq, settings, progress=progress, on_channel=written)
        _write_report(tmp, rec, channels, {}, source=source, extra_report=extra_report, figures=draw,
                      include_provenance=include_provenance)
    return rec, out_dir
