"""Subsurface correction: deconvolve the least-blurred channel by a transfer estimated from the three (Qt-free).

Light that enters skin leaves it spread by the channel's diffusion profile R_c(r) (dipole model, Jensen et
al. 2001), so each channel's image under light k is ``R_c ∗ (ρ_c n·L_k)`` and least-squares photometric stereo
recovers the normal field blurred by R_c (Moore & Peers 2013 analyse this for photometric normals). For small
slopes the height is blurred by the same kernel: in the spatial-frequency domain ``Z_c(k) = T_c(k)·Z(k)``,
``T_c`` the (radial, real, ≤ 1) transfer of R_c. The diffusion length ``1/σ_tr = 1/√(3σ_a(σ_a + σ_s'))``
grows as absorption falls, i.e. with the channel's diffuse albedo, and vanishes as the albedo → 0; the blur
does too. The method takes ``log T_c(b) = α(b) − ρ_c·φ(b)`` per radial frequency band b (ρ_c the channel's
median PS albedo): the ratio ``T_c/T_ref`` of each channel to the reference (lowest albedo) from their
cross-spectrum gives ``φ_c(b)``; the smallest of them (what every channel pair agrees on) is extrapolated to
ρ = 0, i.e. the reference is multiplied by ``exp(ρ_ref·φ(b))`` (≥ 1, ≤ ``max_gain``) in the DCT domain (the
height's even extension, as the DCT integrator's Neumann boundary). No diffusion profile is
assumed, and no channel is assumed right.

Assumptions and where it fails
------------------------------
* One material: the three channels share the geometry and differ by a radial blur; ``log T_c`` is roughly
  linear in the channel's albedo at each frequency (first order in the absorption; checked on the bench).
* The blur is isotropic and the same everywhere (a homogeneous slab); interreflection is not a convolution
  (it acts in concavities only) and is only partly removed.
* A white specular layer adds detail equally to every channel and so is left alone, but it lowers the
  channels' contrast differences the fit sees.
* Where the reference channel has little signal left (its spectrum near the noise floor) the gain amplifies
  noise: ``max_gain`` caps it, and bands whose fitted gain is < 1 are left unchanged.

Public objects
--------------
DiffusionDeconvolutionParams   bands, cap on the gain, reference channel
band_transfer                  per band: frequency, the channels' amplitudes, the fitted gain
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

from ..reconstruction.integration import integrate
from .albedo_extrapolation import CHANNELS, acted_mask, channel_albedos
from .errors import InterreflectionError

__all__ = ["DiffusionDeconvolutionParams", "band_transfer", "diffusion_deconvolution"]


@dataclass(frozen=True)
class DiffusionDeconvolutionParams:
    """Per-band zero-albedo extrapolation of the height spectrum.

    Parameters
    ----------
    n_bands : int
        Log-spaced radial frequency bands between the patch's lowest frequency and Nyquist.
    max_gain : float
        Cap on the gain applied to the reference channel (≥ 1).
    min_wavelength_mm : float
        Frequencies of shorter wavelength (mm) are left unchanged (gain 1): below the finest relief the
        bench resolves, the spectra are noise.
    min_coherence : float
        Bands where the squared coherence of a channel with the reference is below it are left unchanged
        (noise dominates there and the ratio of the channels says nothing about the blur).
    reference : str or None
        The channel deconvolved; None: the channel of lowest albedo.
    """

    n_bands: int = 24
    max_gain: float = 4.0
    min_wavelength_mm: float = 0.1
    min_coherence: float = 0.5
    reference: str | None = None

    def __post_init__(self):
        if int(self.n_bands) < 4:
            raise InterreflectionError(f"n_bands must be >= 4, got {self.n_bands!r}")
        if not self.max_gain >= 1:
            raise InterreflectionError(f"max_gain must be >= 1, got {self.max_gain!r}")
        if not 0 <= self.min_coherence <= 1:
            raise InterreflectionError(f"min_coherence must be in [0, 1], got {self.min_coherence!r}")
        if not self.min_wavelength_mm >= 0:
            raise InterreflectionError(f"min_wavelength_mm must be >= 0, got {self.min_wavelength_mm!r}")
        if self.reference is not None and self.reference not in CHANNELS:
            raise InterreflectionError(f"reference must be one of {', '.join(CHANNELS)} or None, got "
                                       f"{self.reference!r}")


def _radial_frequency(shape, pixel_size_mm):
    """Angular frequency (rad/mm) of each DCT-II coefficient of an (H, W) array."""
    H, W = shape
    ky = np.pi * np.arange(H) / (H * pixel_size_mm)
    kx = np.pi * np.arange(W) / (W * pixel_size_mm)
    return np.hypot(ky[:, None], kx[None, :])


def band_transfer(spectra: dict, albedos: dict, k: np.ndarray, params: DiffusionDeconvolutionParams,
                  ref: str) -> dict:
    """Per band: centre frequency, amplitudes per channel, the fitted slope φ and the gain of ``ref``.

    ``spectra``: DCT-II coefficients of each channel's height; ``k``: their frequencies (rad/mm).
    """
    kmin = k[k > 0].min()
    kmax = k.max() if params.min_wavelength_mm == 0 else min(k.max(), 2 * np.pi / params.min_wavelength_mm)
    edges = np.geomspace(kmin, kmax, int(params.n_bands) + 1)
    idx = np.digitize(k, edges) - 1                       # band of each coefficient (−1 / n_bands: outside)
    inside = (idx >= 0) & (idx < len(edges) - 1)
    counts = np.bincount(idx[inside], minlength=len(edges) - 1)
    amp = {c: np.sqrt(np.bincount(idx[inside], weights=spectra[c][inside] ** 2, minlength=len(edges) - 1)
                      / np.maximum(counts, 1)) for c in CHANNELS}
    # per band and channel c ≠ ref: T_c/T_ref from the cross-spectrum (Σ Z_c Z_ref / Σ Z_ref²: the channels'
    # noises are independent, so unlike the amplitude ratio it is not biased up by noise), then the slope
    # φ_c = −log(T_c/T_ref)/(ρ_c − ρ_ref) of log T against albedo. The extrapolation uses the smallest φ_c: only
    # as much blur as every channel pair agrees on (a channel not blurred in proportion to its albedo, e.g. two
    # channels equally sharp, gives φ ≈ 0 and leaves ref unchanged).
    zz = np.bincount(idx[inside], weights=spectra[ref][inside] ** 2, minlength=len(edges) - 1)
    phis = []
    for c in CHANNELS:
        if c == ref or albedos[c] <= albedos[ref]:
            continue
        cross = np.bincount(idx[inside], weights=(spectra[c] * spectra[ref])[inside], minlength=len(edges) - 1)
        ratio = np.where(zz > 0, cross / np.where(zz > 0, zz, 1), 1.0)
        phi_c = -np.log(np.clip(ratio, 1e-3, None)) / (albedos[c] - albedos[ref])
        # coherence² of the two channels in the band: where noise dominates it falls and the ratio is diluted
        coherence = cross ** 2 / np.maximum(zz * amp[c] ** 2 * np.maximum(counts, 1), 1e-300)
        phis.append(np.where(coherence >= params.min_coherence, phi_c, 0.0))
    if not phis:
        raise InterreflectionError(f"no channel has a higher albedo than the reference {ref}: {albedos}")
    phi = np.min(phis, axis=0)
    gain = np.clip(np.exp(albedos[ref] * phi), 1.0, params.max_gain)
    gain[counts == 0] = 1.0
    return {"k_rad_per_mm": np.sqrt(edges[:-1] * edges[1:]), "amplitude": amp, "phi": phi, "gain": gain,
            "edges": edges}


def diffusion_deconvolution(g: dict, *, valid, pixel_size_mm, integrator, params: DiffusionDeconvolutionParams,
                            albedo=None, z_red=None, **_) -> tuple:
    """Corrected height, gradients, acted mask and diagnostics (the dispatcher's method signature)."""
    if albedo is None or any(c not in albedo for c in CHANNELS):
        raise InterreflectionError("diffusion_deconvolution needs the PS albedo of red, green and blue "
                                   "(albedo= per channel (H, W) maps)")
    rho = channel_albedos(albedo, valid)
    if len({round(v, 6) for v in rho.values()}) < 2:
        raise InterreflectionError(f"the channel albedos {rho} are equal: nothing to extrapolate from")
    ref = params.reference or min(CHANNELS, key=rho.get)
    heights = {c: z_red if c == "red" and z_red is not None else
               integrate(*g[c], method=integrator, mask=valid, pixel_size_mm=pixel_size_mm) for c in CHANNELS}
    spectra = {}
    for c, z in heights.items():
        z = np.where(valid, z, np.nanmean(z[valid]))
        spectra[c] = scipy.fft.dctn(z - z.mean(), type=2, norm="ortho", workers=-1)
    k = _radial_frequency(valid.shape, pixel_size_mm)
    bands = band_transfer(spectra, rho, k, params, ref)
    # the gain as a function of k: piecewise linear in log k between band centres, 1 outside the bands
    logk = np.log(np.maximum(k, bands["edges"][0]))
    gain_k = np.interp(logk, np.log(bands["k_rad_per_mm"]), bands["gain"], left=1.0, right=1.0)
    gain_k[k > bands["edges"][-1]] = 1.0
    z = scipy.fft.idctn(spectra[ref] * gain_k, type=2, norm="ortho", workers=-1).astype(np.float32)
    d_row, d_col = np.gradient(z.astype(np.float64), pixel_size_mm)
    p, q = d_col.astype(np.float32), (-d_row).astype(np.float32)
    move = np.abs(z - (heights[ref] - np.nanmean(heights[ref][valid])))
    acted = acted_mask(move, valid)
    return z, p, q, acted, {"albedos": rho, "reference_channel": ref,
                            "band_k_rad_per_mm": bands["k_rad_per_mm"].round(4).tolist(),
                            "band_gain": bands["gain"].round(4).tolist(),
                            "max_band_gain": float(bands["gain"].max())}
