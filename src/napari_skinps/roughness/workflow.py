"""The measurement stage end to end, Qt-free: what ``skinps measure`` and the "Wrinkles & roughness" dock both run.

Public objects
--------------
HeightSource          a height map with its pixel size, unit, valid mask, acquisition metadata and a description.
load_height_source    height TIFF, X3P file or reconstruction output folder (+ channel) -> HeightSource.
MeasurementOutputs    where the report (and optionally an X3P file and a mesh) go; checked before the work.
MeasurementRun        the result: the report, the source it was measured on and the files written.
detect_wrinkles       segment the wrinkles of a source (restricted to the ROIs, optionally seeded) -> labels.
run_measurement       source + :class:`~napari_skinps.roughness.measurement.MeasurementSettings` (+ ROIs, labels,
                      pixel size) -> :func:`~napari_skinps.roughness.measurement.measure` -> outputs.

Choices of the settings come from the registries (:data:`~napari_skinps.roughness.measurement.FORM_CHOICES`,
:data:`~napari_skinps.roughness.measurement.SEGMENTATION_CHOICES`, :data:`~napari_skinps.wrinkles.membership.
MEMBERSHIP_RULES`); the CLI's argparse choices and the dock's combos are built from them.

Pixel size. An override (``pixel_size_mm=``, CLI ``--pixel-size-mm``) replaces the source's; heights stored in
pixel units (a map reconstructed without a pixel size) are scaled to mm by it as well. A map without any pixel
size is refused: every parameter is in mm.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError, OutputExistsError, UsageError
from ..roi import ROI, parse_roi_spec, roi_masks
from .measurement import MeasurementError, MeasurementReport, MeasurementSettings, measure

__all__ = ["HeightSource", "MeasurementOutputs", "MeasurementRun", "detect_wrinkles", "load_height_source",
           "run_measurement"]

MESH_SUFFIXES = (".ply", ".stl")


@dataclass(frozen=True, eq=False)
class HeightSource:
    """A height map to measure.

    Parameters
    ----------
    height : (H, W) ndarray
        Heights in ``unit`` (NaN = invalid).
    pixel_size_mm : float or None
        Pixel pitch, mm; None when the source has none.
    unit : {"mm", "px"}
        ``"px"``: heights integrated without a pixel size (in pixel units).
    mask : (H, W) bool ndarray or None
        Valid pixels (e.g. a reconstruction's skin mask).
    metadata : dict
        Acquisition metadata (the report keeps only non-identifying fields).
    description : str
        What the map is (file name, layer name), written as the report's ``source``.
    path : Path or None
        The file or folder read, if any (an output must never replace it).
    """

    height: np.ndarray
    pixel_size_mm: float | None
    unit: str = "mm"
    mask: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    description: str = ""
    path: Path | None = None

    def with_pixel_size(self, pixel_size_mm: float | None) -> HeightSource:
        """This source at ``pixel_size_mm`` (None: unchanged); heights in pixel units are scaled to mm by it."""
        if pixel_size_mm is None:
            return self
        height = self.height * pixel_size_mm if self.unit == "px" else self.height
        return replace(self, height=height, pixel_size_mm=float(pixel_size_mm), unit="mm")


def load_height_source(path, channel: str | None = None, *, height_unit: str | None = None) -> HeightSource:
    """Read a height TIFF (:func:`napari_skinps.io.native.write_height_tiff`), an X3P file, or a reconstruction
    output folder (``channel``: default the one :func:`napari_skinps.interreflection.recommend.recommended_channel`
    names -- blue > green > white > red, the least flattened by interreflection, as the dock --; only that
    channel is read; the folder's mask and metadata come along).

    Raises
    ------
    FileNotFoundError
        No such file or folder.
    UsageError
        ``channel`` for a file, or a channel the folder does not have.
    MeasurementError
        Unsupported format, heights in a unit other than mm / px.
    """
    path = Path(path)
    if path.is_dir():
        from ..io import results

        from ..interreflection.recommend import recommended_channel

        available = list(results.read_reconstruction(path, channels=()).report.get("channels", {}))
        ch = channel or (recommended_channel(available)[0] if available else None)
        if ch not in available:
            raise UsageError(f"{path}: no channel {ch!r}; it has {', '.join(available) or 'none'}")
        rec = results.read_reconstruction(path, channels=[ch])  # one channel: 1 height + mask, not all
        return HeightSource(rec.heights[ch], rec.pixel_size_mm, "mm" if rec.pixel_size_mm else "px",
                            rec.masks[ch], rec.metadata.to_dict(), f"{path.name} [{ch}]", path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such file or folder")
    if channel is not None:
        raise UsageError(f"--channel applies to reconstruction folders, not to the file {path}")
    suffix = path.suffix.lower()
    if suffix == ".x3p":
        from ..io.x3p import read_x3p

        h, px, md = read_x3p(path)
        return HeightSource(h, px, "mm", None, md, path.name, path)
    if suffix in (".tif", ".tiff"):
        from ..io.native import read_height_tiff

        h, px, unit = read_height_tiff(path, height_unit=height_unit)  # a plain TIFF needs its unit said
        if unit not in ("mm", "px"):
            raise MeasurementError(f"{path}: heights are in {unit!r}; expected mm (or px without a pixel size)")
        return HeightSource(h, px, unit, None, {}, path.name, path)
    raise MeasurementError(f"{path}: unsupported input (expected a height .tif, an .x3p file or a reconstruction "
                           "folder)")


@dataclass(frozen=True)
class MeasurementOutputs:
    """Files a measurement writes, all or none (every one into a temporary first, moved into place together).

    Parameters
    ----------
    report : path-like
        The per-ROI CSV ``…/NAME.csv``; ``NAME.json`` and ``NAME_wrinkles.csv`` go beside it
        (:func:`napari_skinps.io.report.output_paths`).
    x3p : path-like, optional
        Also the heights as ISO 25178-72 X3P.
    mesh : path-like, optional
        Also a mesh of the heights (``.ply`` or ``.stl``).
    mesh_step : int
        Every N-th pixel for the mesh.
    overwrite : bool
        Replace existing files; otherwise any existing target is refused before the work.
    """

    report: Path
    x3p: Path | None = None
    mesh: Path | None = None
    mesh_step: int = 1
    overwrite: bool = False
    include_provenance: bool = False  # the full acquisition record in the JSON and X3P (io.privacy)

    def paths(self, *, wrinkles: bool = True) -> dict[str, Path]:
        """``{"csv", "json", ["wrinkles"], ["x3p"], ["mesh"]}`` -> the target paths."""
        from ..io.report import output_paths

        out = output_paths(self.report)
        if not wrinkles:
            del out["wrinkles"]
        out.update({k: Path(p) for k, p in (("x3p", self.x3p), ("mesh", self.mesh)) if p is not None})
        return out

    def check(self, inputs=()) -> None:
        """Refuse outputs that would fail or lose data, before minutes of work (not after).

        Raises
        ------
        UsageError
            A bad mesh name or step, two outputs on one file, an output replacing an input.
        FileNotFoundError, FileExistsError
            A missing output folder; an existing target without ``overwrite``.
        """
        from ..io.output import check_not_inputs

        targets = list(self.paths().values())
        if self.mesh is not None and Path(self.mesh).suffix.lower() not in MESH_SUFFIXES:
            raise UsageError(f"--mesh {self.mesh}: the file must end in .ply or .stl")
        if isinstance(self.mesh_step, bool) or not isinstance(self.mesh_step, int) or self.mesh_step < 1:
            raise UsageError(f"--mesh-step {self.mesh_step}: must be a positive integer (every N-th pixel)")
        resolved = [p.resolve() for p in targets]
        if len(set(resolved)) != len(resolved):
            raise UsageError(f"outputs {', '.join(map(str, targets))}: two of them are the same file")
        check_not_inputs(targets, inputs)  # io.output's one rule: not an input, nor inside an input folder
        missing = sorted({str(p.parent) for p in targets if not p.parent.is_dir()})
        if missing:
            raise InputNotFoundError(f"output folder(s) {', '.join(missing)} do not exist")
        existing = [str(p) for p in targets if p.exists()]
        if existing and not self.overwrite:
            raise OutputExistsError(f"{', '.join(existing)} exist(s); pass --overwrite to replace")

    def write(self, report: MeasurementReport, source: HeightSource) -> dict[str, Path]:
        """Write the report (and the X3P / mesh of ``source``) atomically; returns the files written."""
        from ..io.privacy import export_metadata
        from ..io.report import write_report
        from ..io.meshes import height_to_mesh, write_ply, write_stl
        from ..io.x3p import write_x3p

        h, px, mask = source.height, report.pixel_size_mm, source.mask
        extra = {}
        if self.x3p is not None:
            md = export_metadata(source.metadata, include_provenance=self.include_provenance)  # io.privacy
            extra["x3p"] = (Path(self.x3p), lambda tmp: write_x3p(tmp, h, pixel_size_mm=px, mask=mask, metadata=md,
                                                                 overwrite=True))
        if self.mesh is not None:  # built before anything is written: a failure here leaves no output
            mesh = height_to_mesh(h, pixel_size_mm=px, mask=mask, step=self.mesh_step)
            writer = write_ply if Path(self.mesh).suffix.lower() == ".ply" else write_stl
            extra["mesh"] = (Path(self.mesh), lambda tmp: writer(tmp, *mesh, overwrite=True))
        return write_report(report, self.report, overwrite=self.overwrite, source=source.description, extra=extra,
                            include_provenance=self.include_provenance)


@dataclass(frozen=True, eq=False)
class MeasurementRun:
    """What :func:`run_measurement` did: the report, the source as measured (mm) and the files written."""

    report: MeasurementReport
    source: HeightSource
    written: dict = field(default_factory=dict)


def _source(source, channel, pixel_size_mm, height_unit=None) -> HeightSource:
    if not isinstance(source, HeightSource):
        source = load_height_source(source, channel, height_unit=height_unit)
    elif channel is not None:
        raise UsageError("channel applies to reconstruction folders, not to a height map already loaded")
    source = source.with_pixel_size(pixel_size_mm)
    if source.pixel_size_mm is None:
        raise MeasurementError(f"{source.description or 'height map'}: the height map has no pixel size; pass "
                               "--pixel-size-mm (in the viewer: a layer scale in mm)")
    return source


def _rois(rois, pixel_size_mm) -> list[ROI] | None:
    """ROIs as given: ``ROI`` objects, or ROI specs (:func:`napari_skinps.roi.parse_roi_spec`: ``rect:`` in mm or
    a JSON file); None or empty = the whole map."""
    if not rois:
        return None
    if isinstance(rois, (str, os.PathLike)):
        rois = [rois]
    return [r for spec in rois
            for r in ([spec] if isinstance(spec, ROI) else parse_roi_spec(spec, pixel_size_mm=pixel_size_mm))]


def detect_wrinkles(source: HeightSource, settings: MeasurementSettings = MeasurementSettings(), *, rois=None,
                    seeds=None) -> np.ndarray:
    """Segment the wrinkles of ``source`` with ``settings.segmentation`` (restricted to the union of ``rois``).

    Parameters
    ----------
    source : HeightSource
        Heights in mm with a pixel size.
    settings : MeasurementSettings
        ``segmentation`` (not "none") and ``segmentation_params``.
    rois : sequence of ROI or ROI specs, optional
        Only pixels inside their union are searched.
    seeds : (N, 2) array_like, optional
        Pixel ``(row, col)`` points: only the wrinkles under them are kept.

    Returns
    -------
    (H, W) int32 ndarray
        Wrinkle labels (0 = background).
    """
    from ..wrinkles.segmentation import SegmentationError
    from .measurement import segment_in

    if settings.segmentation == "none":
        raise SegmentationError("segmentation is 'none': choose a segmentation method to detect wrinkles")
    source = _source(source, None, None)
    z = np.asarray(source.height, dtype=np.float64)
    valid = np.isfinite(z) if source.mask is None else np.isfinite(z) & np.asarray(source.mask, dtype=bool)
    rois = _rois(rois, source.pixel_size_mm)
    union = (np.logical_or.reduce(list(roi_masks(rois, z.shape)[0].values())) if rois
             else np.ones(z.shape, dtype=bool))
    return segment_in(z, valid, union, source.pixel_size_mm, settings, seeds=seeds)


def run_measurement(source, settings: MeasurementSettings = MeasurementSettings(), *, rois=None, labels=None,
                    channel: str | None = None, pixel_size_mm: float | None = None,
                    outputs: MeasurementOutputs | None = None, height_unit: str | None = None) -> MeasurementRun:
    """Measure a height map per ROI and (optionally) write the report: the whole ``skinps measure``.

    Parameters
    ----------
    source : path-like or HeightSource
        A height TIFF, X3P file or reconstruction folder (:func:`load_height_source`), or a map already loaded
        (the dock's height layer).
    settings : MeasurementSettings
        Form removal, cut-offs, segmentation (run when no ``labels`` are given), families, membership.
    rois : sequence of ROI or str, optional
        Evaluation areas: ``ROI`` objects or ROI specs (``"[NAME=]rect:r0,c0,r1,c1"`` in mm, or a JSON file);
        default the whole map.
    labels : (H, W) int array_like, optional
        Wrinkle labels (e.g. hand-corrected); no segmentation runs then.
    channel : str, optional
        Channel of a reconstruction folder.
    pixel_size_mm : float, optional
        Sets / overrides the pixel size (module docstring).
    outputs : MeasurementOutputs, optional
        Files to write; checked before the measurement, written after it (all or none).
    height_unit : str, optional
        Unit of a plain height TIFF that carries none (``--height-unit``, :data:`napari_skinps.io.native.HEIGHT_UNITS`).

    Returns
    -------
    MeasurementRun
    """
    source = _source(source, channel, pixel_size_mm, height_unit)
    if outputs is not None:
        outputs.check(inputs=[source.path] if source.path is not None else ())
    report = measure(source.height, pixel_size_mm=source.pixel_size_mm, rois=_rois(rois, source.pixel_size_mm),
                     labels=labels, settings=settings, mask=source.mask, metadata=source.metadata)
    written = {} if outputs is None else outputs.write(report, source)
    return MeasurementRun(report=report, source=source, written=written)
