"""``method="auto"``: choose, per acquisition, the correction the evidence supports (Qt-free).

The three channels see one geometry under three albedos ρ_c (the channels' median PS albedo), so how they
disagree says which effect biases them (``docs/interreflection.md``):

1. **Is there a bias?** The relief (gradients band-passed: low-pass σ = ``noise_px`` against pixel noise,
   high-pass ``relief_cutoff_mm`` against the form) of the highest-albedo channel over the lowest's, both
   projected on the middle one (independent noises then do not bias it): if they agree within
   ``min_spread`` (the "spread"), or the albedos are too close to extrapolate from (noise gain
   ``‖w‖ > max_noise_gain``), the result is the single channel of lowest albedo (or, without albedos,
   :func:`~napari_skinps.interreflection.recommend.recommended_channel`).
2. **Which model?** The least-squares position λ of the middle-albedo channel's gradients between the lowest's
   (0) and the highest's (1). A bias linear in albedo (one-bounce interreflection: ``v_c = n + ρ_c m``) puts
   it at ``(ρ_mid − ρ_low)/(ρ_high − ρ_low)``; a white specular term added to every channel
   (``v_c = n + s/ρ_c``) at the same in 1/ρ. Within ``max_position_error`` of one →
   ``albedo_extrapolation`` in that basis (to zero albedo, resp. to infinite albedo).
   Checked first: **a blur growing with albedo** (a translucent slab: the diffuse light spread by subsurface
   scattering over millimetres) spreads the channels' relief by tens of % where interreflection and a white
   specular term spread it by a few %: ``spread ≥ min_blur_spread`` → :data:`BLUR_METHOD`; the position
   test is used only up to ``max_model_spread``.
3. Anything else (λ where neither model puts it, e.g. channels whose blur is not ordered by albedo) → the
   single channel of lowest albedo: no model is trusted to beat it.

The thresholds were chosen on the bench's "train" scenes only (``scripts/evaluate_interreflection.py``) and are
recorded with the choice, its reason and the evidence in ``correction.json``.

Public objects
--------------
AutoParams         the thresholds of the choice
choose_method      (gradients, albedo, valid, pixel size) → (method or channel, reason, evidence)
auto_correction    the method (the dispatcher's signature): runs the chosen one
BLUR_METHOD        the method of the subsurface case (step 2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .albedo_extrapolation import CHANNELS, channel_albedos, extrapolation_weights
from .errors import InterreflectionError
from .gradient_spread import _SIGMA_PER_CUTOFF

__all__ = ["AutoParams", "auto_correction", "choose_method"]

#: The method of the subsurface branch and why (chosen on the bench's "train" subsurface scenes).
BLUR_METHOD = "diffusion_deconvolution"
BLUR_REASON = ("the three channels deconvolved jointly by the blur their ratios show (on the six train subsurface "
               "scenes 0.34×–0.89× the best channel, mean 0.69×; the zero-albedo extrapolation 0.65×–1.73×, mean "
               "0.97×: the worst case decides)")


@dataclass(frozen=True)
class AutoParams:
    """Thresholds of the automatic choice (see the module docstring).

    Parameters
    ----------
    min_spread : float
        Smallest relative relief-slope spread ``1 − s_high/s_low`` taken as a bias to correct.
    max_position_error : float
        Largest accepted distance between where the middle-albedo channel's gradients lie between the other
        two (a least-squares position, 0 = lowest, 1 = highest albedo) and where a model puts them.
    max_model_spread, min_blur_spread : float
        Largest relief spread for the position test (interreflection, white specular term) and smallest taken
        as a subsurface blur; between them no model is trusted (bench "train" scenes: interreflection ≤ 0.055,
        glossy ≤ 0.123, subsurface ≥ 0.53; the thresholds keep a margin of ~20 %).
    max_noise_gain : float
        Largest accepted noise amplification of the extrapolation.
    relief_cutoff_mm : float
        λc (mm) of the Gaussian high-pass that separates the relief from the form.
    noise_px : float
        σ (pixels) of the Gaussian low-pass applied before the statistics (pixel noise).
    """

    min_spread: float = 0.03
    max_position_error: float = 0.06
    max_model_spread: float = 0.15
    min_blur_spread: float = 0.4
    max_noise_gain: float = 4.0
    relief_cutoff_mm: float = 2.0
    noise_px: float = 1.0

    def __post_init__(self):
        for name in ("min_spread", "max_position_error", "max_model_spread", "min_blur_spread", "max_noise_gain",
                     "relief_cutoff_mm", "noise_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise InterreflectionError(f"{name} must be a number > 0, got {v!r}")


def _blur(a: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian low-pass, reflect border (OpenCV: ~10× faster than scipy.ndimage at 1000²)."""
    import cv2

    return cv2.GaussianBlur(np.ascontiguousarray(a, np.float32), (0, 0), sigmaX=sigma_px, sigmaY=sigma_px,
                            borderType=cv2.BORDER_REFLECT)


