"""Two-chromophore skin albedo (melanin, haemoglobin) for the renderer, with independent ground-truth maps.

Model: two-layer Beer–Lambert skin (the form of Tsumura et al. 2003 and of Jimenez et al. 2010), per
wavelength λ, then averaged over the die's emission ``S_c`` (:mod:`napari_skinps.pigmentation.spectra`)::

    OD(λ)  = 2 d_e [f_m µa_mel(λ) k_m,c + µa_base(λ)] + ℓ_c [f_b µa_blood(λ) k_b,c + µa_base(λ)]
    ρ_c    = R0 · Σ_λ S_c(λ) exp(−OD(λ))

``f_m`` is the epidermal melanosome volume fraction, ``f_b`` the dermal blood volume fraction, ``d_e`` the
epidermis thickness, ``ℓ_c`` the mean dermal path of channel ``c`` and ``R0`` the remittance of scattering
alone. ``k`` (default 1) scales a chromophore's absorption in one channel, to render skin whose absorption
vectors differ from the published ones (tests: the ICA must not need them). The band average makes −ln ρ
slightly non-linear in ``f`` (as in a real camera), so the analysis' linear model is an approximation here too.

Public objects
--------------
ChromophoreMaps          ground truth: melanin (f_m) and blood (f_b) volume fractions, (H, W) float32.
chromophore_maps         independent maps: smooth log-normal fields + nevus (melanin) and erythema (blood) spots.
ChromophoreOptics        the model's constants (R0, path lengths, saturation, LED widths, ``k`` factors).
pigmented_albedo         ``{red, green, blue: (H, W) albedo}`` of two maps (the renderer's ``albedo=`` input).
PigmentedSkin            a rendered acquisition with its chromophore maps and albedo.
render_pigmented_skin    :func:`~napari_skinps.synthetic.rendering.render_height_field` with that albedo.
pigmented_sample         the napari sample "pigmented skin" (:data:`PIGMENTED_SAMPLE`).

References
----------
N. Tsumura et al., "Image-based skin color and texture analysis/synthesis by extracting hemoglobin and melanin
information in the skin", ACM Trans. Graph. 22(3) (SIGGRAPH 2003) 770–779. J. Jimenez et al., "A practical
appearance model for dynamic facial color", ACM Trans. Graph. 29(6) (SIGGRAPH Asia 2010) 141. Spectra: see
:mod:`napari_skinps.pigmentation.spectra`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..acquisition import Acquisition
from .errors import SyntheticError

__all__ = ["PIGMENTED_SAMPLE", "ChromophoreMaps", "ChromophoreOptics", "PigmentedSkin", "chromophore_maps",
           "pigmented_albedo", "pigmented_sample", "render_pigmented_skin"]

_RGB = ("red", "green", "blue")
_CHUNK = 1 << 16


@dataclass(frozen=True, eq=False)
class ChromophoreMaps:
    """Ground truth of a pigmented render.

    Attributes
    ----------
    melanin : (H, W) float32 ndarray
        Epidermal melanosome volume fraction (0.01–0.06 light skin, up to ~0.4 in dark skin; Jacques 1998).
    haemoglobin : (H, W) float32 ndarray
        Dermal blood volume fraction (~0.002–0.05).
    """

    melanin: np.ndarray
    haemoglobin: np.ndarray


def _smooth_field(rng, shape, sigma_px: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    f = gaussian_filter(rng.standard_normal(shape), sigma_px, mode="wrap")
    return (f - f.mean()) / (f.std() + 1e-12)


def _spots(rng, shape, n: int, radius_px: tuple[float, float], edge_px: float) -> np.ndarray:
    """Sum of ``n`` soft-edged discs of random centre and radius, amplitude 0.5–1 each."""
    from scipy.special import expit

    rows, cols = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    out = np.zeros(shape)
    for _ in range(int(n)):  # a handful of spots, each vectorised
        r0, c0 = rng.uniform(0, shape[0]), rng.uniform(0, shape[1])
        rad = rng.uniform(*radius_px)
        d = np.hypot(rows - r0, cols - c0)
        out += rng.uniform(0.5, 1.0) * expit((rad - d) / edge_px)
    return out


def chromophore_maps(shape, *, pixel_size_mm: float, seed: int = 0, melanin_mean: float = 0.03,
                     haemoglobin_mean: float = 0.01, variation: float = 0.3, correlation_mm: float = 0.35,
                     n_nevi: int = 4, n_erythema: int = 6) -> ChromophoreMaps:
    """Independent melanin and blood maps (separate random streams of ``seed``).

    Each is ``mean · exp(variation · z − variation²/2)`` of a smooth Gaussian field ``z`` (correlation
    ``correlation_mm``) plus spots: nevi (radius 0.25–0.6 mm, up to +6× the mean melanin, sharp edge) and
    erythema patches (radius 0.3–0.9 mm, up to +3× the mean blood, soft edge). Log-normal fields and spots
    make the sources non-Gaussian, as skin pigmentation is (ICA needs that).

    Returns
    -------
    ChromophoreMaps
    """
    h, w = (int(s) for s in shape)
    ps = float(pixel_size_mm)
    if h < 2 or w < 2 or not np.isfinite(ps) or ps <= 0:
        raise SyntheticError(f"shape must be at least (2, 2) and pixel_size_mm > 0, got {shape}, {pixel_size_mm}")
    if not (0 < melanin_mean < 1 and 0 < haemoglobin_mean < 1 and variation >= 0):
        raise SyntheticError("melanin_mean and haemoglobin_mean must be volume fractions in (0, 1), variation >= 0")
    rng_m, rng_h = (np.random.default_rng(np.random.SeedSequence([int(seed), 0xC4, k])) for k in (1, 2))
    sig = correlation_mm / ps
    mel = melanin_mean * np.exp(variation * _smooth_field(rng_m, (h, w), sig) - variation ** 2 / 2)
    mel += 6.0 * melanin_mean * _spots(rng_m, (h, w), n_nevi, (0.25 / ps, 0.6 / ps), 0.03 / ps + 0.5)
    hb = haemoglobin_mean * np.exp(variation * _smooth_field(rng_h, (h, w), sig) - variation ** 2 / 2)
    hb += 3.0 * haemoglobin_mean * _spots(rng_h, (h, w), n_erythema, (0.3 / ps, 0.9 / ps), 0.15 / ps + 0.5)
    return ChromophoreMaps(np.clip(mel, 0, 0.5).astype(np.float32), np.clip(hb, 0, 0.2).astype(np.float32))


@dataclass(frozen=True)
class ChromophoreOptics:
    """Constants of :func:`pigmented_albedo`.

    Parameters
    ----------
    remittance : float
        R0, the remittance of the scattering skin without absorption (chosen so that mean light skin gives
        albedos near :data:`~napari_skinps.synthetic.rendering.DEFAULT_ALBEDO`).
    epidermis_mm : float
        d_e; default :data:`~napari_skinps.pigmentation.spectra.EPIDERMIS_MM`.
    dermal_path_mm : dict, optional
        ℓ_c per channel; default :data:`~napari_skinps.pigmentation.spectra.DERMAL_PATH_MM`.
    oxygen_saturation : float
    fwhm_nm : dict, optional
        Die widths; default :data:`~napari_skinps.pigmentation.spectra.LED_FWHM_NM`.
    melanin_scale, haemoglobin_scale : dict, optional
        ``k`` per channel (default 1): the absorption vectors of the rendered skin relative to the published ones.
    """

    remittance: float = 0.72
    epidermis_mm: float | None = None
    dermal_path_mm: dict | None = None
    oxygen_saturation: float | None = None
    fwhm_nm: dict | None = None
    melanin_scale: dict = field(default_factory=dict)
    haemoglobin_scale: dict = field(default_factory=dict)


def pigmented_albedo(maps: ChromophoreMaps, optics: ChromophoreOptics = ChromophoreOptics()) -> dict:
    """Per-channel albedo of the two-layer model (module docstring) for ``maps``.

    Returns
    -------
    dict
        ``{"red", "green", "blue": (H, W) float32}`` in (0, 1): the renderer's ``albedo=`` argument.
    """
    from ..pigmentation import spectra as sp

    m = np.asarray(maps.melanin, dtype=np.float64)
    b = np.asarray(maps.haemoglobin, dtype=np.float64)
    if m.shape != b.shape or m.ndim != 2:
        raise SyntheticError(f"melanin and haemoglobin must be (H, W) of one shape, got {m.shape}, {b.shape}")
    if np.any(m < 0) or np.any(b < 0) or not (np.isfinite(m).all() and np.isfinite(b).all()):
        raise SyntheticError("chromophore volume fractions must be finite and >= 0")
    lam = sp.WAVELENGTH_GRID_NM
    d_e = sp.EPIDERMIS_MM if optics.epidermis_mm is None else optics.epidermis_mm
    paths = {**sp.DERMAL_PATH_MM, **(optics.dermal_path_mm or {})}
    sat = sp.OXYGEN_SATURATION if optics.oxygen_saturation is None else optics.oxygen_saturation
    mua_m, mua_b, mua_0 = sp.melanin_mua_per_mm(lam), sp.blood_mua_per_mm(lam, sat), sp.baseline_mua_per_mm(lam)
    out = {}
    for ch in _RGB:
        fw = (optics.fwhm_nm or {}).get(ch)
        s = sp.led_spectrum(ch, fwhm_nm=fw)
        keep = s > 1e-6 * s.max()  # the die's band only: the sum over λ is (H·W) × (band samples)
        s, lm, lb, l0 = s[keep] / s[keep].sum(), mua_m[keep], mua_b[keep], mua_0[keep]
        od0 = (2 * d_e + paths[ch]) * l0
        am = 2 * d_e * optics.melanin_scale.get(ch, 1.0) * lm
        ab = paths[ch] * optics.haemoglobin_scale.get(ch, 1.0) * lb
        flat_m, flat_b, rho = m.ravel(), b.ravel(), np.empty(m.size, dtype=np.float32)
        for i in range(0, m.size, _CHUNK):  # (pixels × band samples) in blocks: bounded memory at 1000²
            od = flat_m[i:i + _CHUNK, None] * am + flat_b[i:i + _CHUNK, None] * ab + od0
            rho[i:i + _CHUNK] = optics.remittance * (np.exp(-od) @ s)
        out[ch] = rho.reshape(m.shape)
    return out


@dataclass(frozen=True, eq=False)
class PigmentedSkin:
    """A render with chromophore ground truth: ``acquisition`` (its own ground truth: normals, height),
    ``maps`` (:class:`ChromophoreMaps`) and the per-channel ``albedo`` rendered."""

    acquisition: Acquisition
    maps: ChromophoreMaps
    albedo: dict


def render_pigmented_skin(height_mm, *, pixel_size_mm: float, light_dirs, maps: ChromophoreMaps | None = None,
                          optics: ChromophoreOptics = ChromophoreOptics(), seed: int = 0,
                          **render_options) -> PigmentedSkin:
    """Render ``height_mm`` with the albedo of :func:`pigmented_albedo` (red, green, blue).

    Parameters
    ----------
    height_mm : (H, W) array_like
    pixel_size_mm : float
    light_dirs : (K, 3) array_like
    maps : ChromophoreMaps, optional
        Default :func:`chromophore_maps` of the height's shape and ``seed``.
    optics : ChromophoreOptics
    seed : int
        Seed of the maps (when not given) and of the camera noise.
    **render_options
        Passed to :func:`~napari_skinps.synthetic.rendering.render_height_field` (``shadows``, ``specular``,
        ``subsurface``, ``noise``, ``bit_depth``, ``metadata``, ...).

    Returns
    -------
    PigmentedSkin
    """
    from .rendering import render_height_field

    h = np.asarray(height_mm)
    maps = chromophore_maps(h.shape, pixel_size_mm=pixel_size_mm, seed=seed) if maps is None else maps
    albedo = pigmented_albedo(maps, optics)
    acq = render_height_field(h, pixel_size_mm=pixel_size_mm, light_dirs=light_dirs, albedo=albedo,
                              channels=_RGB, seed=seed, **render_options)
    return PigmentedSkin(acq, maps, albedo)


#: The napari sample "pigmented skin": a 256 × 256 px (16.6 mm) patch of the bundled sample's surface model with
#: nevi and erythema, four lights at 40° slant, red, green, blue, 8-bit (every renderer effect on).
PIGMENTED_SAMPLE = dict(shape=(256, 256), pixel_size_mm=0.065, slant_deg=40.0, azimuth0_deg=45.0, seed=7)


def pigmented_sample() -> PigmentedSkin:
    """The napari sample's render (:data:`PIGMENTED_SAMPLE`; deterministic, ~1 s)."""
    from .rendering import light_ring
    from .skin_surface import skin_height_field

    s = PIGMENTED_SAMPLE
    surface = skin_height_field(s["shape"], pixel_size_mm=s["pixel_size_mm"], seed=s["seed"])
    maps = chromophore_maps(s["shape"], pixel_size_mm=s["pixel_size_mm"], seed=s["seed"], variation=0.5, n_nevi=6)
    return render_pigmented_skin(surface.height_mm, pixel_size_mm=s["pixel_size_mm"],
                                 light_dirs=light_ring(4, s["slant_deg"], s["azimuth0_deg"]), maps=maps,
                                 seed=s["seed"], bit_depth=8,
                                 metadata={"subject_id": "SYNTH-PIG-0001", "body_site": "cheek (synthetic, pigmented)"})
