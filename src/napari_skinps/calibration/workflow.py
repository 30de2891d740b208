"""The calibration steps as one Qt-free workflow: what ``skinps calibrate`` and the "Calibration" dock both run.

Each ``run_*`` takes the step's input (arrays, or a :class:`~.workflow_stacks.StackSource`), a settings
dataclass and the calibration so far, and returns a :class:`StepResult`: the updated :class:`~.file.Calibration`
(the step's part replaced, ``sources[step]`` recorded), the library result and the text to show. The command reads files and
prints; the dock takes layers and shows; neither decides anything a step does. The steps on light stacks
(spheres, white target) are in :mod:`~napari_skinps.calibration.workflow_stacks`.

Public objects
--------------
StepResult                          updated calibration, the step's result, a summary and warnings.
linear_rgb                          an RGB image as float32 minus the black level, and its saturation level.
locate_chart                        ColorChecker corners in a linear RGB image of any scale.
updated_calibration                 a calibration (or a new one) with one step's part replaced and its source.
ChartSettings, run_chart            ColorChecker → colour-correction matrix (ΔE2000 before / after).
ExposureSettings, run_exposure      chart under each LED colour → balanced exposure times.
CrosstalkSettings, run_crosstalk    white target under each LED colour alone → mixing matrix.
ScaleSettings, run_scale            checkerboard or ruler → pixel size.
SCALE_METHODS                       the pixel-size methods of :func:`run_scale`.
open_calibration, save_calibration  the file's calibration (or an empty one); merge steps into the file.
calibrated_copy                     an acquisition with a calibration applied, or referring to it (``attach``).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .colour_checker import NEUTRAL_PATCHES, PATCH_NAMES, detect_chart, patch_statistics
from .errors import CalibrationError
from .exposure import CrosstalkWarning, balance_exposures, crosstalk_matrix
from .file import Calibration, DEFAULT_STEPS, apply_calibration, calibration_id, check_compatible
from .file import read_calibration, write_calibration

__all__ = [
    "SCALE_METHODS",
    "ChartSettings",
    "CrosstalkSettings",
    "ExposureSettings",
    "ScaleSettings",
    "StepResult",
    "calibrated_copy",
    "linear_rgb",
    "locate_chart",
    "open_calibration",
    "run_chart",
    "run_crosstalk",
    "run_exposure",
    "run_scale",
    "save_calibration",
    "updated_calibration",
]

#: Balanced exposures that bring the chart's white above this fraction of saturation get a warning.
MAX_PREDICTED_PEAK = 0.98
SCALE_METHODS = ("checkerboard", "ruler")


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one calibration step produced.

    Parameters
    ----------
    step : str
        Its key in ``Calibration.sources`` ("chart", "exposure", "crosstalk", "lights", "flat_field", "scale").
    calibration : Calibration
        The calibration given to the step with its part replaced.
    result : object
        The library result (``ChartCalibration``, ``ExposureBalance``, ``Crosstalk``, ``LightCalibration`` /
        intensities, ``FlatField``, ``PixelScale``).
    summary : str
        What to show (may span lines).
    warnings : tuple of str
        What the user should act on (saturation ahead, an ill-conditioned matrix, patches left out).
    """

    step: str
    calibration: Calibration
    result: object
    summary: str
    warnings: tuple = ()


