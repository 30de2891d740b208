"""Interreflection correction from the differences between the red, green and blue reconstructions
(thesis Chapter 4).

Skin wrinkles are concave: light bounces inside them and scatters under the surface, so photometric stereo
(PS) recovers them too shallow in red light, where skin reflects most and light spreads furthest under the
surface; in green and blue the thesis measured deeper, even over-deep, wrinkles (§4.6.2, §4.7.2). Both
methods start from the red gradients (the channel with the smallest height error overall) and move them
toward the other channels where those disagree. Qt-free; arrays in, :class:`CorrectionResult` out.

Public objects
--------------
correct_interreflection   dispatcher: per-channel gradients → corrected height (mm), gradients, mask
                          (the segmentation weight can be calibrated: :mod:`.weight_calibration`)
CORRECTION_METHODS        registry ``name -> function``: ``"segmentation"`` (§4.6.3), ``"gradient_spread"`` (§4.7.3)
SegmentationParams        parameters of the segmentation-based method (the method itself:
                          :mod:`napari_skinps.interreflection.segmentation_method`)
GradientSpreadParams      parameters of the gradient-spread method (path, prior, weights, bounds); the
                          gradient-space optimisation itself is :mod:`napari_skinps.interreflection.gradient_spread`
CorrectionResult          frozen record: height_mm, p, q, wrinkle_mask, params, diagnostics
gradients_from_normals    ``{channel: (H, W, 3) normals}`` → ``{channel: (p, q)}``
gradients_from_reconstruction  red, green, blue gradients + common mask + pixel size of a reconstruction
grow_wrinkle_mask         grow each wrinkle region by a multiple of its own half-width (segmentation method)
channel_slope_ratios      green/blue/white slope over red's on given pixels (checks the methods' assumption)
method_params             a method's params record from None, a dict or the record (validated)
integrability_residual    discrete curl ``∂p/∂y − ∂q/∂x`` on the cell grid (Dong & Liang constraint)
profile_line_across_wrinkle  end points of a line across the most corrected wrinkle (before/after profile)
InterreflectionError      invalid input (a ``ValueError``)

The equations, the parameters and the measured accuracy are in ``docs/interreflection.md``.

References
----------
.. [Thesis] Chapter 4: §4.6.3 (segmentation-based algorithm, pseudo-code), §4.7.3 (gradient spread,
   Fig. 4.13, eqs. 4.3–4.9), Appendix B.2 (integrability constraint ``|r·P(c,r) − c·Q(c,r)|``).
.. [DL] Q. Dong, J. Liang, constraint ``r·P = c·Q`` between the Fourier transforms of the gradients of a
   height field (thesis refs. [113, 114]); by Parseval ``Σ|r·P − c·Q|² ∝ ‖∂p/∂y − ∂q/∂x‖²``.
.. [ISO] ISO 16610-61: areal Gaussian filter, σ = λc·√(ln 2 / (2π²)) (thesis eq. 4.2, α = √(ln 2/π)).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property

import numpy as np
from scipy import ndimage

from .gradient_spread import (GradientSpreadParams, InterreflectionError, _curl, integrability_residual,
                              spread_gradients)
from .albedo_extrapolation import AlbedoExtrapolationParams, acted_mask, albedo_extrapolation
from .auto import AutoParams, auto_correction
from .diffusion_deconvolution import DiffusionDeconvolutionParams, diffusion_deconvolution
from .nayar import NayarParams, nayar1991
from .segmentation_method import SegmentationParams, grow_wrinkle_mask, segmentation_correction
from ..reconstruction.gradients import normals_to_gradients
from ..reconstruction.integration import INTEGRATORS, integrate

__all__ = [
    "CORRECTION_METHODS",
    "REQUIRED_CHANNELS",
    "CorrectionResult",
    "GradientSpreadParams",
    "InterreflectionError",
    "SegmentationParams",
    "correct_interreflection",
    "gradients_from_normals",
    "gradients_from_reconstruction",
    "albedo_from_reconstruction",
    "channel_slope_ratios",
    "grow_wrinkle_mask",
    "method_params",
    "integrability_residual",
    "profile_line_across_wrinkle",
]

#: Channels both methods need.
REQUIRED_CHANNELS = ("red", "green", "blue")


# ----------------------------------------------------------------------------------- records
@dataclass(frozen=True, eq=False)
class CorrectionResult:
    """Output of :func:`correct_interreflection`.

    Attributes
    ----------
    height_mm : (H, W) float32 ndarray
        Corrected height, mm, NaN outside the valid mask, zero mean inside.
    p, q : (H, W) float32 ndarray
        The corrected gradients (dimensionless, ``p = ∂z/∂x``, ``q = ∂z/∂y``, y up).
    wrinkle_mask : (H, W) bool ndarray
        Where the method acted: the wrinkle pixels after mask growth (segmentation), or the pixels whose gradient
        moved by more than 3× the median move (gradient spread).
    params : dict
        Method, integrator and the method's parameters (JSON-serialisable).
    diagnostics : dict
        ``height_red_mm`` (H, W) float32 (the uncorrected red height), ``residual_rms_red`` /
        ``residual_rms`` (RMS integrability residual before/after), ``timings_s``; gradient spread adds
        ``t`` (H, W) float32, the chosen path parameter; segmentation adds ``segmented_mask`` (H, W) bool (the
        wrinkle pixels before mask growth). ``slope_ratio``: per channel, the median gradient magnitude on the
        acted pixels over red's (both methods assume green/blue > 1 > … i.e. red too shallow, green/blue too
        steep; see :func:`channel_slope_ratios`).
    """

    height_mm: np.ndarray
    p: np.ndarray
    q: np.ndarray
    wrinkle_mask: np.ndarray
    params: dict
    diagnostics: dict = field(default_factory=dict)

    @cached_property  # a median over the whole map: computed once (the CLI and the dock read it several times)
    def difference_mm(self) -> np.ndarray:
        """(H, W) float32: corrected − red height (mm), the depth the correction added (negative = deeper).

        Both heights have their own zero mean, so their plain difference carries a constant (the mean depth
        added); it is removed here: the median difference over the valid pixels the method did not act on
        (``~wrinkle_mask``) is 0, so 0 means "unchanged" (exactly so outside the wrinkles for the
        segmentation method)."""
        d = self.height_mm - self.diagnostics["height_red_mm"]
        calm = np.isfinite(d) & ~self.wrinkle_mask
        return (d - np.float32(np.median(d[calm]))).astype(np.float32) if calm.any() else d


# ----------------------------------------------------------------------------------- helpers
def gradients_from_normals(normals: dict, *, mask=None) -> dict:
    """Per-channel gradients from per-channel unit normals (:func:`~napari_skinps.reconstruction.gradients.normals_to_gradients`).

    Parameters
    ----------
    normals : dict of str to (H, W, 3) array_like
        Normals per channel, camera frame.
    mask : (H, W) bool array_like, optional

    Returns
    -------
    dict of str to (p, q)
        (H, W) float32 gradients, 0 outside ``mask``.
    """
    return {ch: normals_to_gradients(n, mask=mask) for ch, n in normals.items()}


def channel_slope_ratios(gradients: dict, where) -> dict:
    """Median gradient magnitude of each channel over red's, on the pixels ``where``.

    Both corrections assume that in wrinkles red is too shallow and green/blue too steep (thesis §4.5, Fig.
    4.11), i.e. ratios > 1 for green and blue; with ratios ≤ 1 they can only move the depth towards
    green/blue, not beyond. NaN where ``where`` is empty.

    Parameters
    ----------
    gradients : dict of str to (p, q)
        (H, W) gradients per channel, red included.
    where : (H, W) bool array_like

    Returns
    -------
    dict of str to float
        Every channel but red.
    """
    where = np.asarray(where, dtype=bool)
    if not where.any():
        return {c: float("nan") for c in gradients if c != "red"}
    red = np.median(np.hypot(*(a[where] for a in gradients["red"])))
    return {c: float(np.median(np.hypot(pq[0][where], pq[1][where])) / red) if red > 0 else float("nan")
            for c, pq in gradients.items() if c != "red"}


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a, dtype=np.float64))))


# ----------------------------------------------------------------------------------- methods
def _gradient_spread(g: dict, *, valid, pixel_size_mm, integrator, labels, params: GradientSpreadParams,
                     z_red: np.ndarray, **_) -> tuple:
    p, q, t, iters = spread_gradients(g, pixel_size_mm=pixel_size_mm, valid=valid, params=params)
    z = integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
    acted = acted_mask(np.hypot(p - g["red"][0], q - g["red"][1]), valid)
    return z, p, q, acted, {"t": np.where(valid, t, np.nan).astype(np.float32), "cg_iterations": iters}


#: ``name -> method``; every method is called as ``f(g, valid=, pixel_size_mm=, integrator=, labels=, params=,
#: z_red=, albedo=)`` and returns ``(height, p, q, acted mask, diagnostics)``. The thesis's two methods use red
#: as their base; the others estimate the channels' bias from the three channels (they need the PS albedo).
CORRECTION_METHODS = {"auto": auto_correction, "segmentation": segmentation_correction,
                      "gradient_spread": _gradient_spread, "albedo_extrapolation": albedo_extrapolation,
                      "diffusion_deconvolution": diffusion_deconvolution, "nayar1991": nayar1991}
_PARAMS = {"auto": AutoParams, "segmentation": SegmentationParams, "gradient_spread": GradientSpreadParams,
           "albedo_extrapolation": AlbedoExtrapolationParams, "diffusion_deconvolution": DiffusionDeconvolutionParams,
           "nayar1991": NayarParams}
#: Methods that need the channels' PS albedo maps (``albedo=``).
NEEDS_ALBEDO = ("albedo_extrapolation", "diffusion_deconvolution", "nayar1991")


# ----------------------------------------------------------------------------------- dispatcher
def _check_inputs(gradients, mask, labels, pixel_size_mm):
    if not isinstance(gradients, dict):
        raise InterreflectionError(f"gradients must be a dict {{channel: (p, q)}}, got {type(gradients).__name__}")
    missing = [c for c in REQUIRED_CHANNELS if c not in gradients]
    if missing:
        raise InterreflectionError(
            f"the interreflection corrections need red, green and blue gradients; missing {', '.join(missing)} "
            f"(got {', '.join(gradients) or 'none'}); reconstruct with channels red, green and blue")
    g, shape = {}, None
    for ch in REQUIRED_CHANNELS:
        try:
            p, q = gradients[ch]
        except (TypeError, ValueError):
            raise InterreflectionError(f"gradients[{ch!r}] must be a pair (p, q) of (H, W) arrays") from None
        p, q = np.asarray(p, np.float32), np.asarray(q, np.float32)
        if p.ndim != 2 or p.shape != q.shape:
            raise InterreflectionError(f"gradients[{ch!r}]: p and q must be equal (H, W) arrays, got {p.shape} "
                                       f"and {q.shape}")
        if shape is not None and p.shape != shape:
            raise InterreflectionError(f"gradients[{ch!r}] has shape {p.shape} but red has {shape}; all channels "
                                       "must have the same shape")
        shape = p.shape
        g[ch] = (p, q)
    if isinstance(pixel_size_mm, bool) or not isinstance(pixel_size_mm, (int, float, np.floating)) \
            or not (math.isfinite(pixel_size_mm) and pixel_size_mm > 0):
        raise InterreflectionError(f"pixel_size_mm must be a positive number (the parameters are in mm), got "
                                   f"{pixel_size_mm!r}; calibrate the pixel size first")
    valid = np.ones(shape, bool)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != shape:
            raise InterreflectionError(f"mask must have the gradients' shape {shape}, got {m.shape}")
        valid &= m.astype(bool)
    for ch, (p, q) in g.items():
        valid &= np.isfinite(p) & np.isfinite(q)
    if not valid.any():
        raise InterreflectionError("no valid pixel (mask empty or gradients not finite)")
    if not valid.all():          # (on a full valid rectangle the float32 inputs are used without a copy)
        g = {ch: (np.where(valid, p, 0).astype(np.float32), np.where(valid, q, 0).astype(np.float32))
             for ch, (p, q) in g.items()}
    if labels is not None and np.shape(labels) != shape:
        raise InterreflectionError(f"labels must have the gradients' shape {shape}, got {np.shape(labels)}")
    return g, valid, float(pixel_size_mm)


def method_params(method: str, params=None):
    """The params record of ``method`` from None (defaults), a dict (field names) or the record itself.

    Raises
    ------
    InterreflectionError
        Unknown method or parameter names (the message lists the valid ones), or a bad value.
    """
    if method not in _PARAMS:
        raise InterreflectionError(f"unknown correction method {method!r}; valid methods: "
                                   f"{', '.join(sorted(_PARAMS))}")
    cls = _PARAMS[method]
    if params is None:
        return cls()
    if isinstance(params, dict):
        unknown = sorted(set(params) - {f.name for f in fields(cls)})
        if unknown:
            raise InterreflectionError(f"params for {method!r}: unknown parameter(s) {', '.join(unknown)}; "
                                       f"valid: {', '.join(f.name for f in fields(cls))}")
        try:
            return cls(**params)
        except (TypeError, ValueError) as exc:
            raise InterreflectionError(f"params for {method!r}: {exc}") from None
    if not isinstance(params, cls):
        raise InterreflectionError(f"params for {method!r} must be a {cls.__name__} or dict, got "
                                   f"{type(params).__name__}")
    return params


def correct_interreflection(gradients: dict, *, method: str, pixel_size_mm: float, integrator: str = "dct",
                            mask=None, labels=None, params=None, albedo=None) -> CorrectionResult:
    """Correct the interreflection (and subsurface) depth error of wrinkles from the red, green, blue gradients.

    Parameters
    ----------
    gradients : dict of str to (p, q)
        Per channel (H, W) gradients, dimensionless, ``p = ∂z/∂x`` (x right), ``q = ∂z/∂y`` (y up), e.g. from
        :func:`gradients_from_normals`. ``"red"``, ``"green"`` and ``"blue"`` are required; others are ignored.
    method : {"auto", "segmentation", "gradient_spread", "albedo_extrapolation", "diffusion_deconvolution"}
        A key of :data:`CORRECTION_METHODS`.
    pixel_size_mm : float
        Pixel side on the skin (mm); the heights are in mm and all length parameters are in mm.
    integrator : str
        A key of :data:`napari_skinps.reconstruction.integration.INTEGRATORS` (``"dct"``, ``"fft"``, ``"lsq"``).
    mask : (H, W) bool array_like, optional
        Valid pixels (e.g. the intersection of the channels' PS masks); use ``integrator="lsq"`` for a mask
        that is not the full rectangle.
    labels : (H, W) int or bool array_like, optional
        Wrinkle pixels (``labels > 0``) for the segmentation method, e.g. a user-edited napari labels layer;
        default: :func:`napari_skinps.wrinkles.segmentation.segment_wrinkles` of the red height. Ignored by
        ``"gradient_spread"``.
    params : SegmentationParams, GradientSpreadParams, AlbedoExtrapolationParams, ... or dict, optional
        The method's parameters (a dict is passed to the method's params class).
    albedo : dict of str to (H, W) array_like, optional
        The channels' PS albedo maps (red, green, blue), needed by the methods of :data:`NEEDS_ALBEDO`; with
        ``"auto"`` without them the recommended single channel is returned.

    Returns
    -------
    CorrectionResult

    Raises
    ------
    InterreflectionError
        Unknown method (lists the valid ones), missing channels, mismatched shapes, no pixel size, bad
        parameters.

    Notes
    -----
    ``"segmentation"`` changes only the (grown) segmented pixels and depends on the segmentation;
    ``"gradient_spread"`` needs no segmentation, chooses the gradients in gradient space (independent of the
    integrator) and changes the height where the channels' gradients disagree at the scale of wrinkles.
    """
    if method not in CORRECTION_METHODS:
        raise InterreflectionError(f"unknown correction method {method!r}; valid methods: "
                                   f"{', '.join(sorted(CORRECTION_METHODS))}")
    if integrator not in INTEGRATORS:
        raise InterreflectionError(f"unknown integrator {integrator!r}; valid: {', '.join(sorted(INTEGRATORS))}")
    params = method_params(method, params)
    g, valid, ps = _check_inputs(gradients, mask, labels, pixel_size_mm)
    if albedo is not None:
        albedo = {c: np.asarray(albedo[c], np.float32) for c in REQUIRED_CHANNELS if c in albedo}
        bad = [c for c, a in albedo.items() if a.shape != valid.shape]
        if bad:
            raise InterreflectionError(f"albedo of {', '.join(bad)} must have the gradients' shape {valid.shape}")
    if method in NEEDS_ALBEDO and (albedo is None or len(albedo) < len(REQUIRED_CHANNELS)):
        raise InterreflectionError(f"method {method!r} needs the PS albedo of red, green and blue (albedo=); "
                                   "read a reconstruction with albedo_from_reconstruction")
    t0 = time.perf_counter()
    z_red = integrate(*g["red"], method=integrator, mask=valid, pixel_size_mm=ps)
    t1 = time.perf_counter()
    z, p, q, acted, diag = CORRECTION_METHODS[method](g, valid=valid, pixel_size_mm=ps, integrator=integrator,
                                                      labels=labels, params=params, z_red=z_red, albedo=albedo)
    t2 = time.perf_counter()
    z = np.where(valid, z, np.nan).astype(np.float32)
    z -= np.float32(np.nanmean(z, dtype=np.float64))
    cell = valid[1:, 1:] & valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:]
    diag.update(height_red_mm=z_red, timings_s={"integrate_red": t1 - t0, "correction": t2 - t1},
                slope_ratio=channel_slope_ratios(g, acted & valid),
                residual_rms_red=_rms(_curl(*g["red"])[cell]), residual_rms=_rms(_curl(p, q)[cell]))
    def as_record(prm):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(prm).items()}

    record = {"method": method, "integrator": integrator, "pixel_size_mm": ps, method: as_record(params)}
    if "auto" in diag:                      # what auto chose, why, and the chosen method's parameters
        record["auto"] = diag["auto"]
        if diag["auto"]["chosen"] in _PARAMS:
            chosen = diag["auto"]["chosen"]
            record[chosen] = as_record(method_params(chosen, diag["auto"]["evidence"].get("params") or None))
    return CorrectionResult(height_mm=z, p=p, q=q, wrinkle_mask=acted, params=record, diagnostics=diag)


def gradients_from_reconstruction(rec) -> tuple[dict, np.ndarray, float | None]:
    """Red, green, blue gradients, their common valid mask and the pixel size of a reconstruction.

    Parameters
    ----------
    rec : reconstruction.pipeline.Reconstruction or io.results.SavedReconstruction
        In-memory (``reconstruct``) or read back from a folder (``read_reconstruction``).

    Returns
    -------
    gradients : dict of str to (p, q)
        (H, W) float32, 0 outside the mask.
    mask : (H, W) bool ndarray
        Pixels valid in all three channels.
    pixel_size_mm : float or None
    """
    missing = [c for c in REQUIRED_CHANNELS if c not in rec.channels]
    if missing:
        raise InterreflectionError(
            f"the interreflection corrections need red, green and blue; the reconstruction has "
            f"{', '.join(rec.channels) or 'no channel'} (missing {', '.join(missing)}); reconstruct with "
            "channels red, green and blue")
    saved = hasattr(rec, "masks")
    masks = [rec.masks[c] if saved else rec[c].mask for c in REQUIRED_CHANNELS]
    if len({m.shape for m in masks}) != 1:
        raise InterreflectionError(f"channel masks differ in shape: {[m.shape for m in masks]}")
    mask = np.logical_and.reduce(masks)
    normals = {c: (rec.normals(c) if saved else rec[c].normals) for c in REQUIRED_CHANNELS}
    return gradients_from_normals(normals, mask=mask), mask, rec.pixel_size_mm


def albedo_from_reconstruction(rec) -> dict | None:
    """The red, green and blue PS albedo maps of a reconstruction (in memory, or ``<channel>/albedo.tif`` of a
    folder); None when a folder lacks them."""
    if not hasattr(rec, "masks"):
        return {c: np.asarray(rec[c].albedo, np.float32) for c in REQUIRED_CHANNELS}
    import tifffile

    files = {c: rec.path / c / "albedo.tif" for c in REQUIRED_CHANNELS}
    if not all(f.is_file() for f in files.values()):
        return None
    return {c: tifffile.imread(f).astype(np.float32) for c, f in files.items()}


def profile_line_across_wrinkle(difference_mm, height_red_mm, *, pixel_size_mm: float,
                                half_length_mm: float = 2.0) -> np.ndarray:
    """End points of a line across the wrinkle the correction deepened most (for a before/after profile).

    The line passes through the pixel of most negative ``difference_mm`` along the local downhill direction of
    the red height smoothed over 0.3 mm (across the wrinkle), ``half_length_mm`` to each side.

    Parameters
    ----------
    difference_mm, height_red_mm : (H, W) array_like
        Corrected − red height and the red height (mm, NaN outside the mask).
    pixel_size_mm, half_length_mm : float

    Returns
    -------
    (2, 2) float64 ndarray
        ``(row, col)`` pixel coordinates of the two ends (clipped to the image).
    """
    d = np.asarray(difference_mm, np.float64)
    if not np.isfinite(d).any():
        raise InterreflectionError("difference_mm has no finite value")
    r, c = np.unravel_index(np.nanargmin(d), d.shape)
    z = ndimage.gaussian_filter(np.nan_to_num(np.asarray(height_red_mm, np.float64)), 0.3 / pixel_size_mm)
    g_row, g_col = (a[r, c] for a in np.gradient(z))
    norm = math.hypot(g_row, g_col)
    u = np.array([g_row, g_col]) / norm if norm > 0 else np.array([0.0, 1.0])
    half = half_length_mm / pixel_size_mm
    ends = np.array([[r, c] - half * u, [r, c] + half * u])
    return np.clip(ends, 0, np.array(d.shape) - 1)
