"""Calibrate the segmentation method's channel weight against a reference height (Qt-free).

The segmentation method (thesis §4.6.3, :func:`napari_skinps.interreflection.correction.correct_interreflection`) replaces
the wrinkle gradients by ``T = (1 − w)·g_red + w·(g_green + g_blue)/2``. The pseudo-code fixes w = ½, which
recovers the true depth only when red is as much too shallow as green/blue are too deep. How large each error
is depends on the skin, the light and the camera, so a laboratory with a reference device (PRIMOS in the
thesis, or a replica) can measure w once on calibration subjects and use it for the others:

1. register the reference onto the reconstruction (:func:`napari_skinps.validation.registration.register`) and get its
   resampler (our grid → reference grid);
2. :func:`calibrate_weight`: for each w of a grid, correct, resample and take the RMS height error on the
   corrected (wrinkle) pixels, after removing the mean difference over the whole overlap (only those pixels
   change with w); the w with the least error is chosen.

The segmentation is run once and shared by every w. The choice is only as general as the calibration subjects:
the evidence script (``docs/interreflection-evidence.md``) calibrates on one rendered field and reports held-out
fields.

Public objects
--------------
WeightCalibration   chosen weight, the error per weight, the segmented mask used
calibrate_weight    grid search of w against a reference height
register_reference  register a reference onto our red height → (resampler, registration)
calibrate_weight_to_reference  the same from a reference on our grid or its own (registered first)
read_calibrated_params  the segmentation parameters (w, mask growth, segmentation) recorded by ``skinps correct``
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError
from .correction import InterreflectionError, correct_interreflection, method_params

__all__ = ["WeightCalibration", "calibrate_weight", "calibrate_weight_to_reference", "read_calibrated_params",
           "register_reference"]

#: The default grid of weights (step 0.05).
DEFAULT_WEIGHTS = tuple(np.round(np.linspace(0.0, 1.0, 21), 3))


@dataclass(frozen=True, eq=False)
class WeightCalibration:
    """Result of :func:`calibrate_weight`.

    Attributes
    ----------
    weight : float
        The chosen w (least wrinkle RMS error).
    weights : (K,) float64 ndarray
        The weights tried.
    rms_mm : (K,) float64 ndarray
        RMS height error on the corrected pixels (mm) per weight; ``weights[0] = 0`` is red alone on them.
    n_pixels : int
        Corrected pixels inside the reference's overlap that the error is taken over.
    segmented_mask : (H, W) bool ndarray
        The wrinkle pixels (before mask growth) shared by every weight.
    """

    weight: float
    weights: np.ndarray
    rms_mm: np.ndarray
    n_pixels: int
    segmented_mask: np.ndarray

    def rms_at(self, weight: float) -> float:
        """The error (mm) at the tried weight nearest to ``weight``."""
        return float(self.rms_mm[int(np.argmin(np.abs(self.weights - weight)))])

    def to_dict(self) -> dict:
        """JSON-serialisable summary (µm)."""
        return {"weight": self.weight, "n_pixels": self.n_pixels,
                "criterion": "RMS height error on the corrected pixels, mean difference over the overlap removed",
                "table": [{"weight": float(w), "rms_um": 1e3 * float(e)} for w, e in zip(self.weights, self.rms_mm)]}


def _check_reference(reference) -> np.ndarray:
    ref = np.asarray(reference, dtype=np.float64)
    if ref.ndim != 2:
        raise InterreflectionError(f"reference must be a (H, W) height map, got shape {ref.shape}")
    finite = ref[np.isfinite(ref)]
    if finite.size < 10:
        raise InterreflectionError(f"the reference has {finite.size} finite heights (all NaN?); nothing to "
                                   "calibrate the weight on")
    if np.ptp(finite) == 0:
        raise InterreflectionError("the reference is flat (one constant height); it cannot tell the wrinkle depth")
    return ref


def _wrinkle_rms(h_ref_grid, ref, acted_ref_grid) -> tuple[float, int]:
    both = np.isfinite(h_ref_grid) & np.isfinite(ref)
    if both.sum() < 10:
        return np.nan, 0
    d = h_ref_grid[both].astype(np.float64) - ref[both]
    d -= d.mean()
    sel = acted_ref_grid[both]
    if not sel.any():
        return np.nan, 0
    return float(np.sqrt(np.mean(d[sel] ** 2))), int(sel.sum())


def calibrate_weight(gradients: dict, reference, *, pixel_size_mm: float, mask=None, labels=None, params=None,
                     integrator: str = "dct", resample=None, weights=DEFAULT_WEIGHTS,
                     progress=None) -> WeightCalibration:
    """Choose the segmentation method's weight w that best matches a reference height.

    Parameters
    ----------
    gradients : dict of str to (p, q)
        Per channel (H, W) gradients (red, green, blue), as for ``correct_interreflection``.
    reference : (Hr, Wr) array_like
        Reference height, mm, NaN where invalid: on our grid (then ``resample`` is None and the shape must be
        (H, W)) or on its own grid with ``resample``.
    pixel_size_mm : float
        Our pixel size, mm.
    mask, labels, integrator
        As for :func:`~napari_skinps.interreflection.correction.correct_interreflection` (labels: a user-edited wrinkle
        mask; default: the automatic segmentation, run once).
    params : SegmentationParams or dict, optional
        The other parameters of the method (mask growth, segmentation); their ``weight`` is ignored.
    resample : callable, optional
        ``height (H, W) → (Hr, Wr)`` on the reference grid, e.g.
        :meth:`napari_skinps.validation.registration.Registration.resampler`.
    weights : sequence of float
        The grid (each in [0, 1]); default 0, 0.05, …, 1.
    progress : callable ``(message, fraction)``, optional

    Returns
    -------
    WeightCalibration

    Raises
    ------
    InterreflectionError
        Bad weights, a reference of the wrong shape, or no corrected pixel inside the reference.
    """
    w = np.asarray(weights, dtype=np.float64).ravel()
    if w.size < 2 or not np.all(np.isfinite(w)) or w.min() < 0 or w.max() > 1:
        raise InterreflectionError(f"weights must be at least two numbers in [0, 1], got {list(weights)!r}")
    ref = _check_reference(reference)
    if isinstance(params, dict):
        params = {k: v for k, v in params.items() if k != "weight"}
    params = method_params("segmentation", params)
    report = progress or (lambda message, fraction: None)
    to_ref = resample if resample is not None else (lambda h: h)
    first = correct_interreflection(gradients, method="segmentation", pixel_size_mm=pixel_size_mm, mask=mask,
                                    labels=labels, integrator=integrator, params=replace(params, weight=float(w[0])))
    segmented = first.diagnostics["segmented_mask"]
    if resample is None and ref.shape != first.height_mm.shape:
        raise InterreflectionError(f"reference has shape {ref.shape}, the gradients {first.height_mm.shape}; "
                                   "pass resample= (a registration's resampler) for a reference on its own grid")
    acted = np.asarray(to_ref(first.wrinkle_mask.astype(np.float32)), dtype=np.float64) > 0.5
    # the grown mask W with γ = 0 is the same W as the segmentation grown by γ: the growth is done once
    grown = replace(params, mask_growth=0.0)
    rms, n = np.empty(w.size), 0
    for i, wi in enumerate(w):
        report(f"weight {wi:.2f}", i / w.size)
        res = first if i == 0 else correct_interreflection(
            gradients, method="segmentation", pixel_size_mm=pixel_size_mm, mask=mask, labels=first.wrinkle_mask,
            integrator=integrator, params=replace(grown, weight=float(wi)))
        rms[i], n = _wrinkle_rms(np.asarray(to_ref(res.height_mm), dtype=np.float64), ref, acted)
    if not n or not np.isfinite(rms).any():
        raise InterreflectionError("no corrected (wrinkle) pixel lies inside the reference's valid area; "
                                   "nothing to calibrate the weight on")
    report("done", 1.0)
    return WeightCalibration(weight=float(w[int(np.nanargmin(rms))]), weights=w, rms_mm=rms, n_pixels=n,
                             segmented_mask=segmented)


def register_reference(height, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float,
                       **register_options):
    """Register a reference height (another device's grid) onto ``height`` for :func:`calibrate_weight`.

    Returns ``(resample, registration)``: ``resample`` maps a height on our grid onto the reference grid
    (:meth:`~napari_skinps.validation.registration.Registration.resampler`).

    Raises
    ------
    napari_skinps.validation.registration.RegistrationError
        The registration did not converge (no weight is calibrated on it).
    """
    from ..validation.registration import RegistrationError, register

    reg = register(height, reference, pixel_size_mm=pixel_size_mm, reference_pixel_size_mm=reference_pixel_size_mm,
                   **register_options)
    if not reg.converged:
        raise RegistrationError(f"registration onto the reference did not converge: {reg.message}")
    return reg.resampler(reference, pixel_size_mm=pixel_size_mm, reference_pixel_size_mm=reference_pixel_size_mm), reg


def calibrate_weight_to_reference(gradients: dict, reference, *, pixel_size_mm: float,
                                  reference_pixel_size_mm: float, mask=None, labels=None, params=None,
                                  integrator: str = "dct", register: bool | None = None, progress=None,
                                  **register_options):
    """:func:`calibrate_weight` against a reference on our grid or on its own grid (registered onto the red
    height first, :func:`register_reference`).

    ``register``: None (default) registers unless the reference has our shape and pixel size and no
    registration option is given (then it is taken as already on our grid); True always registers; False never
    (the reference must then be on our grid).

    Returns
    -------
    (WeightCalibration, Registration or None)
    """
    from ..reconstruction.integration import integrate

    ref = _check_reference(reference)
    shape = np.shape(gradients["red"][0]) if "red" in gradients else None
    if register is None:
        register = not (ref.shape == shape and np.isclose(reference_pixel_size_mm, pixel_size_mm, rtol=1e-6)
                        and not register_options)
    resample = reg = None
    if register:
        report = progress or (lambda message, fraction: None)
        report("registering the reference", 0.0)
        valid = np.ones(shape, bool) if mask is None else np.asarray(mask, bool)
        z_red = integrate(*gradients["red"], method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
        z_red = np.where(valid, z_red, np.nan)
        resample, reg = register_reference(z_red, ref, pixel_size_mm=pixel_size_mm,
                                           reference_pixel_size_mm=reference_pixel_size_mm, **register_options)
    cal = calibrate_weight(gradients, ref, pixel_size_mm=pixel_size_mm, mask=mask, labels=labels, params=params,
                           integrator=integrator, resample=resample, progress=progress)
    return cal, reg


#: The segmentation parameters that ``--weight-from`` carries over with the weight (a weight is calibrated for them).
CARRIED_PARAMS = ("weight", "mask_growth", "segmentation_method", "segmentation_params")


def read_calibrated_params(path) -> dict:
    """The segmentation parameters recorded by ``skinps correct`` in ``correction.json`` (a folder or the file):
    ``{"weight", "mask_growth", "segmentation_method", "segmentation_params"}``, plus ``"calibrated"`` (bool:
    the weight came from ``--calibrate``) and ``"labels"`` (the labels file used then, or None: automatic).

    Raises
    ------
    FileNotFoundError
        No ``correction.json``.
    InterreflectionError
        The file is not a segmentation correction or its weight is not in [0, 1].
    """
    p = Path(path)
    p = p / "correction.json" if p.is_dir() else p
    if not p.is_file():
        raise InputNotFoundError(f"{p}: no correction.json (a `skinps correct --method segmentation` output)")
    try:
        record = json.loads(p.read_text())
        seg = record["segmentation"]
        out = {k: seg[k] for k in CARRIED_PARAMS}
    except (json.JSONDecodeError, KeyError, TypeError):
        raise InterreflectionError(f"{p}: not a segmentation correction record (needs "
                                   f"segmentation.{', '.join(CARRIED_PARAMS)})") from None
    w = out["weight"]
    if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 <= w <= 1:
        raise InterreflectionError(f"{p}: segmentation.weight must be in [0, 1], got {w!r}")
    out["calibrated"] = bool(record.get("calibration"))
    out["labels"] = record.get("labels")
    return out
