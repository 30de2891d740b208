"""Interreflection / specular correction by extrapolating the channels' scaled normals in albedo (Qt-free).

One bounce of Lambertian interreflection adds to the irradiance of a facet the light its neighbours reflect,
which is proportional to their albedo ρ. Without attached shadows in the neighbourhood the bounce irradiance
under a distant light L is linear in L, ``ρ·L·m(x)`` with ``m(x) = ∫ K(x, y) n(y) dy`` (Koenderink & van Doorn
1983; Nayar, Ikeuchi & Kanade 1991), so least-squares photometric stereo recovers, in every channel c,

    b_c(x) = a_c(x)·N_c(x) = ρ_c·(n(x) + ρ_c·m(x))        (a_c the PS albedo, N_c the PS unit normal)

i.e. ``v_c = b_c / ρ_c = n + ρ_c m``: **linear in the channel's albedo**, with the true normal as the intercept.
With three channels of different albedo the intercept is the least-squares line through ``(ρ_c, v_c)`` at
ρ = 0, a fixed linear combination ``v_0 = Σ_c w_c v_c`` with ``Σ w_c = 1``, ``Σ w_c ρ_c = 0`` (the regression
intercept's weights). ρ_c only needs to be known up to a common factor (both conditions are scale-free), so the
channel's median PS albedo over the patch serves (light intensity, camera gain and π cancel when the channels
are white-balanced). No channel is assumed right; the bias is estimated from the three.

Assumptions and where it fails
------------------------------
* The channels see the same geometry and differ only in albedo (one material, three wavelengths), and are
  white-balanced (equal light power per channel; the calibration's exposure balance, thesis §4.5.2).
* The bias grows linearly with albedo (one bounce dominates: exact for one bounce, first order for more; the
  second bounce adds ``ρ_c² F²`` along n, which changes the length of v_c, not its direction, to first order).
* The light reflected is albedo-proportional: a white (channel-independent) specular lobe is not; divided by
  ρ_c it grows as ρ → 0 and the extrapolation amplifies it — on glossy surfaces this method is worse than the
  best channel (``docs/interreflection-evidence.md``).
* Noise is amplified by ``‖w‖`` (≈ 2.1 for albedos 0.6/0.4/0.3 against 1 for one channel); ``smoothing_mm``
  smooths the correction ``v_0 − v_ref`` (not the reference channel) to trade resolution of the correction for
  noise.
* Subsurface blur also grows with albedo (longer diffusion length), but not linearly: the extrapolation
  removes part of it only.

**Glossy surfaces** (``basis="inverse_albedo"``). A white (channel-independent) specular lobe adds the same
``s(x)`` to every channel's scaled normal ``b_c``, so ``v_c = b_c/ρ_c = n + s/ρ_c``: linear in **1/ρ_c**, and
the diffuse normal is the intercept at 1/ρ = 0 (infinite albedo, where the specular part vanishes relative
to the diffuse). The same weights, on ``1/ρ_c``; the reference is then the channel of highest albedo. Which
of the two models holds is told by where green falls between blue and red (``auto``'s position test): at
``(ρ_g − ρ_b)/(ρ_r − ρ_b)`` for a bias linear in ρ, at ``(1/ρ_g − 1/ρ_b)/(1/ρ_r − 1/ρ_b)`` for a white
specular term. It fails where both act strongly (a three-term fit ``n + s/ρ + ρm`` is exact but amplifies
noise ~25×) and where the specular lobe carries the shape and the diffuse light does not (a translucent
slab: there the intercept is the blurred diffuse normal).

Public objects
--------------
AlbedoExtrapolationParams   parameters: smoothing of the correction, reference channel, polynomial order
extrapolation_weights       ``w_c`` of the intercept for given channel albedos
channel_albedos             robust per-channel albedo of a patch (median PS albedo on the valid pixels)
albedo_extrapolation        the method (the dispatcher's signature; needs the PS albedo maps)
acted_mask                  where a method acted (change > 3× its median), shared by the methods

References
----------
.. [KvD83] J. J. Koenderink, A. J. van Doorn, "Geometrical modes as a general method to treat diffuse
   interreflections in radiometry", JOSA 73(6), 843–850 (1983).
.. [Nay91] S. K. Nayar, K. Ikeuchi, T. Kanade, "Shape from interreflections", IJCV 6(3), 173–195 (1991).
.. [For89] D. Forsyth, A. Zisserman, "Mutual illumination", CVPR 1989 (interreflection grows with albedo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..reconstruction.integration import integrate
from .errors import InterreflectionError

__all__ = ["AlbedoExtrapolationParams", "acted_mask", "albedo_extrapolation", "channel_albedos",
           "extrapolation_weights"]

CHANNELS = ("red", "green", "blue")
#: What the scaled normals are extrapolated in (:attr:`AlbedoExtrapolationParams.basis`).
BASES = ("albedo", "inverse_albedo")


@dataclass(frozen=True)
class AlbedoExtrapolationParams:
    """Zero-albedo extrapolation of the scaled normals.

    Parameters
    ----------
    smoothing_mm : float
        σ (mm) of a Gaussian applied to the correction ``v_0 − v_ref`` before it is added to the reference
        channel's scaled normal (0: none). Lowers the noise the extrapolation amplifies, at the cost of
        resolution of the correction.
    reference : str or None
        The channel the correction is added to (and used where the extrapolated normal is not valid); None:
        the channel of lowest albedo (least biased).
    order : {1, 2}
        Polynomial in ρ fitted through the three channels (2 interpolates them exactly: no noise averaging,
        removes a second-order term too).
    basis : {"albedo", "inverse_albedo"}
        Extrapolate in ρ to 0 (interreflection; reference: lowest albedo) or in 1/ρ to 0 (a white specular
        term; reference: highest albedo).
    """

    smoothing_mm: float = 0.0
    reference: str | None = None
    order: int = 1
    basis: str = "albedo"

    def __post_init__(self):
        if not (isinstance(self.smoothing_mm, (int, float)) and self.smoothing_mm >= 0):
            raise InterreflectionError(f"smoothing_mm must be a number >= 0, got {self.smoothing_mm!r}")
        if self.reference is not None and self.reference not in CHANNELS:
            raise InterreflectionError(f"reference must be one of {', '.join(CHANNELS)} or None, got "
                                       f"{self.reference!r}")
        if self.order not in (1, 2):
            raise InterreflectionError(f"order must be 1 or 2, got {self.order!r}")
        if self.basis not in BASES:
            raise InterreflectionError(f"basis must be one of {', '.join(BASES)}, got {self.basis!r}")


def extrapolation_weights(albedos, order: int = 1) -> np.ndarray:
    """Weights ``w`` of the zero-albedo intercept of a polynomial fit through ``(ρ_c, v_c)``.

    Parameters
    ----------
    albedos : sequence of float
        One albedo per channel (any common scale).
    order : int
        Degree of the polynomial (< number of channels).

    Returns
    -------
    (C,) float64 ndarray
        ``Σ w = 1`` and ``Σ w ρᵏ = 0`` for ``k = 1 … order``; ``‖w‖`` is the noise amplification.
    """
    r = np.asarray(albedos, np.float64)
    if r.ndim != 1 or r.size <= order or not np.all(np.isfinite(r) & (r > 0)):
        raise InterreflectionError(f"need more than {order} positive channel albedos, got {r.tolist()}")
    scale = r.max()
    A = np.vander(r / scale, order + 1, increasing=True)
    if np.linalg.matrix_rank(A) < order + 1:
        raise InterreflectionError(f"the channel albedos {np.round(r, 4).tolist()} are equal: nothing to "
                                   "extrapolate from")
    return np.linalg.pinv(A)[0]


def channel_albedos(albedo: dict, valid: np.ndarray, channels=CHANNELS) -> dict:
    """Median PS albedo of each channel over the valid pixels (every 4th row/column above 10⁴ samples)."""
    out = {}
    sub = valid[::4, ::4] if valid[::4, ::4].sum() >= 10_000 else None
    for c in channels:
        a = np.asarray(albedo[c])
        vals = a[::4, ::4][sub] if sub is not None else a[valid]
        vals = vals[np.isfinite(vals)]
        out[c] = float(np.median(vals)) if vals.size else float("nan")
    return out


def acted_mask(move: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Where a method acted: valid pixels whose change ``move`` exceeds 3× its median (and 10⁻⁶).

    The median is taken on every 4th row and column when that leaves ≥ 10⁴ samples (within ~1 % of the full
    one, at a fraction of the cost of a megapixel partition)."""
    sub = move[::4, ::4][valid[::4, ::4]]
    med = float(np.median(sub if sub.size >= 10_000 else move[valid]))
    return valid & (move > 3 * med) & (move > 1e-6)


