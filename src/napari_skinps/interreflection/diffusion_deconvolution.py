"""Subsurface correction: the three channels deconvolved jointly by a blur family tied to their albedos (Qt-free).

Light that enters skin leaves it spread by the channel's diffusion profile R_c(r) (dipole model, Jensen et
al. 2001), so each channel's image under light k is ``R_c ∗ (ρ_c n·L_k)`` and least-squares photometric stereo
recovers the normal field blurred by R_c (Moore & Peers 2013 analyse this for photometric normals). For small
slopes the height is blurred by the same kernel: in the spatial-frequency domain ``Z_c(k) = M_c(k)·Z(k)``.
The method assumes one radial family for the three channels,

    M_c(k) = 1 / (1 + k ℓ_c),        ℓ_c = ℓ₀ · (ρ_c / ρ_max)^β,

``ρ_c`` the channel's median PS albedo (ℓ₀ is the highest-albedo channel's length; only albedo ratios
enter), ``k`` the angular frequency (rad/mm). The ``1/k`` tail is the one the bench's subsurface-only renders
show (fitted to their truth, blue's ℓ is 0.75–0.93 mm where its diffusion length ``1/σ_tr`` is 0.68 (Skin1)
and 1.09 mm (Skin2)); the dipole's own transfer ``∝ e^{−z_r √(σ_tr² + k²)}`` (its Hankel transform)
falls far faster than the renders and would over-deconvolve. The blur length grows with albedo and vanishes
as it → 0, as the diffusion length does (Jensen et al. 2001). A white, unblurred specular layer adds the same
detail to every channel, a larger share of the darker channels' signal, so their *effective* blur falls with
albedo faster than the diffusion length: the exponent β (2.5) was chosen on the bench's train scenes (seed 1,
slant 40°; ``scripts/evaluate_interreflection.py`` prints the grid). Only ℓ₀ is fitted per acquisition: per
log-spaced radial band b the channels' cross-spectral matrix ``S_b`` (DCT of each channel's height; the
even extension, as the DCT integrator's Neumann boundary) gives the least-squares residual of one common
spectrum seen through ``M_b``, ``tr S_b − M_bᵀ S_b M_b / |M_b|²`` (only the channels' *ratios* enter: the
truth's spectrum is profiled out); the relative residuals are summed over the bands and minimised over
``log ℓ₀``. The estimate is the least-squares combination ``Ẑ = Σ_c M_c Z_c / Σ_c M_c²`` (every channel
weighted by how much of the relief it kept), its gain ``1/√(mean_c M_c²)`` capped at ``max_gain``.

Assumptions and where it fails
------------------------------
* One material: the three channels share the geometry and differ by a radial blur of the family above,
  ordered by albedo (a channel sharper than a darker one breaks it). The fit sees only ratios: a blur
  common to all three channels is not seen.
* The blur is isotropic and the same everywhere (a homogeneous slab); interreflection is not a convolution
  (it acts in concavities only) and is only partly removed.
* Relief finer than ~2 pixels (the bench's cheek texture under 0.16 mm pixels) is not a blur of the truth
  but its alias: there the combination mostly averages the channels' noise (0.90–0.96× the best channel).
* β is a property of the material and of the gloss; it was chosen on Mitsuba renders of Jensen's Skin1 /
  Skin2 under a GGX α 0.3 layer, not on real skin.

Public objects
--------------
DiffusionDeconvolutionParams   bands, cap on the gain, shortest wavelength, albedo exponent β
fit_blur                       per band: frequency, the channels' fitted transfers; ℓ₀, ℓ_c, the fit's residual
diffusion_deconvolution        the method (the dispatcher's signature; needs the PS albedo maps)

References
----------
.. [Jen01] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A practical model for subsurface light
   transport", SIGGRAPH 2001 (dipole; skin σ_s', σ_a per channel).
.. [MP13] K. D. Moore, P. Peers, "An empirical study on the effects of translucency on photometric stereo",
   The Visual Computer 29, 817–824 (2013).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.optimize import minimize_scalar

from ..reconstruction.integration import integrate
from .albedo_extrapolation import CHANNELS, acted_mask, channel_albedos
from .errors import InterreflectionError

__all__ = ["DiffusionDeconvolutionParams", "diffusion_deconvolution", "fit_blur"]

#: Smallest ℓ₀ searched (mm), far below a pixel (the largest: ``fit_blur``).
_L0_MIN_MM = 1e-3


@dataclass(frozen=True)
class DiffusionDeconvolutionParams:
    """The blur family ``M_c(k) = 1/(1 + k ℓ₀ (ρ_c/ρ_max)^β)`` fitted to the channels and inverted jointly.

    Parameters
    ----------
    n_bands : int
        Log-spaced radial frequency bands between the patch's lowest frequency and Nyquist in which the
        channels' cross-spectra are summed for the fit.
    max_gain : float
        Cap on the gain ``1/√(mean_c M_c²)`` applied to the combined spectrum (≥ 1).
    min_wavelength_mm : float
        Frequencies of shorter wavelength (mm) are neither fitted nor changed (the lowest-albedo channel's
        spectrum is kept there); 0: up to Nyquist.
    albedo_power : float
        β, the exponent tying the channels' blur lengths to their albedos (chosen on the bench's train scenes).
    """

    n_bands: int = 24
    max_gain: float = 4.0
    min_wavelength_mm: float = 0.1
    albedo_power: float = 2.5

    def __post_init__(self):
        if int(self.n_bands) < 4:
            raise InterreflectionError(f"n_bands must be >= 4, got {self.n_bands!r}")
        if not self.max_gain >= 1:
            raise InterreflectionError(f"max_gain must be >= 1, got {self.max_gain!r}")
        if not self.min_wavelength_mm >= 0:
            raise InterreflectionError(f"min_wavelength_mm must be >= 0, got {self.min_wavelength_mm!r}")
        if not (np.isfinite(self.albedo_power) and self.albedo_power > 0):
            raise InterreflectionError(f"albedo_power must be a number > 0, got {self.albedo_power!r}")


def _radial_frequency(shape, pixel_size_mm):
    """Angular frequency (rad/mm) of each DCT-II coefficient of an (H, W) array."""
    H, W = shape
    ky = np.pi * np.arange(H) / (H * pixel_size_mm)
    kx = np.pi * np.arange(W) / (W * pixel_size_mm)
    return np.hypot(ky[:, None], kx[None, :])


def _transfer(k, lengths):
    """``M_c(k) = 1/(1 + k ℓ_c)`` for each blur length: shape ``k.shape + (n,)``."""
    return 1.0 / (1.0 + np.asarray(k)[..., None] * np.asarray(lengths, np.float64))


def _kmax(k, params):
    return k.max() if params.min_wavelength_mm == 0 else min(k.max(), 2 * np.pi / params.min_wavelength_mm)


def fit_blur(spectra: dict, albedos: dict, k: np.ndarray, params: DiffusionDeconvolutionParams) -> dict:
    """Fit ℓ₀ of ``M_c = 1/(1 + k ℓ₀ (ρ_c/ρ_max)^β)`` to the channels' spectra (ℓ₀: the most blurred ℓ_c).

    ``spectra``: DCT-II coefficients of each channel's height; ``k``: their frequencies (rad/mm). Returns the
    band centres ``k_rad_per_mm``, ``l0_mm``, ``length_mm`` (ℓ_c per channel), ``transfer`` (M_c at the band
    centres per channel), ``residual`` (the fit's relative residual summed over the bands, over the same for
    unblurred channels: < 1 where the blur explains the channels' differences better than none) and ``edges``.
    """
    edges = np.geomspace(k[k > 0].min(), _kmax(k, params), int(params.n_bands) + 1)
    nb = len(edges) - 1
    idx = np.digitize(k, edges).ravel() - 1               # band of each coefficient; outside → bin nb, dropped
    idx[(idx < 0) | (idx >= nb)] = nb
    # cross-spectral matrix per band: the channels' noises are independent, the relief is common
    S = np.empty((nb, 3, 3))
    for i, a in enumerate(CHANNELS):
        for j, b in enumerate(CHANNELS[i:], i):
            S[:, i, j] = S[:, j, i] = np.bincount(idx, weights=(spectra[a] * spectra[b]).ravel(),
                                                  minlength=nb + 1)[:nb]
    power = np.trace(S, axis1=1, axis2=2)
    ok = power > 0
    kc = np.sqrt(edges[:-1] * edges[1:])
    rho = np.array([albedos[c] for c in CHANNELS])
    rel = (rho / rho.max()) ** params.albedo_power       # ℓ₀ = the most blurred channel's ℓ (albedo scale-free)

    def cost(log_l0):
        M = _transfer(kc, np.exp(log_l0) * rel)
        seen = np.einsum("bi,bij,bj->b", M, S, M) / np.sum(M * M, axis=1)
        return float(np.sum((power - seen)[ok] / power[ok]))

    # where every channel is in the 1/(kℓ) tail over all bands the ratios are constant (a mere scale between
    # channels fits as ℓ → ∞, and the cap would amplify the whole relief): the most blurred channel's ℓ is kept
    # ≤ 1/k_min (its transfer turns over within the patch's bands)
    lo, hi = np.log(_L0_MIN_MM), np.log(1.0 / edges[0])
    grid = np.linspace(min(lo, hi - 1.0), hi, 49)        # the cost can have several minima: grid, then refine
    i = int(np.argmin([cost(x) for x in grid]))
    res = minimize_scalar(cost, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]), method="bounded")
    none = cost(-np.inf)                                  # unblurred channels: M = 1
    l0, best = (float(np.exp(res.x)), float(res.fun)) if res.fun < none else (0.0, none)
    M = _transfer(kc, l0 * rel)
    return {"k_rad_per_mm": kc, "edges": edges, "l0_mm": l0,
            "length_mm": {c: float(l0 * r) for c, r in zip(CHANNELS, rel)},
            "transfer": {c: M[:, i] for i, c in enumerate(CHANNELS)},
            "residual": best / none if none > 0 else 1.0}


def diffusion_deconvolution(g: dict, *, valid, pixel_size_mm, integrator, params: DiffusionDeconvolutionParams,
                            albedo=None, z_red=None, **_) -> tuple:
    """Corrected height, gradients, acted mask and diagnostics (the dispatcher's method signature)."""
    if albedo is None or any(c not in albedo for c in CHANNELS):
        raise InterreflectionError("diffusion_deconvolution needs the PS albedo of red, green and blue "
                                   "(albedo= per channel (H, W) maps)")
    rho = channel_albedos(albedo, valid)
    if not all(np.isfinite(v) and v > 0 for v in rho.values()) or len({round(v, 6) for v in rho.values()}) < 2:
        raise InterreflectionError(f"the channel albedos {rho} are equal or not positive: the blur lengths "
                                   "cannot be told apart")
    ref = min(CHANNELS, key=rho.get)
    heights = {c: z_red if c == "red" and z_red is not None else
               integrate(*g[c], method=integrator, mask=valid, pixel_size_mm=pixel_size_mm) for c in CHANNELS}
    spectra = {}
    for c, z in heights.items():
        z = np.where(valid, z, np.nanmean(z[valid]))
        spectra[c] = scipy.fft.dctn(z - z.mean(), type=2, norm="ortho", workers=-1)
    k = _radial_frequency(valid.shape, pixel_size_mm)
    fit = fit_blur(spectra, rho, k, params)
    M = _transfer(k, [fit["length_mm"][c] for c in CHANNELS])          # (H, W, 3)
    m2 = np.sum(M * M, axis=-1)
    gain = 1.0 / np.sqrt(m2 / 3)
    Z = sum(M[..., i] * spectra[c] for i, c in enumerate(CHANNELS)) / m2 * np.minimum(1.0, params.max_gain / gain)
    beyond = k > fit["edges"][-1]
    Z[beyond] = spectra[ref][beyond]
    z = scipy.fft.idctn(Z, type=2, norm="ortho", workers=-1).astype(np.float32)
    d_row, d_col = np.gradient(z.astype(np.float64), pixel_size_mm)
    p, q = d_col.astype(np.float32), (-d_row).astype(np.float32)
    move = np.abs(z - (heights[ref] - np.nanmean(heights[ref][valid])))
    acted = acted_mask(move, valid)
    return z, p, q, acted, {"albedos": rho, "reference_channel": ref, "albedo_power": params.albedo_power,
                            "l0_mm": round(fit["l0_mm"], 5),
                            "blur_length_mm": {c: round(v, 5) for c, v in fit["length_mm"].items()},
                            "fit_residual": round(fit["residual"], 4),
                            "band_k_rad_per_mm": fit["k_rad_per_mm"].round(4).tolist(),
                            "band_transfer": {c: v.round(4).tolist() for c, v in fit["transfer"].items()},
                            "max_gain_applied": float(min(gain[~beyond].max(), params.max_gain))}