def linear_rgb(image, black_level: float = 0.0, *, name: str = "image") -> tuple[np.ndarray, float | None]:
    """An RGB image as float32 with ``black_level`` subtracted (clipped at 0), and its saturation level.

    Returns
    -------
    rgb : (H, W, 3) float32 ndarray
    saturation_level : float or None
        The integer dtype's maximum minus ``black_level``; None for a float image (no known saturation).

    Raises
    ------
    CalibrationError
        Not an (H, W, ≥ 3) image.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise CalibrationError(f"{name}: need an RGB image, got shape {img.shape}")
    sat = float(np.iinfo(img.dtype).max) - black_level if img.dtype.kind in "ui" else None
    return np.clip(img[..., :3].astype(np.float32) - np.float32(black_level), 0, None), sat


def locate_chart(rgb) -> np.ndarray:
    """(4, 2) ColorChecker corners (row, col) in a linear RGB image of any scale (scaled to its maximum)."""
    img = np.asarray(rgb, dtype=np.float32)
    return detect_chart(img / max(float(img.max()), 1e-12))


def updated_calibration(calibration: Calibration | None, step: str, source: dict, **parts) -> Calibration:
    """``calibration`` (None: a new one) with ``parts`` replaced and ``sources[step]`` recorded."""
    return (calibration or Calibration()).updated(step, source, **parts)


# ---------------------------------------------------------------------------------------------- chart, exposure
@dataclass(frozen=True)
class ChartSettings:
    """Chart step: where the patches are and how the CCM is fitted (:func:`~.colour_correction.calibrate_chart`).

    ``corners`` (4 (row, col) points: top-left, top-right, bottom-right, bottom-left) None: detect the chart.
    ``terms`` (Cheung 2004) and ``degree`` (Finlayson 2015, Vandermonde) None: colour-science's defaults.
    """

    corners: tuple | None = None
    margin: float = 0.2
    black_level: float = 0.0
    method: str = "Cheung 2004"
    terms: int | None = None
    degree: int | None = None
    white_preservation: bool = False
    exclude_saturated: bool = False


def run_chart(image, settings: ChartSettings = ChartSettings(), calibration: Calibration | None = None, *,
              name: str = "") -> StepResult:
    """Colour-correction matrix from an (H, W, 3) image of the ColorChecker 24; ``result`` a ``ChartCalibration``."""
    from .colour_correction import calibrate_chart

    s = settings
    rgb, sat = linear_rgb(image, s.black_level, name=name or "chart image")
    options = {k: v for k, v in (("terms", s.terms), ("degree", s.degree)) if v is not None}
    res = calibrate_chart(rgb, corners=s.corners, margin=s.margin, saturation_level=sat, method=s.method,
                          white_preservation=s.white_preservation, exclude_saturated=s.exclude_saturated, **options)
    source = {"from": name, "corners_rc": res.corners.round(2).tolist(), "detected": res.detected,
              "margin": s.margin, "black_level": s.black_level}
    d = res.colour_correction.summary()
    summary = (f"colour correction ({s.method}) on {len(res.colour_correction.used_patches)} patches: ΔE2000 mean "
               f"{d['delta_e_before_mean']:.2f} → {d['delta_e_after_mean']:.2f}, max {d['delta_e_before_max']:.2f} "
               f"→ {d['delta_e_after_max']:.2f}")
    left_out = [PATCH_NAMES[i] for i in np.flatnonzero(res.patches.saturated)]
    notes = (f"saturated patches left out of the fit: {', '.join(left_out)}",) if left_out else ()
    return StepResult("chart", updated_calibration(calibration, "chart", source, colour_correction=res.colour_correction),
                      res, summary, notes)


@dataclass(frozen=True)
class ExposureSettings:
    """Exposure step: the times (ms, R G B) the chart was taken with; corners None: detect the chart;
    ``reference_channel`` (kept at its time) None: the strongest."""

    exposure_ms: tuple = (10.0, 10.0, 10.0)
    corners: tuple | None = None
    margin: float = 0.2
    black_level: float = 0.0
    reference_channel: str | None = None


def run_exposure(image, settings: ExposureSettings = ExposureSettings(), calibration: Calibration | None = None,
                 *, name: str = "") -> StepResult:
    """Exposure times balancing R, G, B on the neutral row of a chart whose channel c is lit by LED colour c."""
    s = settings
    rgb, sat = linear_rgb(image, s.black_level, name=name or "chart image")
    corners = locate_chart(rgb) if s.corners is None else s.corners
    stats = patch_statistics(rgb, corners, margin=s.margin, saturation_level=sat)
    n = list(NEUTRAL_PATCHES)
    bal = balance_exposures(stats.values[n], exposure_times_s=[t / 1e3 for t in s.exposure_ms],
                            reference_channel=s.reference_channel, saturation_level=sat,
                            saturated=stats.saturated[n])
    summary = ("exposures: " + ", ".join(f"{c} {1e3 * t:.4g} ms" for c, t in bal.exposure_times_s.items())
               + f" (reference {bal.reference_channel}, neutral residual {100 * bal.residual:.2f} %)")
    notes = ()
    if bal.predicted_peak is not None and bal.predicted_peak > MAX_PREDICTED_PEAK:
        notes = (f"with these exposures the chart's white reaches {100 * bal.predicted_peak:.0f} % of saturation; "
                 "lower all of them by the same factor",)
    source = {"from": name, "exposure_ms": [float(t) for t in s.exposure_ms]}
    return StepResult("exposure", updated_calibration(calibration, "exposure", source, exposure=bal), bal, summary, notes)


# ---------------------------------------------------------------------------------------------- crosstalk
@dataclass(frozen=True)
class CrosstalkSettings:
    """Crosstalk step: black level subtracted from the three white-target images."""

    black_level: float = 0.0


def run_crosstalk(images, settings: CrosstalkSettings = CrosstalkSettings(), calibration: Calibration | None = None,
                  *, names=()) -> StepResult:
    """3 × 3 channel × LED mixing matrix from RGB images of a white target under the red, green, blue LED alone."""
    names = list(names) or [f"image {i}" for i in range(len(images))]
    rgbs = [linear_rgb(im, settings.black_level, name=n)[0] for im, n in zip(images, names)]
    if len({im.shape for im in rgbs}) != 1:
        raise CalibrationError(f"crosstalk images differ in size: {dict(zip(names, (im.shape for im in rgbs)))}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CrosstalkWarning)
        xt = crosstalk_matrix(np.stack(rgbs))
    notes = tuple(str(w.message) for w in caught if issubclass(w.category, CrosstalkWarning))
    summary = f"crosstalk matrix (channel × LED), condition number {xt.condition:.2f}:\n{np.round(xt.matrix, 4)}"
    return StepResult("crosstalk", updated_calibration(calibration, "crosstalk", {"from": names}, crosstalk=xt), xt, summary,
                      notes)


# ---------------------------------------------------------------------------------------------- scale
@dataclass(frozen=True)
class ScaleSettings:
    """Pixel-size step: ``method`` one of :data:`SCALE_METHODS`; a checkerboard's inner corners
    ``pattern`` (columns, rows) and ``square_mm``, or a ruler's two points ``ruler_rc`` (row, col; pixels) and
    their ``distance_mm``."""

    method: str = "checkerboard"
    pattern: tuple = (9, 6)
    square_mm: float = 2.0
    ruler_rc: tuple | None = None
    distance_mm: float = 10.0


def run_scale(image=None, settings: ScaleSettings = ScaleSettings(), calibration: Calibration | None = None, *,
              name: str = "") -> StepResult:
    """Pixel size (mm) from a checkerboard ``image`` or two ruler points (``image`` unused)."""
    from .scale import pixel_size_from_checkerboard, pixel_size_from_ruler

    s = settings
    if s.method == "checkerboard":
        if image is None:
            raise CalibrationError("scale: the checkerboard method needs the image of the board")
        ps = pixel_size_from_checkerboard(image, tuple(s.pattern), s.square_mm)
    elif s.method == "ruler":
        if s.ruler_rc is None or len(s.ruler_rc) != 2:
            raise CalibrationError(f"scale: the ruler method needs two (row, col) points, got {s.ruler_rc}")
        ps = pixel_size_from_ruler(s.ruler_rc[0], s.ruler_rc[1], s.distance_mm)
    else:
        raise CalibrationError(f"scale method {s.method!r} is unknown; choose one of {list(SCALE_METHODS)}")
    extra = f", spread {100 * ps.spread:.2f} %, anisotropy {100 * ps.anisotropy:+.2f} %" if ps.spread else ""
    summary = f"pixel size {ps.pixel_size_mm:.6g} mm ({ps.method}{extra})"
    return StepResult("scale", updated_calibration(calibration, "scale", {"from": name, **ps.source}, pixel_scale=ps), ps,
                      summary)


# ---------------------------------------------------------------------------------------------- the file
def _json_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise CalibrationError(f"calibration file {path} must end in .json")
    return path


def open_calibration(path: str | os.PathLike) -> Calibration:
    """The calibration in ``path``, or an empty one when the file does not exist yet."""
    path = _json_path(path)
    return read_calibration(path) if path.exists() else Calibration()


def save_calibration(calibration: Calibration, path: str | os.PathLike, *, device: str = "") -> Calibration:
    """Merge the steps ``calibration`` holds into the file ``path`` (created if missing; its other steps kept) and
    write it atomically; returns what was written (:meth:`~.file.Calibration.merged_with`)."""
    merged = open_calibration(path).merged_with(calibration, device=device)
    write_calibration(merged, path, overwrite=True)
    return merged


def calibrated_copy(acquisition, calibration_path: str | os.PathLike, *, apply: bool,
                    colour_correction: bool = False):
    """An acquisition corrected by the calibration file (``apply``), or referring to it so that reconstruction
    applies it (``apply=False``: ``metadata.calibration`` and ``extra["attached_calibration"]`` = reference, ID).

    Raises
    ------
    CalibrationError
        The file is invalid or for another number of lights or framing (checked before anything refers to it).
    """
    path = Path(calibration_path)
    cal, ref, file_id = read_calibration(path), str(path.resolve()), calibration_id(path)
    if apply:
        steps = DEFAULT_STEPS + (("colour_correction",) if colour_correction else ())
        return apply_calibration(acquisition, cal, steps=steps, reference=ref, file_id=file_id)
    check_compatible(acquisition, cal, what=str(path))
    meta = acquisition.metadata
    extra = {**meta.extra, "attached_calibration": {"reference": ref, "id": file_id}}
    return acquisition.replace(metadata=dataclasses.replace(meta, calibration=ref, extra=extra))