def _z_scale(p, q, a, rho):
    """``(a/ρ)·N_z`` of one channel: its scaled normal is ``(−p, −q, 1)`` times this (float32)."""
    return (np.asarray(a, np.float32) / np.float32(rho)) / np.sqrt(p * p + q * q + 1)


def albedo_extrapolation(g: dict, *, valid, pixel_size_mm, integrator, params: AlbedoExtrapolationParams,
                         albedo=None, **_) -> tuple:
    """Corrected height, gradients, acted mask and diagnostics (the dispatcher's method signature)."""
    if albedo is None or any(c not in albedo for c in CHANNELS):
        raise InterreflectionError("albedo_extrapolation needs the PS albedo of red, green and blue (albedo= "
                                   "per channel (H, W) maps; a reconstruction folder has them in "
                                   "<channel>/albedo.tif)")
    rho = channel_albedos(albedo, valid)
    x = [rho[c] if params.basis == "albedo" else 1 / rho[c] for c in CHANNELS]
    w = extrapolation_weights(x, params.order)
    ref = params.reference or (min if params.basis == "albedo" else max)(CHANNELS, key=rho.get)
    # v_c = u_c·(−p_c, −q_c, 1) with u_c = (a_c/ρ_c)·N_z,c; v_0 = Σ w_c v_c as its three components
    u = {c: _z_scale(*g[c], albedo[c], rho[c]) for c in CHANNELS}
    wu = {c: np.float32(wi) * u[c] for wi, c in zip(w, CHANNELS)}
    v0 = [-sum(wu[c] * g[c][0] for c in CHANNELS), -sum(wu[c] * g[c][1] for c in CHANNELS), sum(wu.values())]
    if params.smoothing_mm > 0:          # smooth the correction v_0 − v_ref only
        vr = [-u[ref] * g[ref][0], -u[ref] * g[ref][1], u[ref]]
        sigma = params.smoothing_mm / pixel_size_mm
        v0 = [r + ndimage.gaussian_filter(a - r, sigma, mode="nearest") for a, r in zip(v0, vr)]
    norm = np.sqrt(v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2])
    # a normal facing away from the camera or a vanishing vector: the model does not hold there (a white
    # highlight, a shadow); keep the reference channel's gradients
    ok = valid & np.isfinite(norm) & (v0[2] > 0.1 * norm)
    vz = np.where(ok, v0[2], 1)
    p = np.where(ok, -v0[0] / vz, g[ref][0]).astype(np.float32)
    q = np.where(ok, -v0[1] / vz, g[ref][1]).astype(np.float32)
    z = integrate(p, q, method=integrator, mask=valid, pixel_size_mm=pixel_size_mm)
    acted = acted_mask(np.hypot(p - g[ref][0], q - g[ref][1]), valid)
    return z, p, q, acted, {"albedos": rho, "weights": dict(zip(CHANNELS, map(float, w))),
                            "noise_amplification": float(np.linalg.norm(w)), "reference_channel": ref,
                            "rejected_fraction": float(1 - ok.sum() / max(valid.sum(), 1))}
