"""The pigmentation stage as one Qt-free run (settings → result → output folder), shared by the CLI and the dock.

``run_pigmentation(reconstruction, PigmentationSettings(), rois=None)`` reads the red, green, blue albedo of a
reconstruction (:mod:`.density`), takes its optical density ``OD = −ln ρ`` and low-passes it over 1 px inside the
mask (camera noise, ``smoothing_px``). The default method ``"layered"`` inverts a two-layer Kubelka–Munk skin
model per pixel (:mod:`.layered`: the epidermis' own remittance adds to the dermis', which bends −ln ρ), leaving
out the density's shift along the albedo that interreflection causes; its maps are the model's melanosome and
blood volume fractions, of a colour-calibrated reflectance albedo (``reference`` "calibrated": means compare
across acquisitions) or relative (``"image median"``: the median pinned at the reference light skin; only spreads
and areas compare, :attr:`PigmentationResult.comparable_statistics`). The linear methods
(:mod:`.vectors`: ICA, Tsumura et al., or the published vectors) project OD on the plane orthogonal to
(1, 1, 1) (the shading direction), find the two directions there and solve each pixel for its coordinates; the
colour shift of one-bounce interreflection is removed from their maps (``interreflection_correction``,
:mod:`.density`). Measured in docs/pigmentation.md.

Units of the linear methods (relative): a map's value is the optical density (natural log) along its
chromophore's *unit* direction in that plane, "OD" for short. It is proportional to the chromophore's
concentration × path length, with a factor that differs between the two chromophores and depends on the skin
and camera; without a spectral calibration the maps compare pixels, regions and visits of one rig, not skins of
different rigs or absolute concentrations. The zero is albedo 1 in every channel (no absorption): a mean, and
the relative variation SD/mean, are meaningful only when the albedo is a reflectance (flat field on a white
target); an unknown gain per channel shifts the zero. The residual map (every method) is the grey component
``OD·(1, 1, 1)/√3``, zero mean; it is flat on ideal PS albedo and shows the shading PS left in it.

Public objects
--------------
PigmentationSettings   method, masks, colour correction, thresholds, ICA options (the CLI's and the dock's defaults).
PigmentationResult     melanin, haemoglobin, residual (H, W) float32 (NaN outside the mask), vectors, statistics.
run_pigmentation       the analysis (+ per-ROI statistics).
write_pigmentation     melanin.tif, haemoglobin.tif, residual.tif (float32, pixel size) + pigmentation.json.
statistics_table       the statistics as text lines (the CLI prints them, the dock shows them).
CHROMOPHORES, MAP_UNIT, MAP_UNITS, STATISTICS   names in the statistics rows (MAP_UNITS: per method).
REFERENCES             what a result's values are referred to (``result.reference``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PigmentationError
from .reference import REFERENCES, choose_reference
from .reference import comparable_statistics as _comparable

__all__ = ["CHROMOPHORES", "MAP_UNIT", "MAP_UNITS", "REFERENCES", "STATISTICS", "PigmentationResult",
           "PigmentationSettings", "check_pigmentation_output", "run_pigmentation", "statistics_table",
           "write_pigmentation"]

CHROMOPHORES = ("melanin", "haemoglobin")
#: Unit of the linear methods' maps (module docstring).
MAP_UNIT = "OD"
#: Unit of the maps per method: the layered model's are its volume fractions (relative, :mod:`.layered`).
MAP_UNITS = {"layered": "volume fraction", "ica": MAP_UNIT, "fixed": MAP_UNIT}
#: Statistics per ROI and chromophore (Antera-like): mean, SD, SD/mean, area above the threshold, the threshold.
STATISTICS = ("mean", "sd", "relative_variation", "area_above_threshold", "threshold")
WHOLE_MAP = "whole map"
#: Below this |excess kurtosis| in both components, ICA cannot tell directions apart (Gaussian sources).
_GAUSSIAN_KURTOSIS = 0.2
_FILES = ("melanin.tif", "haemoglobin.tif", "residual.tif", "pigmentation.json")
_FORMAT = "napari-skinps/pigmentation/1"
_LINEAR_NOTE = ("relative: optical density (natural log) along each chromophore's unit direction in the plane "
                "orthogonal to (1, 1, 1); see docs/pigmentation.md")
_LAYERED_NOTE = ("relative: melanosome and blood volume fractions of a two-layer Kubelka-Munk model, the image's "
                 "median pinned at the reference light skin (0.03, 0.01); compare pixels and regions of one image, "
                 "not absolute contents; see docs/pigmentation.md")
_CALIBRATED_NOTE = ("melanosome and blood volume fractions of a two-layer Kubelka-Munk model of the colour-"
                    "calibrated albedo (a reflectance: nothing pinned); means compare across acquisitions of one "
                    "calibration; see docs/pigmentation.md")


@dataclass(frozen=True)
class PigmentationSettings:
    """How :func:`run_pigmentation` runs; its defaults are the CLI's and the dock's.

    Parameters
    ----------
    method : str
        One of :data:`~napari_skinps.pigmentation.vectors.VECTOR_METHODS`: ``"layered"`` (default: the two-layer
        Kubelka–Munk model inverted per pixel, :mod:`.layered`; on the independent Kubelka–Munk renders melanin
        r 0.99, haemoglobin 0.955–0.965 against 0.80–0.89 for ICA, docs/pigmentation.md), or a linear unmixing
        of −ln ρ with directions ``"ica"`` (estimated from the image) or ``"fixed"`` (published spectra).
    exclude_rejected : bool
        Leave out pixels where photometric stereo rejected a shadowed or saturated observation.
    colour_correction : bool
        Use the ColorChecker-corrected albedo when the calibration has a matrix.
    threshold_sd : float
        Default threshold of "area above threshold": the whole map's mean + ``threshold_sd`` × its SD.
    thresholds : dict, optional
        ``{chromophore: value in OD}`` replacing that default (compare visits with one threshold).
    smoothing_px : float
        Gaussian σ (pixels) of the low-pass the optical density gets, inside the mask only (normalised
        convolution), before the directions are estimated and the maps solved; 0 = none. Camera noise is white
        and the unmixing amplifies it (the directions are ~20° apart); pigment fields are smooth. σ = 1 px
        (FWHM 2.4 px) lifts melanin's correlation with its truth from 0.925 to 0.98 on the ±20 % skins
        (docs/pigmentation.md "Noise").
    interreflection_correction : bool
        ``"layered"``: leave out the density's shift along the albedo (−kρ, one-bounce interreflection) instead of
        the direction normal to the model's surface (haemoglobin's r with the relief's high-pass −0.03…+0.02
        with it, −0.12…−0.24 without, on the independent renders). Linear methods: remove the chromatic trace
        of interreflection from the maps: the grey (1, 1, 1) part of the density that
        the two pigments do not explain is read as a one-bounce gain 1 + kρ per channel and its colour part,
        along each pixel's albedo ρ, is added back (:func:`~napari_skinps.pigmentation.density.
        remove_interreflection`). On faint pigment the melanin map's correlation with the relief's high-pass goes
        from −0.20 to −0.03 (its truth: −0.05).
    random_state, max_samples, max_iter : int
        ICA: recorded seed (the exact 2-D solution draws no random numbers: deterministic), pixels used at most
        (an evenly spread subset), evaluations of the angle's refinement at most.
    """

    method: str = "layered"
    smoothing_px: float = 1.0
    interreflection_correction: bool = True
    exclude_rejected: bool = True
    colour_correction: bool = True
    threshold_sd: float = 2.0
    thresholds: dict | None = None
    random_state: int = 0
    max_samples: int = 50_000
    max_iter: int = 1000

    def __post_init__(self):
        from .vectors import VECTOR_METHODS

        if self.method not in VECTOR_METHODS:
            raise PigmentationError(f"method {self.method!r} is unknown; choose one of {sorted(VECTOR_METHODS)}")
        if not np.isfinite(self.threshold_sd):
            raise PigmentationError(f"threshold_sd must be finite, got {self.threshold_sd}")
        bad = sorted(set(self.thresholds or {}) - set(CHROMOPHORES))
        if bad:
            raise PigmentationError(f"thresholds: unknown chromophore(s) {bad}; valid are {list(CHROMOPHORES)}")
        if not all(np.isfinite(float(v)) for v in (self.thresholds or {}).values()):
            raise PigmentationError(f"thresholds must be finite numbers (OD), got {self.thresholds}")
        if not (np.isfinite(self.smoothing_px) and 0 <= self.smoothing_px <= 50):
            raise PigmentationError(f"smoothing_px must be between 0 and 50 pixels, got {self.smoothing_px}")
        if int(self.max_samples) < 100 or int(self.max_iter) < 1:
            raise PigmentationError("max_samples must be >= 100 and max_iter >= 1")


@dataclass(frozen=True, eq=False)
class PigmentationResult:
    """Maps and statistics of one analysis.

    Attributes
    ----------
    melanin, haemoglobin, residual : (H, W) float32 ndarray
        In :attr:`unit` (module docstring; the residual in OD); NaN outside ``mask``.
    mask : (H, W) bool ndarray
    vectors : ChromophoreVectors
    statistics : list of dict
        ``{"roi", "chromophore", "statistic", "value", "unit"}`` rows (:data:`STATISTICS`).
    pixel_size_mm : float or None
    settings : PigmentationSettings
    source : str or None
    colour_corrected : bool
    excluded : dict
        Pixels left out and why (:class:`~napari_skinps.pigmentation.density.AlbedoInput`).
    notes : list of str
        Warnings (ROIs clipped, calibration not found, ICA not converged).
    timings_s : dict
    corrections : dict
        The density's low-pass σ and, with the interreflection correction, its fit (:func:`~napari_skinps.
        pigmentation.density.remove_interreflection`).
    reference : str
        One of :data:`REFERENCES`: what the values are referred to, hence what compares across acquisitions
        (:attr:`comparable_statistics`).
    """

    melanin: np.ndarray
    haemoglobin: np.ndarray
    residual: np.ndarray
    mask: np.ndarray
    vectors: object
    statistics: list
    pixel_size_mm: float | None
    settings: PigmentationSettings
    source: str | None = None
    colour_corrected: bool = False
    excluded: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)
    corrections: dict = field(default_factory=dict)
    reference: str = "image median"

    def map(self, chromophore: str) -> np.ndarray:
        """The map of ``"melanin"``, ``"haemoglobin"`` or ``"residual"``."""
        if chromophore not in (*CHROMOPHORES, "residual"):
            raise PigmentationError(f"no map {chromophore!r}; there are {[*CHROMOPHORES, 'residual']}")
        return getattr(self, chromophore)

    @property
    def unit(self) -> str:
        """Unit of the melanin and haemoglobin maps (:data:`MAP_UNITS`)."""
        return MAP_UNITS.get(self.vectors.method, MAP_UNIT)

    @property
    def comparable_statistics(self) -> dict:
        """Per chromophore, the :data:`STATISTICS` that compare across acquisitions (visits, subjects of one rig)
        for this result's :attr:`reference` and method (:func:`~napari_skinps.pigmentation.reference.
        comparable_statistics`: SD and areas above a threshold always; means only ``"calibrated"``, with
        ``layered`` or ``fixed``). ``{"melanin": tuple of str, "haemoglobin": tuple of str}``."""
        return _comparable(self.vectors.method, self.reference, tuple(self.settings.thresholds or ()),
                           chromophores=CHROMOPHORES, statistics=STATISTICS)


def _rois(rois, pixel_size_mm):
    from ..roi import ROI, parse_roi_spec

    if isinstance(rois, (str, os.PathLike, ROI)):
        rois = [rois]
    return [r for spec in rois or ()
            for r in ([spec] if isinstance(spec, ROI) else parse_roi_spec(spec, pixel_size_mm=pixel_size_mm))]


def _statistics(maps: dict, mask, whole: dict, regions: dict, thresholds: dict, pixel_size_mm,
                unit: str = MAP_UNIT) -> list[dict]:
    """Rows of :data:`STATISTICS`; ``whole``: each map's valid values (the whole-map region, gathered once)."""
    area_unit, px_area = ("mm²", pixel_size_mm ** 2) if pixel_size_mm else ("px²", 1.0)
    rows = []
    for name, region in regions.items():
        everywhere = region.all()
        for chrom in CHROMOPHORES:
            v = whole[chrom] if everywhere else maps[chrom][region & mask].astype(np.float64)
            mean = float(v.mean()) if v.size else float("nan")
            sd = float(v.std()) if v.size else float("nan")
            rel = sd / mean if v.size and mean != 0 else float("nan")
            values = {"mean": (mean, unit), "sd": (sd, unit), "relative_variation": (rel, "1"),
                      "area_above_threshold": (float((v > thresholds[chrom]).sum() * px_area), area_unit),
                      "threshold": (float(thresholds[chrom]), unit)}
            rows += [{"roi": name, "chromophore": chrom, "statistic": s, "value": values[s][0],
                      "unit": values[s][1]} for s in STATISTICS]
    return rows


def run_pigmentation(reconstruction, settings: PigmentationSettings = PigmentationSettings(), rois=None, *,
                     calibration=None) -> PigmentationResult:
    """Melanin, haemoglobin and residual maps of a reconstruction's albedo, and per-ROI statistics.

    Parameters
    ----------
    reconstruction : Reconstruction, SavedReconstruction or path
        With red, green and blue channels (in memory or a ``skinps reconstruct`` folder).
    settings : PigmentationSettings
    rois : sequence of ROI or ROI spec, optional
        The project's ROI syntax (:func:`napari_skinps.roi.parse_roi_spec`); default the whole map.
    calibration : path or Calibration, optional
        Whose ColorChecker matrix to apply (default: the reconstruction's own calibration, when it has one).

    Returns
    -------
    PigmentationResult

    Raises
    ------
    PigmentationError
        Missing channels or albedo, too few valid pixels, one colour direction only (ICA).
    RoiError
        An ROI that is empty or outside the map.
    """
    from ..roi import roi_masks
    from .density import albedo_input, low_pass_density, optical_density, remove_interreflection
    from .vectors import VECTOR_METHODS, _subset, plane_basis

    if not isinstance(settings, PigmentationSettings):
        raise PigmentationError(f"settings must be PigmentationSettings, got {type(settings).__name__}")
    t0 = time.perf_counter()
    inp = albedo_input(reconstruction, exclude_rejected=settings.exclude_rejected,
                       colour_correction=settings.colour_correction, calibration=calibration)
    rois = _rois(rois, inp.pixel_size_mm)  # parsed before the work: a bad ROI fails fast
    mask = inp.mask
    if mask.sum() < 100:
        raise PigmentationError(f"{inp.source or 'the reconstruction'}: {int(mask.sum())} valid pixels; the "
                                "analysis needs at least 100")
    od = optical_density(inp.albedo, mask, planes=True)            # 3 contiguous (H, W), NaN outside the mask
    od = low_pass_density(od, mask, settings.smoothing_px)
    t1 = time.perf_counter()
    basis = plane_basis()
    valid = np.flatnonzero(mask.ravel())
    if len(valid) > settings.max_samples:  # the directions are global: an evenly spread subset estimates them
        valid = valid[_subset(len(valid), settings.max_samples)]
    samples = np.stack([o.ravel()[valid] for o in od], axis=-1).astype(np.float64) @ basis.T
    vectors = VECTOR_METHODS[settings.method](samples, settings)     # (N, 2): shading (1, 1, 1) removed
    t2 = time.perf_counter()
    inside = mask.ravel()
    corrections = {"smoothing_px": float(settings.smoothing_px)}
    notes = list(inp.notes)
    reference = choose_reference(settings.method, inp, notes)
    if settings.method == "layered":
        from .layered import layered_maps

        # calibrated: the albedo is a reflectance, the gain 1, the density offset q 0 (nothing pinned)
        mel, hb, corrections["layered"] = layered_maps(od, valid, interreflection=settings.interreflection_correction,
                                                       offset=np.zeros(3) if reference == "calibrated" else None)
        g = np.float32(1 / np.sqrt(3))
        maps = {"melanin": mel, "haemoglobin": hb, "residual": g * od[0] + g * od[1] + g * od[2]}
    else:
        mixing = np.stack([vectors.melanin, vectors.haemoglobin], axis=1)
        # OD → plane → (melanin, haemoglobin), and the grey component: one (3, 3) map of the three OD planes
        project = np.concatenate([np.linalg.inv(mixing) @ basis,
                                  np.full((1, 3), 1 / np.sqrt(3))]).astype(np.float32)
        maps = {name: project[i, 0] * od[0] + project[i, 1] * od[1] + project[i, 2] * od[2]
                for i, name in enumerate(("melanin", "haemoglobin", "residual"))}
    if settings.interreflection_correction and settings.method != "layered":
        maps["melanin"], maps["haemoglobin"], corrections["interreflection"] = remove_interreflection(
            od, maps, project[:2], valid)
    maps["residual"] -= np.float32(maps["residual"].ravel()[inside].mean(dtype=np.float64))
    if vectors.details.get("converged") is False:
        notes.append(f"ICA did not converge in {settings.max_iter} iterations: the directions may be unreliable")
    kurt = vectors.details.get("excess_kurtosis")
    if kurt and max(abs(k) for k in kurt.values()) < _GAUSSIAN_KURTOSIS:
        notes.append("both ICA components look Gaussian (excess kurtosis "
                     + ", ".join(f"{k} {v:.2f}" for k, v in kurt.items()) + "): without spots or patches the "
                     "directions are not identifiable; compare with method 'fixed'")
    regions, warnings = roi_masks(rois, mask.shape) if rois else ({WHOLE_MAP: np.ones(mask.shape, bool)}, [])
    notes += list(warnings)
    whole = {c: maps[c].ravel()[inside].astype(np.float64) for c in CHROMOPHORES}  # every valid pixel, once
    thresholds = {c: float((settings.thresholds or {}).get(c, np.nan)) for c in CHROMOPHORES}
    for c in CHROMOPHORES:
        if not np.isfinite(thresholds[c]):
            thresholds[c] = float(whole[c].mean() + settings.threshold_sd * whole[c].std())
    stats = _statistics(maps, mask, whole, regions, thresholds, inp.pixel_size_mm, MAP_UNITS[settings.method])
    t3 = time.perf_counter()
    return PigmentationResult(maps["melanin"], maps["haemoglobin"], maps["residual"], mask, vectors, stats,
                              inp.pixel_size_mm, settings, inp.source, inp.colour_corrected, inp.excluded, notes,
                              {"density": t1 - t0, "vectors": t2 - t1, "maps_and_statistics": t3 - t2,
                               "total": t3 - t0}, corrections, reference)


def statistics_table(result: PigmentationResult) -> list[str]:
    """One line per ROI and chromophore: mean, SD, relative variation, area above the threshold."""
    rows = {}
    for r in result.statistics:
        rows.setdefault((r["roi"], r["chromophore"]), {})[r["statistic"]] = (r["value"], r["unit"])
    lines = []
    for (roi, chrom), s in rows.items():
        area, unit = s["area_above_threshold"]
        u = s["mean"][1]
        lines.append(f"{roi}: {chrom}: mean {s['mean'][0]:.4g} {u}, SD {s['sd'][0]:.3g} {u}, "
                     f"SD/mean {s['relative_variation'][0]:.3g}, area > {s['threshold'][0]:.3g} {u}: "
                     f"{area:.3g} {unit}")
    return lines


def pigmentation_report(result: PigmentationResult) -> dict:
    """The ``pigmentation.json`` record (strict JSON: NaN → null by :mod:`napari_skinps.io.jsonio`)."""
    from .. import __version__

    return {"format": _FORMAT, "software": {"napari-skinps": __version__},
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "source": result.source,
            "settings": dataclasses.asdict(result.settings), "map_unit": result.unit,
            "units_note": _LINEAR_NOTE if result.vectors.method != "layered" else (
                _CALIBRATED_NOTE if result.reference == "calibrated" else _LAYERED_NOTE),
            "pixel_size_mm": result.pixel_size_mm, "shape": list(result.mask.shape),
            "valid_pixels": int(result.mask.sum()), "excluded_pixels": result.excluded,
            "colour_corrected": result.colour_corrected, "reference": result.reference,
            "comparable_statistics": {c: list(v) for c, v in result.comparable_statistics.items()},
            "vectors": result.vectors.to_dict(),
            "statistics": result.statistics, "corrections": result.corrections, "notes": result.notes,
            "timings_s": {k: round(v, 4) for k, v in result.timings_s.items()}}


def _not_a_pigmentation_output(folder) -> str | None:
    import json

    try:
        ours = json.loads((Path(folder) / "pigmentation.json").read_text()).get("format") == _FORMAT
    except (OSError, ValueError, AttributeError):
        ours = False
    others = [p.name for p in Path(folder).iterdir() if p.name not in _FILES]
    return None if ours and not others else "not a 'skinps pigmentation' output folder"


def _folder_args(overwrite: bool, inputs) -> dict:
    return {"overwrite": overwrite, "inputs": [p for p in inputs if p], "not_ours": _not_a_pigmentation_output,
            "what": "'skinps pigmentation'"}


def check_pigmentation_output(out_dir, *, overwrite: bool = False, inputs=()) -> Path:
    """Refuse an output folder before the work (a file, an input, a non-empty folder unless ``overwrite``, and
    then only a previous pigmentation output). Returns it resolved."""
    from ..io.output import check_output_folder

    return check_output_folder(out_dir, **_folder_args(overwrite, inputs))


def write_pigmentation(result: PigmentationResult, out_dir, *, overwrite: bool = False, inputs=()) -> Path:
    """Write ``melanin.tif``, ``haemoglobin.tif``, ``residual.tif`` (float32, NaN outside the mask, the pixel size
    in the resolution tags and the description, like the height TIFFs) and ``pigmentation.json`` into
    ``out_dir``, atomically (:func:`napari_skinps.io.output.output_folder`); the source folder is never
    written into. Returns the folder."""
    from ..io.jsonio import json_text
    from ..io.native import write_height_tiff
    from ..io.output import output_folder

    inputs = [*inputs, result.source]
    text = json_text(pigmentation_report(result))  # first: a value JSON cannot hold writes nothing
    with output_folder(out_dir, **_folder_args(overwrite, inputs)) as tmp:
        for name in ("melanin", "haemoglobin", "residual"):
            write_height_tiff(tmp / f"{name}.tif", result.map(name), pixel_size_mm=result.pixel_size_mm,
                              unit=result.unit if name != "residual" else MAP_UNIT,
                              extra={"quantity": name, "method": result.vectors.method})
        (tmp / "pigmentation.json").write_text(text, encoding="utf-8")
    return Path(out_dir)