def _relief_band(g, ps, cutoff_mm, noise_px):
    """Each channel's gradients band-passed: Gaussian low-pass of σ = ``noise_px`` (pixel noise, e.g. Monte Carlo
    or shot noise, independent between channels) minus the ISO 16610-61 Gaussian of ``cutoff_mm`` (the form)."""
    sigma = _SIGMA_PER_CUTOFF * cutoff_mm / ps
    return {c: tuple(_blur(a, noise_px) - _blur(a, sigma) for a in g[c]) for c in CHANNELS}


def _dot(a, b, valid) -> float:
    return sum(float(np.sum((x * y)[valid], dtype=np.float64)) for x, y in zip(a, b))


def _position(g, order, valid) -> float:
    """Where the middle-albedo channel's gradients fall between the lowest's (0) and the highest's (1)."""
    lo, mid, hi = (g[c] for c in order)
    num = sum(float(np.sum(((m - l) * (h - l))[valid])) for l, m, h in zip(lo, mid, hi))
    den = sum(float(np.sum(((h - l) ** 2)[valid])) for l, h in zip(lo, hi))
    return num / den if den > 0 else float("nan")


def choose_method(g: dict, albedo, valid, pixel_size_mm: float, params: AutoParams) -> tuple[str, str, dict]:
    """The method (a key of the registry) or a channel name, the reason, and the evidence (JSON-safe).

    The method's parameters differing from its defaults are in ``evidence["params"]``.
    """
    from .recommend import recommended_channel

    if albedo is None or any(c not in albedo for c in CHANNELS):
        ch, why = recommended_channel(CHANNELS)
        return ch, f"no PS albedo to compare the channels: the recommended single channel ({why})", {}
    rho = channel_albedos(albedo, valid)
    order = sorted(CHANNELS, key=rho.get)                           # lowest albedo first
    low, mid, high = order
    if not rho[high] > 1.05 * rho[low]:
        ch, why = recommended_channel(CHANNELS)
        return ch, f"the channels' albedos are equal ({rho}): nothing to compare; {why}", {"albedos": rho}
    if valid.size > 600 ** 2:                                       # statistics only: every 2nd row and column
        g = {c: tuple(a[::2, ::2] for a in g[c]) for c in CHANNELS}
        valid, pixel_size_mm = valid[::2, ::2], 2 * pixel_size_mm
    band = _relief_band(g, pixel_size_mm, params.relief_cutoff_mm, params.noise_px)
    n = max(int(valid.sum()), 1)
    s = {c: float(np.sqrt(_dot(band[c], band[c], valid) / n)) for c in CHANNELS}
    # relief of the highest- against the lowest-albedo channel, both projected on the middle one: the
    # channels' independent noises do not bias the ratio as they bias the ratio of RMS slopes
    den = _dot(band[low], band[mid], valid)
    spread = abs(1 - _dot(band[high], band[mid], valid) / den) if den > 0 else 0.0
    lam = _position(band, order, valid)
    pred = {"albedo": (rho[mid] - rho[low]) / (rho[high] - rho[low]),
            "inverse_albedo": (1 / rho[mid] - 1 / rho[low]) / (1 / rho[high] - 1 / rho[low])}
    model = min(pred, key=lambda k: abs(lam - pred[k])) if np.isfinite(lam) else None
    evidence = {"albedos": rho, "relief_slope_rms": s, "spread": float(spread), "position": float(lam),
                "position_predicted": pred, "model": model, "params": {},
                "thresholds": {k: getattr(params, k) for k in params.__dataclass_fields__}}
    single = (low, f"the channel of lowest albedo ({low}, ρ {rho[low]:.3f}) is the least biased")
    if spread < params.min_spread:
        return single[0], (f"relief slopes of {low} and {high} within {spread:.1%} (< {params.min_spread:.0%}): no "
                           f"measurable bias; {single[1]}"), evidence
    w = extrapolation_weights([rho[c] for c in CHANNELS])
    evidence["noise_gain"] = float(np.linalg.norm(w))
    if evidence["noise_gain"] > params.max_noise_gain:
        return single[0], (f"channel albedos too close (noise gain {evidence['noise_gain']:.1f} > "
                           f"{params.max_noise_gain}); {single[1]}"), evidence
    where = f"{mid} lies at {lam:.3f} between {low} and {high}"
    if spread >= params.min_blur_spread:
        return BLUR_METHOD, (f"{high}'s relief {spread:.0%} away from {low}'s (≥ {params.min_blur_spread:.0%}; "
                             "interreflection and a white specular term give a few %): a blur growing with albedo "
                             f"(subsurface scattering); {BLUR_REASON}"), evidence
    if spread > params.max_model_spread:
        return single[0], (f"{high}'s relief {spread:.0%} away from {low}'s: more than interreflection or a white "
                           f"specular term give (≤ {params.max_model_spread:.0%}), less than a subsurface blur "
                           f"(≥ {params.min_blur_spread:.0%}); no model is trusted; {single[1]}"), evidence
    if model is not None and abs(lam - pred[model]) <= params.max_position_error:
        where += f" (predicted {pred[model]:.3f})"
        if model == "inverse_albedo":
            evidence["params"] = {"basis": "inverse_albedo"}
            return "albedo_extrapolation", (f"{where}: a white (specular) term added to every channel; the scaled "
                                            "normals extrapolated to infinite albedo, where it vanishes"), evidence
        return "albedo_extrapolation", (f"{where}: a bias linear in albedo ({high} flatter than {low} by "
                                        f"{spread:.1%}): interreflection; extrapolated to zero albedo"), evidence
    return single[0], (f"{where}, neither where a bias linear in albedo ({pred['albedo']:.3f}) nor where a "
                       f"white specular term ({pred['inverse_albedo']:.3f}) puts it: no model fits; "
                       f"{single[1]}"), evidence


def auto_correction(g: dict, *, valid, pixel_size_mm, integrator, labels, params: AutoParams, z_red, albedo=None,
                    **_) -> tuple:
    """Run the method :func:`choose_method` picks (or return the chosen single channel)."""
    from .correction import CORRECTION_METHODS, method_params
    from ..reconstruction.integration import integrate

    chosen, reason, evidence = choose_method(g, albedo, valid, pixel_size_mm, params)
    if chosen in CHANNELS:
        p, q = g[chosen]
        z = z_red if chosen == "red" else integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
        diag = {"reference_channel": chosen}
        acted = np.zeros_like(valid)
    else:
        z, p, q, acted, diag = CORRECTION_METHODS[chosen](g, valid=valid, pixel_size_mm=pixel_size_mm,
                                                          integrator=integrator, labels=labels,
                                                          params=method_params(chosen, evidence.get("params") or None),
                                                          z_red=z_red, albedo=albedo)
    diag = dict(diag, auto={"chosen": chosen, "reason": reason, "evidence": evidence})
    return z, p.astype(np.float32), q.astype(np.float32), acted, diag
