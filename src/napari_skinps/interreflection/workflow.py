"""One interreflection correction as ``skinps correct`` and the Interreflection dock run it (Qt-free).

A reconstruction (a ``skinps reconstruct`` folder or the in-memory result) and a :class:`CorrectionSettings`
go in; :func:`run_correction` takes the red, green and blue gradients from the reconstruction's normals, sets
the segmentation weight (given, calibrated against a reference height, or taken from an earlier output) and
runs :func:`~napari_skinps.interreflection.correction.correct_interreflection`. :func:`write_correction` writes
the output folder (atomic and exclusive, :func:`napari_skinps.io.output.output_folder`; strict JSON):

``height_corrected.tif``  corrected height, float32 mm (pixel size in the resolution tags)
``difference.tif``        corrected − red height, float32 mm (negative = deepened; 0 where the method did not act)
``wrinkle_mask.png``      where the method acted (255), 8-bit
``t.tif``                 gradient spread only: the chosen path parameter per pixel (0 = red, 1 = green)
``correction.json``       input, method, parameters, diagnostics (residuals, slope ratios, timings), version
``weight_calibration.csv`` with a calibration: the RMS wrinkle error per tried weight

Public objects
--------------
CorrectionSettings   method, integrator, the method's parameters, the weight's source (defaults of the dock)
WeightReference      a reference height (mm) of the same skin, its pixel size, optional marker pairs
CorrectionRun        the correction, its calibration and registration, notes for the user, the JSON record
run_correction       reconstruction + settings → :class:`CorrectionRun`
calibrate_reconstruction_weight  the segmentation weight of a reconstruction against a reference height
write_correction     the output folder of a run
check_correction_output  refuse an output folder before the work (a file, an input, another program's folder)
align_outside_wrinkles  the corrected height aligned to red outside the pixels the method acted on
assumption_warning   the warning when green/blue are not steeper than red where the method acted
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .correction import (CORRECTION_METHODS, CorrectionResult, InterreflectionError, albedo_from_reconstruction,
                         correct_interreflection, gradients_from_reconstruction, method_params)

__all__ = ["CorrectionRun", "CorrectionSettings", "WeightReference", "align_outside_wrinkles", "assumption_warning",
           "calibrate_reconstruction_weight", "check_correction_output", "run_correction", "write_correction"]


@dataclass(frozen=True, eq=False)
class CorrectionSettings:
    """How :func:`run_correction` corrects a reconstruction.

    Parameters
    ----------
    method : str
        A key of :data:`~napari_skinps.interreflection.correction.CORRECTION_METHODS`; default ``"auto"``
        (:mod:`napari_skinps.interreflection.auto`: the method the channels' disagreement supports, or the
        least biased single channel).
    integrator : str
        ``"auto"`` (masked least squares on a partial mask, else DCT) or a key of
        :data:`~napari_skinps.reconstruction.integration.INTEGRATORS`.
    params : dict, optional
        The method's parameters by name (fields of ``SegmentationParams`` / ``GradientSpreadParams``); the
        others keep their defaults.
    weight_from : path, optional
        Segmentation only: an earlier output folder (or its ``correction.json``) whose weight is used, with the
        mask growth and segmentation it was chosen for.

    Raises
    ------
    InterreflectionError
        Unknown method or integrator, bad parameters, ``weight_from`` with another method or with a weight.
    """

    method: str = "auto"
    integrator: str = "auto"
    params: dict | None = None
    weight_from: str | os.PathLike | None = None

    def __post_init__(self):
        from ..reconstruction.pipeline import INTEGRATOR_CHOICES

        if self.method not in CORRECTION_METHODS:
            raise InterreflectionError(f"unknown correction method {self.method!r}; valid methods: "
                                       f"{', '.join(sorted(CORRECTION_METHODS))}")
        if self.integrator not in INTEGRATOR_CHOICES:
            raise InterreflectionError(f"unknown integrator {self.integrator!r}; valid: "
                                       f"{', '.join(INTEGRATOR_CHOICES)}")
        method_params(self.method, self.params)  # fail before any work
        if self.weight_from is not None:
            if self.method != "segmentation":
                raise InterreflectionError("weight_from sets the segmentation method's weight; use method "
                                           "'segmentation'")
            if "weight" in (self.params or {}):
                raise InterreflectionError("a weight parameter conflicts with weight_from (which sets it)")


@dataclass(frozen=True, eq=False)
class WeightReference:
    """A reference height of the same skin to calibrate the segmentation weight on.

    Parameters
    ----------
    height_mm : (Hr, Wr) array_like
        Reference height, mm, NaN where invalid (another device's, a replica's, or the truth).
    pixel_size_mm : float
        Its pixel size, mm.
    markers : optional
        Marker pairs for the coarse registration (:func:`napari_skinps.validation.reference_io.read_markers`).
    register : bool or None
        None: register unless the reference has our shape and pixel size; True always; False never.
    source : str, optional
        Where it came from (a file), for the record.
    """

    height_mm: np.ndarray
    pixel_size_mm: float
    markers: object = None
    register: bool | None = None
    source: str | None = None


@dataclass(frozen=True, eq=False)
class CorrectionRun:
    """What :func:`run_correction` returns.

    Attributes
    ----------
    result : CorrectionResult
        The correction (height, gradients, mask, parameters, diagnostics).
    settings : CorrectionSettings
    integrator : str
        The integrator used (``"auto"`` resolved).
    calibration : WeightCalibration or None
        The weight calibration, when a reference was given.
    registration : Registration or None
        The reference's registration onto the red height (None: taken as on our grid, or no reference).
    reference_source, source, labels_source : str or None
        The reference file, the reconstruction folder and the labels file (absolute), when known.
    notes : tuple of str
        Things the user should know (e.g. a ``weight_from`` weight set by hand, not calibrated).
    """

    result: CorrectionResult
    settings: CorrectionSettings
    integrator: str
    calibration: object = None
    registration: object = None
    reference_source: str | None = None
    source: str | None = None
    labels_source: str | None = None
    notes: tuple = field(default_factory=tuple)

    @cached_property
    def record(self) -> dict:
        """The ``correction.json`` content (JSON-safe through :func:`napari_skinps.io.jsonio.json_text`)."""
        from .. import __version__

        res, cal, reg = self.result, self.calibration, self.registration
        d = res.difference_mm
        wf = self.settings.weight_from
        from ..io.privacy import export_path  # the one export policy: file names, never absolute paths

        return {"software": {"napari-skinps": __version__}, "input": export_path(self.source), **res.params,
                "labels": export_path(self.labels_source),
                "diagnostics": {k: v for k, v in res.diagnostics.items() if not isinstance(v, np.ndarray)},
                "calibration": None if cal is None else {
                    "reference": export_path(self.reference_source), **cal.to_dict(),
                    "registration": None if reg is None else reg.to_dict()},
                "weight_from": export_path(wf),
                "wrinkle_pixels": int(res.wrinkle_mask.sum()),
                "difference_mm": {"min": float(np.nanmin(d)), "max": float(np.nanmax(d)),
                                  "offset": float(np.nanmedian(res.height_mm - res.diagnostics["height_red_mm"] - d))}}


def _gradients(reconstruction):
    """``(gradients, mask, pixel size, source, albedo)`` of a reconstruction folder or in-memory reconstruction."""
    if isinstance(reconstruction, (str, os.PathLike)):
        from ..io.results import read_reconstruction

        reconstruction = read_reconstruction(reconstruction)
    folder = getattr(reconstruction, "path", None)  # a SavedReconstruction knows its folder
    source = None if folder is None else str(Path(folder).resolve())
    gradients, mask, ps = gradients_from_reconstruction(reconstruction)
    if ps is None:
        where = source or "the reconstruction"
        raise InterreflectionError(f"{where}: the reconstruction has no pixel size; the correction's parameters "
                                   "are in mm (reconstruct with a calibrated pixel size)")
    return gradients, mask, ps, source, albedo_from_reconstruction(reconstruction)


def _weight_from(path, params: dict, labels_given: bool) -> tuple[dict, list]:
    """The recorded weight AND the segmentation settings it was chosen for; a contradicting parameter is refused."""
    from .weight_calibration import read_calibrated_params

    recorded = read_calibrated_params(path)
    calibrated, labels = recorded.pop("calibrated"), recorded.pop("labels")
    for key, value in recorded.items():
        if key in params and params[key] != value:
            raise InterreflectionError(f"parameter {key}={params[key]!r} differs from {value!r}, with which the "
                                       f"weight in {path} was chosen; drop it (the recorded value is used) or "
                                       "calibrate again")
    notes = []
    if not calibrated:
        notes.append(f"the weight in {path} was set by hand, not calibrated against a reference")
    if labels and not labels_given:
        notes.append(f"the weight in {path} was chosen with drawn labels ({labels}); this run segments "
                     "automatically (give labels for your own)")
    return {**params, **recorded}, notes


def _calibrate(gradients, mask, ps, reference: WeightReference, *, integrator, params, labels, progress=None):
    from .weight_calibration import calibrate_weight_to_reference

    options = {"markers": reference.markers} if reference.markers is not None else {}
    return calibrate_weight_to_reference(gradients, reference.height_mm, pixel_size_mm=ps,
                                         reference_pixel_size_mm=reference.pixel_size_mm, mask=mask, labels=labels,
                                         integrator=integrator, params=params, register=reference.register,
                                         progress=progress, **options)


def calibrate_reconstruction_weight(reconstruction, reference: WeightReference, *,
                                    settings: CorrectionSettings | None = None, labels=None, progress=None):
    """The segmentation weight w of a reconstruction that best matches a reference height.

    Parameters
    ----------
    reconstruction : path, Reconstruction or SavedReconstruction
        A ``skinps reconstruct`` folder or a reconstruction in memory (red, green and blue).
    reference : WeightReference
    settings : CorrectionSettings, optional
        The integrator and the other segmentation parameters (mask growth, segmentation); their weight is
        ignored. Default: the segmentation defaults.
    labels : (H, W) array_like, optional
        Wrinkle labels (non-zero = wrinkle); default: the automatic segmentation.
    progress : callable ``(message, fraction)``, optional

    Returns
    -------
    (WeightCalibration, Registration or None)
        See :func:`napari_skinps.interreflection.weight_calibration.calibrate_weight_to_reference`.
    """
    from ..reconstruction.pipeline import resolve_integrator

    settings = settings or CorrectionSettings(method="segmentation")
    gradients, mask, ps, _, _ = _gradients(reconstruction)
    params = {k: v for k, v in (settings.params or {}).items() if k != "weight"}
    return _calibrate(gradients, mask, ps, reference, integrator=resolve_integrator(settings.integrator, mask),
                      params=params, labels=labels, progress=progress)


def run_correction(reconstruction, settings: CorrectionSettings | None = None, *, labels=None,
                   reference: WeightReference | None = None, labels_source=None) -> CorrectionRun:
    """Correct the wrinkle depth of a red/green/blue reconstruction.

    Parameters
    ----------
    reconstruction : path, Reconstruction or SavedReconstruction
        A ``skinps reconstruct`` folder (read with :func:`napari_skinps.io.results.read_reconstruction`) or a
        reconstruction in memory; the normals of red, green and blue and a pixel size in mm are needed.
    settings : CorrectionSettings, optional
        Default: ``method="auto"`` with its defaults.
    labels : (H, W) array_like, optional
        Wrinkle labels (non-zero = wrinkle) for the segmentation method; default: its automatic segmentation.
    reference : WeightReference, optional
        Segmentation only: calibrate the weight against this reference height first
        (:func:`calibrate_reconstruction_weight`).
    labels_source : path, optional
        The file the labels were read from (for the record).

    Returns
    -------
    CorrectionRun
        Its height is aligned to red outside the pixels the method acted on (:func:`align_outside_wrinkles`).

    Raises
    ------
    InterreflectionError
        Missing channels, no pixel size, a reference with another method, with ``weight_from`` or with a
        weight, or what :func:`~napari_skinps.interreflection.correction.correct_interreflection` refuses.
    """
    from ..reconstruction.pipeline import resolve_integrator

    settings = settings or CorrectionSettings()
    params = dict(settings.params or {})
    if reference is not None:
        if settings.method != "segmentation":
            raise InterreflectionError("a weight reference calibrates the segmentation method's weight; use "
                                       "method 'segmentation'")
        if settings.weight_from is not None or "weight" in params:
            raise InterreflectionError("a weight reference conflicts with a given weight or weight_from")
    notes = []
    if settings.weight_from is not None:
        params, notes = _weight_from(settings.weight_from, params, labels is not None)
    gradients, mask, ps, source, albedo = _gradients(reconstruction)
    integrator = resolve_integrator(settings.integrator, mask)
    calibration = registration = None
    if reference is not None:
        calibration, registration = _calibrate(gradients, mask, ps, reference, integrator=integrator,
                                               params=params, labels=labels)
        params["weight"] = calibration.weight
    result = correct_interreflection(gradients, method=settings.method, pixel_size_mm=ps, integrator=integrator,
                                     mask=mask, labels=labels, params=params or None, albedo=albedo)
    result = align_outside_wrinkles(result)
    return CorrectionRun(result=result, settings=settings, integrator=integrator, calibration=calibration,
                         registration=registration, source=source, notes=tuple(notes),
                         reference_source=None if reference is None else reference.source,
                         labels_source=None if labels_source is None else str(Path(labels_source).resolve()))


def align_outside_wrinkles(result: CorrectionResult) -> CorrectionResult:
    """The result with its height shifted so that it equals red's, in median, outside the acted pixels.

    Every method returns a zero-mean height; a method that deepens the wrinkles then lowers the mean, and
    the whole corrected profile sat below red's (~20 µm with segmentation on the sample, issue 16). The
    constant ``median(z_red − z)`` over the valid pixels the method did not act on (all valid pixels if it
    acted everywhere) is added; the method's formula inside the wrinkles is unchanged. Recorded in
    ``params["alignment"]`` (``correction.json``).
    """
    from dataclasses import replace

    z, red = result.height_mm, result.diagnostics["height_red_mm"]
    d = red - z
    calm = np.isfinite(d) & ~result.wrinkle_mask
    where = "valid pixels outside the acted (wrinkle) mask"
    if not calm.any():
        calm, where = np.isfinite(d), "all valid pixels (the method acted everywhere)"
    offset = np.float32(np.median(d[calm])) if calm.any() else np.float32(0)
    params = dict(result.params, alignment={"to": "red height (zero mean)", "where": where, "statistic": "median",
                                            "offset_mm": float(offset)})
    return replace(result, height_mm=(z + offset).astype(np.float32), params=params)


def assumption_warning(run: CorrectionRun) -> str | None:
    """Both methods assume green/blue steeper than red in wrinkles (thesis §4.5): the warning when that fails."""
    ratios = run.result.diagnostics.get("slope_ratio", {})
    low = {c: r for c, r in ratios.items() if c in ("green", "blue") and r is not None and r <= 1}
    if not low:
        return None
    return ("on the corrected pixels " + ", ".join(f"{c} slopes are {r:.2f}× red's" for c, r in low.items())
            + " — the methods assume green/blue steeper than red (thesis §4.5), so they cannot deepen the "
            "wrinkles beyond green/blue here")


def _not_a_correction_output(folder) -> str | None:
    import json

    try:
        record = json.loads((Path(folder) / "correction.json").read_text())
        ours = (isinstance(record, dict) and "method" in record and isinstance(record.get("software"), dict)
                and "napari-skinps" in record["software"])
    except (OSError, ValueError):
        ours = False
    return None if ours else "no 'skinps correct' correction.json in it"


def _folder_options(out_dir, overwrite: bool, inputs, source) -> dict:
    """Arguments of :mod:`napari_skinps.io.output`; refuses an output inside the input reconstruction."""
    if source is not None and Path(source).resolve() in Path(out_dir).resolve().parents:
        raise InterreflectionError(f"output folder {out_dir} must not be inside the input {source}")
    return {"overwrite": overwrite, "inputs": [p for p in (source, *inputs) if p],
            "not_ours": _not_a_correction_output, "what": "'skinps correct'"}


def check_correction_output(out_dir, *, overwrite: bool = False, inputs=(), source=None) -> Path:
    """Refuse an output folder before the work: a file, an input (or inside ``source``), the home folder, a
    non-empty folder unless ``overwrite`` — and then only a previous correction output. Returns it resolved."""
    from ..io.output import check_output_folder

    return check_output_folder(out_dir, **_folder_options(out_dir, overwrite, inputs, source))


def write_correction(run: CorrectionRun, out_dir, *, overwrite: bool = False, inputs=()) -> Path:
    """Write the output folder of a run (module docstring), atomically; returns the folder.

    Parameters
    ----------
    run : CorrectionRun
    out_dir : path
        New or empty; with ``overwrite`` a previous correction output is replaced (nothing else is).
    overwrite : bool
    inputs : sequence of path
        Files and folders the output must not contain or replace (the reconstruction folder is added).
    """
    from ..io.imagefile import write_image
    from ..io.jsonio import json_text
    from ..io.native import write_height_tiff
    from ..io.output import output_folder

    res, ps = run.result, run.result.params["pixel_size_mm"]
    with output_folder(out_dir, **_folder_options(out_dir, overwrite, inputs, run.source)) as tmp:
        meta = {"method": run.settings.method, "integrator": run.integrator}
        write_height_tiff(tmp / "height_corrected.tif", res.height_mm, pixel_size_mm=ps, unit="mm", extra=meta)
        write_height_tiff(tmp / "difference.tif", res.difference_mm, pixel_size_mm=ps, unit="mm",
                          extra={**meta, "what": "corrected - red"})
        if "t" in res.diagnostics:
            write_height_tiff(tmp / "t.tif", res.diagnostics["t"], pixel_size_mm=ps, unit="1",
                              extra={"what": "path t"})
        write_image(tmp / "wrinkle_mask.png", res.wrinkle_mask.astype(np.uint8) * 255)
        if run.calibration is not None:
            rows = "".join(f"{r['weight']:.3f},{r['rms_um']:.3f}\n" for r in run.calibration.to_dict()["table"])
            (tmp / "weight_calibration.csv").write_text("weight,rms_wrinkle_error_um\n" + rows)
        (tmp / "correction.json").write_text(json_text(run.record), encoding="utf-8")
    return Path(out_dir).resolve()
