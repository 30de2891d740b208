"""Per-ROI measurement of a height map: ISO 25178 areal parameters, fractal dimension and wrinkle statistics.

Public objects
--------------
MeasurementSettings   frozen record of how to measure. It, FORM_CHOICES, SEGMENTATION_CHOICES and MeasurementError
                      live in :mod:`napari_skinps.roughness.settings` and are re-exported here.
measure               height map (+ ROIs, optional labels) -> MeasurementReport.
MeasurementReport     frozen record: one RoiMeasurement per ROI, the per-wrinkle table, labels, settings, metadata.
RoiMeasurement        frozen record: ROI geometry (mm), ``values`` / ``units`` / ``groups`` of every number.
FORM_CHOICES          ``"none"``, ``"plane"``, ``"polynomial"`` (F-operator, :func:`napari_skinps.roughness.filters.remove_form`).
SEGMENTATION_CHOICES  ``"none"`` and the methods of :data:`napari_skinps.wrinkles.segmentation.SEGMENTATION_METHODS`.
MEMBERSHIP_RULES      wrinkle-to-ROI rules ``"centroid"`` / ``"overlap"`` (from :mod:`napari_skinps.wrinkles.membership`).
segment_in            wrinkle labels on the valid pixels of an ROI union (shared with the dock's "Detect").
ROI_QUANTITIES        name -> (group, unit) of the non-ISO per-ROI numbers (area, wrinkles, fractal fits).
MeasurementError      raised for invalid inputs (a ``ValueError``).

Pipeline (ISO 25178-3 specification operator, per ROI = evaluation area)
------------------------------------------------------------------------
1. Valid pixels: finite heights inside the optional ``mask`` (NaN heights are invalid, never zero) and inside
   the ROI (:func:`napari_skinps.roi.roi_mask`: pixel centres inside the polygon, clipped to the map).
2. F-operator: least-squares plane / polynomial fitted on the ROI's valid pixels only and subtracted.
3. S-filter (λs, low-pass) and L-filter (λc, high-pass), ISO 16610-61 Gaussians (thesis eq. 4.2) applied with the
   ROI as mask (masked normalised convolution: no data from outside the ROI enter). Both -> S-L surface
   (band-pass); λc only -> S-L surface without S-filter; λs only -> S-F surface; neither -> the F-surface.
4. :func:`napari_skinps.roughness.areal.areal_parameters` and both fractal estimators on that surface.
5. Wrinkles: :func:`napari_skinps.wrinkles.segmentation.segment_wrinkles` on the whole map restricted to the union of the
   ROIs (or the caller's ``labels``), then :func:`napari_skinps.wrinkles.metrics.measure_wrinkles` on the heights.
   A wrinkle belongs to an ROI by the ``membership`` rule: ``"centroid"`` (default) -- the pixel nearest to the
   wrinkle's centroid (mean row, col of its pixels) lies in the ROI; ``"overlap"`` -- at least half of its pixels
   lie in the ROI. Count, density (wrinkles per cm² of valid ROI area) and the whole-wrinkle totals
   ``wrinkle_total_length`` / ``wrinkle_total_volume`` use the member wrinkles, whole; the numbers clipped to the
   ROI -- ``wrinkle_area_fraction`` (share of the ROI's valid pixels that are wrinkle pixels),
   ``wrinkle_length_in_roi`` and ``wrinkle_volume_in_roi`` (:func:`napari_skinps.wrinkles.metrics.totals_in_region`)
   -- count every wrinkle's pixels inside the ROI only, so a 25 mm ROI across a 48 mm wrinkle reports 25 mm in
   the ROI and 48 mm whole.

Errors: an ROI with fewer than 16 valid pixels ("all-invalid"), a cut-off larger than the shorter side of the
bounding box of an ROI's valid pixels (names the ROI, its size and the cut-off), a labels array whose shape differs
from the map, a missing pixel size.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np
from scipy import fft

from .. import __version__
from ..errors import UnknownNameError
from .filters import areal_filter, remove_form
from .fractal import FRACTAL_METHODS, fractal_dimension
from ..roi import ROI, RoiMask, roi_mask
from .result import RoughnessError
from .areal import AREAL_FAMILIES, AREAL_PARAMETERS, areal_parameters
from ..wrinkles.membership import MEMBERSHIP_RULES, label_geometry, wrinkle_roi_numbers
from .settings import FORM_CHOICES, SEGMENTATION_CHOICES, MeasurementError, MeasurementSettings, opt_positive

__all__ = ["FORM_CHOICES", "MEMBERSHIP_RULES", "ROI_QUANTITIES", "SEGMENTATION_CHOICES", "MeasurementError",
           "MeasurementReport", "MeasurementSettings", "RoiMeasurement", "measure", "segment_in"]


#: per-ROI numbers besides the ISO 25178-2 parameters: name -> (group, unit).
ROI_QUANTITIES = {
    "area": ("area", "mm2"), "n_valid": ("area", "px"), "valid_fraction": ("area", "%"),
    "wrinkle_count": ("wrinkles", "1"), "wrinkle_density": ("wrinkles", "1/cm2"),
    "wrinkle_area_fraction": ("wrinkles", "%"), "wrinkle_total_length": ("wrinkles", "mm"),
    "wrinkle_total_volume": ("wrinkles", "mm3"), "wrinkle_length_in_roi": ("wrinkles", "mm"),
    "wrinkle_volume_in_roi": ("wrinkles", "mm3"),
}
for _m in FRACTAL_METHODS:
    ROI_QUANTITIES.update({f"D_{_m}": ("fractal", "1"), f"D_{_m}_r_squared": ("fractal", "1"),
                           f"D_{_m}_scale_min": ("fractal", "mm"), f"D_{_m}_scale_max": ("fractal", "mm")})

_MIN_VALID = 16  # fewer valid pixels cannot give slopes, ACF or a material-ratio curve worth reporting


@dataclass(frozen=True, eq=False)
class RoiMeasurement:
    """Numbers of one ROI.

    Parameters
    ----------
    roi : ROI
        Geometry (pixel coordinates); ``vertices_mm`` holds them in mm.
    vertices_mm : (N, 2) ndarray
        ``(row_mm, col_mm)`` vertices.
    values, units, groups : Mapping[str, ...]
        Every per-ROI number by name (ISO names for the areal parameters; :data:`ROI_QUANTITIES` for the rest),
        its unit and its group (``"area"``, ``"height"``, ``"hybrid"``, ``"spatial"``, ``"functional"``,
        ``"fractal"``, ``"wrinkles"``). NaN = not computable (see ``warnings``).
    wrinkle_labels : tuple of int
        Labels of the member wrinkles.
    notes : Mapping[str, object]
        Computation notes of the areal parameters (``Str_upper_bound``, ``Std_spectrum_peak_deg``, ...).
    clipped : bool
        The ROI extended beyond the map and was clipped.
    warnings : tuple of str
    """

    roi: ROI
    vertices_mm: np.ndarray
    values: Mapping[str, float]
    units: Mapping[str, str]
    groups: Mapping[str, str]
    wrinkle_labels: tuple = ()
    notes: Mapping[str, object] = field(default_factory=dict)
    clipped: bool = False
    warnings: tuple = ()

    @property
    def name(self) -> str:
        return self.roi.name

    def __getitem__(self, name: str) -> float:
        try:
            return self.values[name]
        except KeyError:
            raise UnknownNameError(f"ROI {self.name!r} has no value {name!r}; available: {', '.join(self.values)}") from None


@dataclass(frozen=True, eq=False)
class MeasurementReport:
    """Result of :func:`measure`.

    Parameters
    ----------
    rois : tuple of RoiMeasurement
    wrinkles : Mapping[str, (n,) ndarray]
        Per-wrinkle columns of :func:`napari_skinps.wrinkles.metrics.measure_wrinkles` plus ``"label"`` and ``"rois"``
        (the names of the ROIs the wrinkle belongs to, ``";"``-separated).
    wrinkle_units : Mapping[str, str]
    labels : (H, W) int32 ndarray or None
        Wrinkle labels used (0 = background), None when segmentation is off and no labels were given.
    settings : MeasurementSettings
    pixel_size_mm : float
    shape : (int, int)
    metadata : dict
        Acquisition metadata passed by the caller (the report writer keeps only non-identifying fields).
    labels_source : str
        ``"given"`` (caller's labels, e.g. hand-corrected), the segmentation method that made them, or ``"none"``.
    software_version : str
    warnings : tuple of str
        All warnings (clipped ROIs, parameters that could not be computed).
    """

    rois: tuple
    wrinkles: Mapping[str, np.ndarray]
    wrinkle_units: Mapping[str, str]
    labels: np.ndarray | None
    settings: MeasurementSettings
    pixel_size_mm: float
    shape: tuple
    metadata: dict = field(default_factory=dict)
    labels_source: str = "none"
    software_version: str = __version__
    warnings: tuple = ()

    def roi(self, name: str) -> RoiMeasurement:
        """The :class:`RoiMeasurement` called ``name``."""
        for r in self.rois:
            if r.name == name:
                return r
        raise UnknownNameError(f"no ROI {name!r}; ROIs: {', '.join(r.name for r in self.rois)}")


# --- helpers ------------------------------------------------------------------------------------------------
def _check_inputs(height_mm, pixel_size_mm, mask, labels):
    if pixel_size_mm is None:
        raise MeasurementError("pixel_size_mm is missing: the map's pixel size (mm) is needed for every "
                               "parameter; pass pixel_size_mm= (CLI: --pixel-size-mm)")
    dx = opt_positive("pixel_size_mm", pixel_size_mm)
    z = np.asarray(height_mm)
    if z.ndim != 2 or min(z.shape) < 2 or not np.issubdtype(z.dtype, np.number) or np.iscomplexobj(z):
        raise MeasurementError(f"height_mm must be a real (H, W) array with H, W >= 2, got shape {z.shape}, "
                               f"dtype {z.dtype}")
    z = z.astype(np.float64)
    valid = np.isfinite(z)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != z.shape:
            raise MeasurementError(f"mask shape {mask.shape} does not match height_mm shape {z.shape}")
        valid &= mask.astype(bool)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != z.shape:
            raise MeasurementError(f"labels shape {labels.shape} does not match height_mm shape {z.shape}; "
                                   f"use the Labels layer drawn on this height map")
        if not np.issubdtype(labels.dtype, np.integer) or (labels.size and labels.min() < 0):
            raise MeasurementError(f"labels must be non-negative integers (0 = background), got dtype "
                                   f"{labels.dtype}")
        labels = labels.astype(np.int32, copy=False)
    return z, valid, dx, labels


def _check_cutoffs(rm, valid_roi, dx, settings):
    rows, cols = np.flatnonzero(valid_roi.any(axis=1)), np.flatnonzero(valid_roi.any(axis=0))
    h_mm, w_mm = (rows[-1] - rows[0] + 1) * dx, (cols[-1] - cols[0] + 1) * dx
    for label, lam in (("cutoff_mm (λc)", settings.cutoff_mm), ("short_cutoff_mm (λs)", settings.short_cutoff_mm)):
        if lam is not None and lam > min(h_mm, w_mm):
            raise MeasurementError(f"{label} = {lam:g} mm is larger than ROI {rm.roi.name!r} "
                                   f"({h_mm:.3g} × {w_mm:.3g} mm of valid pixels); use a cut-off below "
                                   f"{min(h_mm, w_mm):.3g} mm or a larger ROI")
    return (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))


def _scale_limited(z, valid, dx, settings):
    """F-operator then S-/L-filter on a cropped ROI (NaN outside ``valid``)."""
    zf = np.where(valid, z, np.nan)
    if settings.form != "none":
        zf = remove_form(zf, method=settings.form, degree=settings.form_degree, mask=valid)
    ls, lc = settings.short_cutoff_mm, settings.cutoff_mm
    if lc is not None:
        kind = "bandpass" if ls is not None else "highpass"
        zf = areal_filter(zf, cutoff_mm=lc, short_cutoff_mm=ls, kind=kind, pixel_size_mm=dx, mask=valid)
    elif ls is not None:
        zf = areal_filter(zf, cutoff_mm=ls, kind="lowpass", pixel_size_mm=dx, mask=valid)
    return zf


def _fractal_values(sl, ok, dx, methods, name):
    values, warns = {}, []
    for m in methods:
        try:
            fr = fractal_dimension(sl, pixel_size_mm=dx, method=m, mask=ok)
            vals = (fr.D, fr.r_squared, *fr.scale_range_mm)
            if fr.warning:  # a number that means nothing for this map is not reported (fractal module docstring)
                vals = (math.nan, *vals[1:])
                warns.append(f"ROI {name!r}: D_{m} not reported (it would read {fr.D:.3f}): {fr.warning}")
        except RoughnessError as exc:
            vals = (math.nan,) * 4
            warns.append(f"ROI {name!r}: fractal dimension ({m}) not computed: {exc}")
        values.update(zip((f"D_{m}", f"D_{m}_r_squared", f"D_{m}_scale_min", f"D_{m}_scale_max"), vals))
    return values, warns


def segment_in(z, valid, union, dx, settings, *, seeds=None):
    """Wrinkle labels of ``settings.segmentation`` on the valid pixels inside ``union`` (what :func:`measure` and
    :func:`napari_skinps.roughness.workflow.detect_wrinkles` run)."""
    from ..wrinkles.segmentation import SegmentationParams, segment_wrinkles

    p = settings.segmentation_params
    params = SegmentationParams(**p) if isinstance(p, dict) else p
    return segment_wrinkles(np.where(valid, z, np.nan), pixel_size_mm=dx, method=settings.segmentation,
                            params=params, mask=valid & union, seeds=seeds)


def _wrinkle_table(z, valid, labels, dx, settings):
    from ..wrinkles.metrics import WRINKLE_COLUMNS, measure_wrinkles  # scikit-image: only when measuring wrinkles

    kw = {}
    if settings.wrinkle_reference_cutoff_mm is not None:
        kw["reference_cutoff_mm"] = settings.wrinkle_reference_cutoff_mm
    cols, fields = measure_wrinkles(np.where(valid, z, np.nan), labels, pixel_size_mm=dx, mask=valid,
                                    return_fields=True, **kw)
    return {k: np.asarray(v) for k, v in cols.items()}, dict(WRINKLE_COLUMNS), fields


def _areal_numbers(z, roi_ok, box, dx, settings, name):
    """Area, ISO 25178-2 and fractal numbers of one ROI -> (values, groups, notes, warnings)."""
    sub_ok = roi_ok[box]
    sl = _scale_limited(z[box], sub_ok, dx, settings)
    ok = sub_ok & np.isfinite(sl)
    # the ACF / spectra are large FFTs: let scipy.fft use every core for this call only (scoped context)
    # the no-relief check compares Sq with the heights before form removal (which flattens a plane to ~1e-16)
    scale = float(np.max(np.abs(z[box][sub_ok])))
    with fft.set_workers(os.cpu_count() or 1):
        try:
            ar = areal_parameters(sl, pixel_size_mm=dx, mask=ok, families=settings.families, height_scale_mm=scale)
        except RoughnessError as exc:
            raise MeasurementError(f"ROI {name!r}: {exc}") from exc
    values, groups = {}, {}
    for fam in settings.families or AREAL_FAMILIES:
        for k in AREAL_FAMILIES[fam][1]:
            values[k], groups[k] = ar.values[k], fam
    fv, warns = _fractal_values(sl, ok, dx, settings.fractal_methods, name)
    values.update(fv)
    notes = {k: v for k, v in ar.settings.items()
             if k in ("Str_upper_bound", "Std_spectrum_peak_deg", "acf_threshold", "p_percent", "q_percent")}
    return values, groups, notes, warns


def _whole_map(shape) -> ROI:
    """The default ROI: the rectangle through the outer pixel edges (every pixel centre inside)."""
    h, w = shape[0] - 0.5, shape[1] - 0.5
    return ROI([[-0.5, -0.5], [-0.5, w], [h, w], [h, -0.5]], kind="rectangle", name="map")


def _roi_masks(rois, valid, dx, settings):
    rois = list(rois)
    if not rois or not all(isinstance(r, ROI) for r in rois):
        raise MeasurementError("rois must be a non-empty sequence of napari_skinps.roi.ROI (or None)")
    names = [r.name for r in rois]
    if len(set(names)) != len(names):
        raise MeasurementError(f"ROI names must be unique, got {names}")
    out = []
    whole = _whole_map(valid.shape).vertices_px
    for r in rois:
        if r.kind == "rectangle" and r.vertices_px.shape == whole.shape and np.array_equal(r.vertices_px, whole):
            # the default ROI holds every pixel centre: no polygon rasterisation (0.15-0.6 s at 1000²)
            rm = RoiMask(r, np.ones(valid.shape, bool), valid.size, bbox=(slice(0, valid.shape[0]),
                                                                            slice(0, valid.shape[1])))
        else:
            rm = roi_mask(r, valid.shape)
        n_ok = int(np.count_nonzero(rm.mask & valid))
        if n_ok < _MIN_VALID:
            raise MeasurementError(f"ROI {r.name!r} has {n_ok} valid pixel(s) of {rm.n_pixels} (NaN heights or "
                                   f"outside the mask); need at least {_MIN_VALID}. Move the ROI onto valid skin")
        out.append((rm, _check_cutoffs(rm, rm.mask & valid, dx, settings)))
    return out


# --- measure ------------------------------------------------------------------------------------------------
def measure(height_mm, *, pixel_size_mm: float, rois=None, labels=None,
            settings: MeasurementSettings = MeasurementSettings(), mask=None,
            metadata: dict | None = None) -> MeasurementReport:
    """Measure areal parameters, fractal dimension and wrinkles of a height map per ROI.

    Parameters
    ----------
    height_mm : (H, W) array_like of float
        Height map in mm (z toward the camera); NaN = invalid pixel.
    pixel_size_mm : float
        Pixel pitch in mm (square pixels). ``None`` raises: every parameter needs it.
    rois : sequence of ROI, optional
        Evaluation areas (:mod:`napari_skinps.roi`); default: one rectangle ``"map"`` through the outer pixel
        edges (every pixel).
    labels : (H, W) int array_like, optional
        Wrinkle labels (0 = background, e.g. a hand-corrected napari Labels layer). When given, no automatic
        segmentation runs; otherwise ``settings.segmentation`` decides.
    settings : MeasurementSettings
        Form removal, cut-offs, segmentation, families, membership rule.
    mask : (H, W) array_like of bool, optional
        Valid pixels of the reconstruction (e.g. the skin mask); combined with the finite heights.
    metadata : dict, optional
        Acquisition metadata (subject ID, site, date, ...), copied into the report.

    Returns
    -------
    MeasurementReport

    Raises
    ------
    MeasurementError
        Missing pixel size, bad shapes (height, mask, labels), an ROI whose pixels are all invalid or too few
        (< 16), a cut-off larger than an ROI.
    RoiError
        Empty ROI, ROI entirely outside the map.

    Examples
    --------
    >>> from napari_skinps.roi import rectangle
    >>> y, x = np.mgrid[:200, :200] * 0.01
    >>> z = 0.01 * np.sin(2 * np.pi * x / 0.5)
    >>> rep = measure(z, pixel_size_mm=0.01, rois=[rectangle(0, 0, 1.99, 1.99, pixel_size_mm=0.01)],
    ...               settings=MeasurementSettings(form="none", segmentation="none", fractal_methods=()))
    >>> round(rep.rois[0]["Sa"] / (2 * 0.01 / np.pi), 2)   # sinusoid: Sa = 2A/π
    1.0
    """
    if not isinstance(settings, MeasurementSettings):
        raise MeasurementError(f"settings must be a MeasurementSettings, got {type(settings).__name__}")
    z, valid, dx, labels = _check_inputs(height_mm, pixel_size_mm, mask, labels)
    masks = _roi_masks([_whole_map(z.shape)] if rois is None else rois, valid, dx, settings)
    source = "none" if labels is None else "given"
    if labels is None and settings.segmentation != "none":
        source = settings.segmentation
        union = np.logical_or.reduce([rm.mask for rm, _ in masks])
        labels = segment_in(z, valid, union, dx, settings)
    table, units, fields = ({}, {}, None) if labels is None else _wrinkle_table(z, valid, labels, dx, settings)
    table["label"] = np.asarray(table.get("label", []), dtype=np.int64)
    units["label"] = "1"
    geometry = label_geometry(labels, table["label"]) if table["label"].size else None
    rule = MEMBERSHIP_RULES[settings.membership]
    members = {int(i): [] for i in table["label"]}
    results, all_warnings = [], []
    for rm, box in masks:
        roi_ok = rm.mask & valid
        n_ok = int(np.count_nonzero(roi_ok))
        values = {"area": n_ok * dx * dx, "n_valid": float(n_ok), "valid_fraction": 100.0 * n_ok / rm.n_pixels}
        areal, groups, notes, warns = _areal_numbers(z, roi_ok, box, dx, settings, rm.roi.name)
        values.update(areal)
        member_ids = ()
        if labels is not None:
            wv, member_ids = wrinkle_roi_numbers(rm.mask, roi_ok, labels, table, geometry, rule, values["area"])
            values.update(wv)
            from ..wrinkles.metrics import totals_in_region

            values["wrinkle_length_in_roi"], values["wrinkle_volume_in_roi"] = totals_in_region(fields, roi_ok)
            for i in member_ids:
                members[i].append(rm.roi.name)
        units_r = {k: ROI_QUANTITIES[k][1] if k in ROI_QUANTITIES else AREAL_PARAMETERS[k] for k in values}
        groups = {k: groups.get(k) or ROI_QUANTITIES[k][0] for k in values}
        warns = ([rm.warning] if rm.warning else []) + warns
        results.append(RoiMeasurement(roi=rm.roi, vertices_mm=rm.roi.vertices_mm(dx), values=values,
                                      units=units_r, groups=groups, wrinkle_labels=member_ids, notes=notes,
                                      clipped=rm.clipped, warnings=tuple(warns)))
        all_warnings += warns
    table["rois"] = np.array([";".join(members[int(i)]) for i in table["label"]], dtype=object)
    units["rois"] = ""
    return MeasurementReport(rois=tuple(results), wrinkles=MappingProxyType(table),
                             wrinkle_units=MappingProxyType(units), labels=labels, settings=settings,
                             pixel_size_mm=dx, shape=tuple(z.shape), metadata=dict(metadata or {}),
                             labels_source=source, warnings=tuple(all_warnings))
