"""Deterministic synthetic renderer of skin height fields under distant lights (Qt-free, vectorised).

Camera: orthographic, looking down −z (view direction ``(0, 0, 1)``), one pixel = ``pixel_size_mm`` on the
skin. Lights: distant, directions ``(K, 3)`` toward the light. Image values are the radiance relative to a
white Lambertian surface facing the light (see :mod:`napari_skinps.reflectance.registry`), times the light intensity;
integer outputs scale that by the exposure and the bit depth.

Image formation, per light ``k`` and channel ``c`` (albedo ρ_c, diffusion length ℓ_c)::

    E0   = max(0, n·l_k) · lit_k                                   direct irradiance (cast shadows: lit_k)
    E    = E0 + ρ_c 𝒢[E0] + ρ_c² 𝒢²[E0] + …   (``bounces`` terms)   Lambertian interreflection
    D    = (1 − f_c) ρ_c E + f_c · K_c ∗ (ρ_c E)                      subsurface spread of the diffuse light
    I    = D + TS(n, l_k, v) · lit_k                                   + Torrance–Sparrow specular (all channels)

then shot + read noise and quantisation. The subsurface spread ``K_c`` is derived from published skin optics
(:class:`~napari_skinps.synthetic.light_transport.SubsurfaceParams`): mean radius the diffusion length
1/σ_tr of Jensen et al. 2001's measured Skin1 (red 3.67, green 1.37, blue 0.68 mm), one fraction ``f = 0.5``
for every channel (not per channel: the channels differ only by their published optics).
Effects can be switched off one by one; with all off, ``I = ρ_c max(0, n·l_k)`` exactly.

The light-transport terms (cast shadows ``lit_k``, the interreflection gather 𝒢, the subsurface kernel
``K_c``) and their approximations are documented in :mod:`napari_skinps.synthetic.light_transport`.

Public objects
--------------
render_height_field          images (+ ground truth) of a height field under distant lights
render_skin_sample           the synthetic skin patch of :class:`SkinSampleSettings` (the bundled sample)
SkinSampleSettings           frozen record of a synthetic acquisition like the thesis rig
skin_surface_for             the surface :func:`render_skin_sample` renders
light_ring                   (n, 3) light directions on a ring around the camera axis
normals_from_height          (H, W, 3) unit normals of a height field
NoiseParams                  frozen record: full well and read noise (electrons)
DEFAULT_ALBEDO, RENDERER     per channel skin albedo; device string of rendered acquisitions

Re-exported from :mod:`napari_skinps.synthetic.light_transport`: cast_shadows, interreflection_irradiance,
InterreflectionParams, subsurface_kernel, subsurface_scatter, SubsurfaceParams, PENETRATION_DEPTH_MM,
DIFFUSION_LENGTH_MM, SKIN_OPTICS, diffusion_length_mm, SUBSURFACE_FRACTION, SUBSURFACE_SOURCE; from
:mod:`napari_skinps.synthetic.skin_surface`: SkinSurface, SkinSurfaceParams, skin_height_field.

References
----------
.. [AP81] R. R. Anderson, J. A. Parrish, "The optics of human skin", J. Invest. Dermatol. 77, 13–19 (1981)
   (skin reflectance highest in the red, decreasing toward the blue; cf. thesis Fig. 4.2).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..acquisition import CHANNELS, Acquisition, AcquisitionMetadata, GroundTruth
from .errors import SyntheticError, SyntheticTypeError
from .light_transport import (DIFFUSION_LENGTH_MM, PENETRATION_DEPTH_MM, SKIN_OPTICS, SUBSURFACE_FRACTION,
                              SUBSURFACE_SOURCE,
                              InterreflectionParams, SubsurfaceParams, _gradients, cast_shadows, diffusion_length_mm,
                              interreflection_irradiance, subsurface_kernel, subsurface_scatter)
from ..reflectance import TorranceSparrowParams, torrance_sparrow
from .skin_surface import SkinSurface, SkinSurfaceParams, skin_height_field

__all__ = [
    "BIT_DEPTHS",
    "DEFAULT_ALBEDO",
    "DIFFUSION_LENGTH_MM",
    "PENETRATION_DEPTH_MM",
    "SKIN_OPTICS",
    "SUBSURFACE_FRACTION",
    "SUBSURFACE_SOURCE",
    "RENDERER",
    "InterreflectionParams",
    "NoiseParams",
    "SkinSampleSettings",
    "SkinSurface",
    "SkinSurfaceParams",
    "SubsurfaceParams",
    "cast_shadows",
    "diffusion_length_mm",
    "interreflection_irradiance",
    "light_ring",
    "normals_from_height",
    "render_height_field",
    "render_skin_sample",
    "skin_height_field",
    "skin_surface_for",
    "subsurface_kernel",
    "subsurface_scatter",
]

#: Integer bit depths of rendered images (``bit_depth=None``: linear float32).
BIT_DEPTHS = (8, 16)

#: Device string of rendered acquisitions.
RENDERER = f"napari-skinps renderer v{__version__}"
#: Diffuse albedo of light (Caucasian) skin at the thesis LED wavelengths (625, 523, 462 nm): of the order
#: of the reflectance spectra of [AP81]_ / thesis Fig. 4.2 (red > green > blue). Illustrative.
DEFAULT_ALBEDO = {"red": 0.55, "green": 0.38, "blue": 0.30}


# ----------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class NoiseParams:
    """Camera noise (electrons).

    Parameters
    ----------
    full_well_e : float
        Photo-electrons at full scale (saturation). Sets the shot noise: a pixel at a fraction ``s`` of full
        scale collects ``s · full_well_e`` electrons (Poisson).
    read_noise_e : float
        Gaussian read noise, electrons RMS.
    """

    full_well_e: float = 20000.0
    read_noise_e: float = 10.0

    def __post_init__(self):
        if not self.full_well_e > 0 or not self.read_noise_e >= 0:
            raise SyntheticError("full_well_e must be > 0 and read_noise_e >= 0")


# ----------------------------------------------------------------------------------- geometry
def light_ring(n: int = 4, slant_deg: float = 40.0, azimuth0_deg: float = 0.0) -> np.ndarray:
    """Unit directions of ``n`` lights on a ring around the camera axis.

    Parameters
    ----------
    n : int
        Number of lights, evenly spaced in azimuth.
    slant_deg : float
        Angle between each light direction and the camera axis z (degrees).
    azimuth0_deg : float
        Azimuth of the first light, from +x (right) toward +y (up), degrees.

    Returns
    -------
    (n, 3) float64 ndarray
        ``(sin s cos a, sin s sin a, cos s)``.
    """
    a = np.deg2rad(azimuth0_deg + 360.0 * np.arange(int(n)) / int(n))
    s = np.deg2rad(slant_deg)
    return np.stack([np.sin(s) * np.cos(a), np.sin(s) * np.sin(a), np.full_like(a, np.cos(s))], axis=1)


def normals_from_height(height_mm, pixel_size_mm: float) -> np.ndarray:
    """Unit normals of a height field by central differences (one-sided at the border).

    Parameters
    ----------
    height_mm : (H, W) array_like
        Heights (mm; or pixels with ``pixel_size_mm=1``).
    pixel_size_mm : float

    Returns
    -------
    (H, W, 3) float32 ndarray
        ``(−p, −q, 1)/sqrt(p² + q² + 1)``, ``p = ∂z/∂x = ∂z/∂col / ps``, ``q = ∂z/∂y = −∂z/∂row / ps``.
    """
    p, q = _gradients(np.asarray(height_mm, dtype=np.float64), float(pixel_size_mm))
    n = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32)



# ----------------------------------------------------------------------------------- render
def _effect(value, params_type):
    """bool | params → params or None."""
    if value is False or value is None:
        return None
    if value is True:
        return params_type()
    if isinstance(value, params_type):
        return value
    raise SyntheticTypeError(f"expected bool or {params_type.__name__}, got {type(value).__name__}")


def _describe(value):
    if isinstance(value, np.ndarray) or (isinstance(value, (list, tuple)) and np.ndim(value) > 1):
        a = np.asarray(value, dtype=np.float64)
        if a.ndim == 0:
            return round(float(a), 6)
        if a.size <= 64:
            return a.round(6).tolist()
        return {"array_shape": list(a.shape), "mean": round(float(a.mean()), 6)}
    if dataclasses.is_dataclass(value):
        return {k: _describe(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, dict):
        return {k: _describe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_describe(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def _shot_noise(rng: np.random.Generator, electrons: np.ndarray, exact_below: float = 1000.0) -> np.ndarray:
    """Poisson photon counts; for means ≥ ``exact_below`` e⁻ the normal approximation λ + √λ·z (skewness
    1/√λ ≤ 3 %), which is ~4× faster for megapixel stacks. Deterministic for a given generator state."""
    out = electrons + np.sqrt(electrons) * rng.standard_normal(electrons.shape, dtype=np.float32)
    small = electrons < exact_below
    if small.any():
        out[small] = rng.poisson(electrons[small].astype(np.float64))
    return out.astype(np.float32, copy=False)


def render_height_field(height_mm, *, pixel_size_mm: float, light_dirs, albedo: dict | None = None,
                        channels=None, shadows: bool = True,
                        interreflection: bool | InterreflectionParams = True,
                        subsurface: bool | SubsurfaceParams = True,
                        specular: bool | TorranceSparrowParams = True,
                        noise: bool | NoiseParams = True, bit_depth: int | None = 8,
                        exposure: float | dict = 1.0, light_intensities=None, seed: int = 0,
                        metadata: AcquisitionMetadata | dict | None = None,
                        max_shadow_distance_mm: float | None = None) -> Acquisition:
    """Render photometric-stereo images of a height field.

    Parameters
    ----------
    height_mm : (H, W) array_like
        Surface height, mm, z toward the camera.
    pixel_size_mm : float
        Pixel side on the skin (mm).
    light_dirs : (K, 3) array_like
        Directions toward the distant lights (normalised here), camera frame.
    albedo : dict, optional
        ``{channel: float or (H, W) array}`` diffuse albedo in [0, 1]; default :data:`DEFAULT_ALBEDO`.
        ``"white"`` defaults to the mean of the red, green and blue albedos given.
    channels : sequence of str, optional
        Channels to render (default: the albedo's channels in canonical order).
    shadows : bool
        Cast shadows (:func:`~napari_skinps.synthetic.light_transport.cast_shadows`).
    interreflection, subsurface, specular, noise : bool or params
        Effect switches; ``True`` uses the default
        :class:`~napari_skinps.synthetic.light_transport.InterreflectionParams`,
        :class:`~napari_skinps.synthetic.light_transport.SubsurfaceParams`,
        :class:`~napari_skinps.reflectance.TorranceSparrowParams`, :class:`NoiseParams`.
    bit_depth : {8, 16, None}
        Integer camera counts, or None for float32 linear values (not clipped).
    exposure : float or dict
        Fraction of full scale reached by an image value of 1 (integer output and noise level); per channel
        as a dict, recorded as relative ``exposure_times_s`` of integer acquisitions.
    light_intensities : float, (K,) or (K, C) array_like, optional
        Relative light intensity; images are multiplied by it and the Acquisition records it.
    seed : int
        Seed of the noise.
    metadata : AcquisitionMetadata or dict, optional
        Fields to set; ``device`` defaults to :data:`RENDERER` and ``source`` always describes the settings.
    max_shadow_distance_mm : float, optional
        Passed to :func:`~napari_skinps.synthetic.light_transport.cast_shadows`.

    Returns
    -------
    Acquisition
        ``images`` (K, H, W, C) uint8/uint16/float32, ``ground_truth`` (normals, height), pixel size set.
    """
    h = np.asarray(height_mm, dtype=np.float32)
    if h.ndim != 2 or min(h.shape) < 2 or not np.all(np.isfinite(h)):
        raise SyntheticError(f"height_mm must be a finite (H, W) array, got shape {h.shape}")
    H, W = h.shape
    ps = float(pixel_size_mm)
    if not np.isfinite(ps) or ps <= 0:
        raise SyntheticError(f"pixel_size_mm must be > 0, got {pixel_size_mm}")
    dirs = np.atleast_2d(np.asarray(light_dirs, dtype=np.float64))
    if dirs.ndim != 2 or dirs.shape[1] != 3 or np.any(np.linalg.norm(dirs, axis=1) < 1e-12):
        raise SyntheticError(f"light_dirs must be (K, 3) non-zero vectors, got shape {np.shape(light_dirs)}")
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    K = len(dirs)
    if bit_depth not in (*BIT_DEPTHS, None):
        raise SyntheticError(f"bit_depth must be 8, 16 or None, got {bit_depth}")

    alb_in = dict(DEFAULT_ALBEDO if albedo is None else albedo)
    if channels is None:
        channels = tuple(c for c in CHANNELS if c in alb_in)
    channels = (channels,) if isinstance(channels, str) else tuple(channels)
    alb = {}
    for ch in channels:
        if ch not in CHANNELS:
            raise SyntheticError(f"unknown channel {ch!r}; valid: {CHANNELS}")
        if ch in alb_in:
            a = alb_in[ch]
        elif ch == "white" and any(c in alb_in for c in ("red", "green", "blue")):
            given = [np.asarray(alb_in[c], np.float64) for c in ("red", "green", "blue") if c in alb_in]
            a = sum(given) / len(given)
        else:
            raise SyntheticError(f"no albedo for channel {ch!r}")
        a = np.asarray(a, dtype=np.float32)
        if a.ndim not in (0, 2) or (a.ndim == 2 and a.shape != (H, W)):
            raise SyntheticError(f"albedo[{ch!r}] must be a scalar or ({H}, {W}), got shape {a.shape}")
        if np.any(a < 0) or np.any(a > 1) or not np.all(np.isfinite(a)):
            raise SyntheticError(f"albedo[{ch!r}] must be in [0, 1]")
        alb[ch] = a
    C = len(channels)
    ex = exposure if isinstance(exposure, dict) else {ch: exposure for ch in channels}
    ex = {ch: float(ex[ch]) for ch in channels}
    if any(not np.isfinite(v) or v <= 0 for v in ex.values()):
        raise SyntheticError("exposure must be > 0")
    li = np.ones((K, C)) if light_intensities is None else np.asarray(light_intensities, dtype=np.float64)
    li = np.broadcast_to(li.reshape((K, 1)) if li.shape == (K,) else li, (K, C)).astype(np.float64)
    ir = _effect(interreflection, InterreflectionParams)
    sss = _effect(subsurface, SubsurfaceParams)
    spec = _effect(specular, TorranceSparrowParams)
    nse = _effect(noise, NoiseParams)

    normals = normals_from_height(h, ps)
    e0 = np.maximum(np.tensordot(dirs.astype(np.float32), normals, axes=([1], [2])), 0)   # (K, H, W)
    lit = None
    if shadows:
        lit = ~cast_shadows(h, pixel_size_mm=ps, light_dirs=dirs, max_distance_mm=max_shadow_distance_mm)
        e0 *= lit
    gather = (lambda f: interreflection_irradiance(h, f, pixel_size_mm=ps, radius_mm=ir.radius_mm,
                                                   n_directions=ir.n_directions)) if ir else None
    # total irradiance per channel: E0 + ρ𝒢[E0] + ρ²𝒢²[E0] …
    irr = {}
    if ir and all(a.ndim == 0 for a in alb.values()):
        terms, cur = [], e0
        for _ in range(ir.bounces):
            cur = gather(cur)
            terms.append(cur)
        for ch in channels:
            irr[ch] = e0 + sum(alb[ch] ** (i + 1) * t for i, t in enumerate(terms))
    elif ir:
        cur = np.concatenate([e0] * C)
        tot = cur.copy()
        rho = np.concatenate([np.broadcast_to(alb[ch], (H, W))[None].repeat(K, 0) for ch in channels])
        for _ in range(ir.bounces):
            cur = gather(rho * cur)
            tot += cur
        irr = {ch: tot[i * K:(i + 1) * K] for i, ch in enumerate(channels)}
    else:
        irr = {ch: e0 for ch in channels}
    spec_img = None
    if spec:
        spec_img = torrance_sparrow(normals, dirs, rho_s=spec.rho_s, m=spec.m, eta=spec.eta,
                                    fresnel=spec.fresnel)
        if lit is not None:
            spec_img *= lit
    images = np.empty((K, H, W, C), dtype=np.float32)
    for i, ch in enumerate(channels):
        diffuse = alb[ch] * irr[ch]
        if sss:
            diffuse = subsurface_scatter(diffuse, length_mm=sss.scale * sss.depth_mm(ch), pixel_size_mm=ps,
                                         fraction=sss.fraction_for(ch), truncate=sss.truncate)
        if spec_img is not None:
            diffuse = diffuse + spec_img
        images[..., i] = diffuse * li[:, i, None, None].astype(np.float32)

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4E015E]))
    exp_vec = np.array([ex[ch] for ch in channels], dtype=np.float32)
    if nse:
        noisy = _shot_noise(rng, np.maximum(images * (exp_vec * np.float32(nse.full_well_e)), 0))
        noisy += rng.standard_normal(noisy.shape, dtype=np.float32) * np.float32(nse.read_noise_e)
        frac = noisy / np.float32(nse.full_well_e)
    else:
        frac = images * exp_vec
    if bit_depth is None:
        out = (frac / exp_vec).astype(np.float32) if nse else images
    else:
        top = 2 ** bit_depth - 1
        out = np.clip(np.rint(frac * top), 0, top).astype(np.uint8 if bit_depth == 8 else np.uint16)

    settings = {
        "function": "render_height_field", "shape": [H, W], "pixel_size_mm": ps, "channels": list(channels),
        "light_dirs": dirs.round(6).tolist(), "albedo": {c: _describe(a) for c, a in alb.items()},
        "shadows": bool(shadows), "interreflection": _describe(ir) if ir else False,
        "subsurface": dict(_describe(sss), length_mm={c: round(sss.scale * sss.depth_mm(c), 4) for c in channels},
                           fraction_per_channel={c: sss.fraction_for(c) for c in channels},
                           source=SUBSURFACE_SOURCE) if sss else False,
        "specular": _describe(spec) if spec else False,
        "noise": _describe(nse) if nse else False, "bit_depth": bit_depth, "exposure": ex, "seed": int(seed),
        "light_intensities": _describe(light_intensities) if light_intensities is not None else None,
    }
    md = metadata if isinstance(metadata, AcquisitionMetadata) else AcquisitionMetadata.from_dict(metadata)
    md = dataclasses.replace(md, device=md.device or RENDERER,
                             source=f"{RENDERER}: " + json.dumps(settings, separators=(",", ":")),
                             extra={**md.extra, "render_settings": settings})
    per_channel_exposure = isinstance(exposure, dict) and bit_depth is not None
    return Acquisition(
        images=out, channels=channels, light_dirs=dirs,
        light_intensities=None if light_intensities is None else li,
        exposure_times_s=ex if per_channel_exposure else None, pixel_size_mm=ps, metadata=md,
        ground_truth=GroundTruth(normals=normals, height_mm=h))


# ----------------------------------------------------------------------------------- skin sample
@dataclass(frozen=True)
class SkinSampleSettings:
    """A synthetic acquisition like the thesis rig (thesis §4.5: 1000×1000 px over 65×65 mm, 8-bit camera,
    four LEDs; red, green, blue and white).

    Parameters
    ----------
    shape : (int, int)
    pixel_size_mm : float
    n_lights, slant_deg, azimuth0_deg
        Light ring (:func:`light_ring`).
    channels : tuple of str
    albedo : dict
        Per channel albedo (white: mean of red, green, blue unless given).
    surface : SkinSurfaceParams
    seed : int
        Seed of the surface and of the noise.
    shadows, interreflection, subsurface, specular, noise
        Effects, as in :func:`render_height_field`.
    bit_depth : {8, 16, None}
    exposure : float or dict
    subject_id, body_site : str
    """

    shape: tuple[int, int] = (1000, 1000)
    pixel_size_mm: float = 0.065
    n_lights: int = 4
    slant_deg: float = 40.0
    azimuth0_deg: float = 0.0
    channels: tuple[str, ...] = ("red", "green", "blue", "white")
    albedo: dict = field(default_factory=lambda: dict(DEFAULT_ALBEDO))
    surface: SkinSurfaceParams = field(default_factory=SkinSurfaceParams)
    seed: int = 0
    shadows: bool = True
    interreflection: bool | InterreflectionParams = True
    subsurface: bool | SubsurfaceParams = True
    specular: bool | TorranceSparrowParams = True
    noise: bool | NoiseParams = True
    bit_depth: int | None = 8
    exposure: float | dict = 1.0
    subject_id: str = "SYNTH-0001"
    body_site: str = "forehead (synthetic)"


def skin_surface_for(settings: SkinSampleSettings = SkinSampleSettings()) -> SkinSurface:
    """The surface :func:`render_skin_sample` renders for these settings (wrinkle masks, layers)."""
    return skin_height_field(settings.shape, pixel_size_mm=settings.pixel_size_mm, seed=settings.seed,
                             params=settings.surface)


def render_skin_sample(settings: SkinSampleSettings = SkinSampleSettings()) -> Acquisition:
    """Render the synthetic skin patch described by ``settings``.

    Returns
    -------
    Acquisition
        With ground truth (normals, height) and metadata (subject ID, body site, device, settings; the
        wrinkle depths and widths in ``metadata.extra["wrinkles"]``).
    """
    surf = skin_surface_for(settings)
    md = AcquisitionMetadata(subject_id=settings.subject_id, body_site=settings.body_site, device=RENDERER,
                             notes="synthetic skin sample (deterministic from the seed)",
                             extra={"surface": _describe(settings.surface), "seed": settings.seed,
                                    "wrinkles": {"depth_mm": surf.wrinkle_depth_mm.round(5).tolist(),
                                                 "width_mm": surf.wrinkle_width_mm.round(5).tolist()}})
    return render_height_field(
        surf.height_mm, pixel_size_mm=settings.pixel_size_mm,
        light_dirs=light_ring(settings.n_lights, settings.slant_deg, settings.azimuth0_deg),
        albedo=settings.albedo, channels=settings.channels, shadows=settings.shadows,
        interreflection=settings.interreflection, subsurface=settings.subsurface, specular=settings.specular,
        noise=settings.noise, bit_depth=settings.bit_depth, exposure=settings.exposure, seed=settings.seed,
        metadata=md)
