"""Renders with linear polarisers on the LEDs and an analyser on the camera (parallel and crossed).

Extends :func:`napari_skinps.synthetic.rendering.render_height_field` without changing it: the diffuse light (Lambert,
interreflection, subsurface scattering) and the single Torrance–Sparrow surface reflection are rendered by it
separately (noise-free, float) and combined per analyser state here, then the camera noise and quantisation
of the renderer are applied.

Polarisation model
------------------
* Diffuse light (subsurface-scattered and interreflected) is fully depolarised: each analyser state passes half,
  ``M/2`` (thesis §5.2, eq. 5.1).
* The single specular reflection happens on microfacets whose normal is the half vector ``h = (l + v)/|l + v|``
  (Torrance–Sparrow), so its polarisation change depends only on the light, not on the pixel. The LED polariser
  transmits ``e_i``, the rig axis ``a`` projected perpendicular to the light ``l``; the analyser passes
  ``e_par`` (``a`` projected perpendicular to the view ``v``) or ``e_cr = v × e_par``. With ``ŝ ∝ l × v``
  (perpendicular to the plane of incidence), ``p̂ = ŝ × l`` and the facet mirror ``M = I − 2hhᵀ``, the
  reflected field of a unit incident field is ``E = r_s (e_i·ŝ) ŝ − r_p (e_i·p̂) M p̂`` with the Fresnel amplitude
  coefficients ``r_s = (cos i − η cos t)/(cos i + η cos t)``, ``r_p = (η cos i − cos t)/(η cos i + cos t)``,
  ``cos i = l·h`` (Born & Wolf §1.5; the sign makes ``E = r e_i`` at normal incidence). The unpolarised
  Torrance–Sparrow image ``TS`` (which uses ``F = (r_s² + r_p²)/2``) is split as
  ``S_state = TS · |E·e_state|² / F``. For an LED whose plane of incidence contains or is perpendicular to ``a``
  the crossed specular is exactly 0; otherwise a little specular light leaks into the crossed image and the
  parallel/crossed difference is slightly below the parallel specular (both are returned as truth).
* Ideal polarisers: the polariser and analyser transmissions are not modelled (an image value 1 is still a white
  Lambertian surface facing the light without polarisers).

Public objects
--------------
render_polarised        parallel + crossed images of a height field, with the true components
PolarisedRender         record: acquisition (2K images) + specular_parallel / specular_crossed / diffuse truth
specular_polarisation   per-light fractions of the specular light passed by the parallel and crossed analyser
v_groove_height         the V-groove of thesis §5.7 (two planes whose normals are 60° apart) in a flat plate
groove_plane_angles     angle between mirrored normals on the two faces of that groove (thesis eq. 5.3)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from ..reflectance import TorranceSparrowParams, VIEW_DIR, fresnel_dielectric
from .errors import SyntheticError
from .rendering import RENDERER, NoiseParams, _effect, _shot_noise, render_height_field

__all__ = ["PolarisedRender", "groove_plane_angles", "render_polarised", "specular_polarisation",
           "v_groove_height"]

#: Default transmission axis of the LED polarisers and of the parallel analyser (camera frame y, "vertical").
DEFAULT_POLARISER_AXIS = (0.0, 1.0, 0.0)


def _perp_unit(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``a`` projected perpendicular to unit ``d`` and normalised (rows)."""
    p = a[None] - (d @ a)[:, None] * d
    n = np.linalg.norm(p, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise SyntheticError("polariser_axis is parallel to a light direction or to the view; choose another axis")
    return p / n


def v_groove_height(shape=(128, 128), *, pixel_size_mm: float = 0.02, half_width_mm: float = 0.9,
                    normals_angle_deg: float = 60.0) -> np.ndarray:
    """A groove along y cut into a flat plate: two planes whose normals are ``normals_angle_deg`` apart.

    Thesis §5.7 measures the angle between the two planes of a 60° Plasticine groove as the angle between their
    normals (eq. 5.3); each face is therefore inclined by ``normals_angle_deg / 2`` to the plate.

    Parameters
    ----------
    shape : (int, int)
        (H, W) pixels.
    pixel_size_mm : float
    half_width_mm : float
        Half the groove's opening (mm); the plate is flat beyond it.
    normals_angle_deg : float
        Angle between the faces' normals (degrees, in (0, 180)).

    Returns
    -------
    (H, W) float32 ndarray
        Height in mm (0 on the plate, negative in the groove).
    """
    if not 0 < normals_angle_deg < 180:
        raise SyntheticError(f"normals_angle_deg must be in (0, 180), got {normals_angle_deg}")
    H, W = (int(v) for v in shape)
    x = (np.arange(W) - W / 2 + 0.5) * float(pixel_size_mm)
    z = np.where(np.abs(x) < half_width_mm,
                 (np.abs(x) - half_width_mm) * np.tan(np.deg2rad(normals_angle_deg / 2)), 0.0)
    return np.tile(z, (H, 1)).astype(np.float32)


def specular_polarisation(light_dirs, *, eta: float = 1.38, polariser_axis=DEFAULT_POLARISER_AXIS,
                          view_dir=VIEW_DIR) -> tuple[np.ndarray, np.ndarray]:
    """Fractions of the unpolarised Torrance–Sparrow specular image passed by the parallel and crossed analyser.

    Parameters
    ----------
    light_dirs : (K, 3) array_like
        Toward the distant lights (normalised here), camera frame.
    eta : float
        Refractive index of the surface (skin 1.38).
    polariser_axis : (3,) array_like
        Common transmission axis of the LED polarisers and of the parallel analyser (projected perpendicular to
        each light / to the view).
    view_dir : (3,) array_like
        Toward the camera.

    Returns
    -------
    f_par, f_cr : (K,) float64 ndarray
        ``|E·e_par|² / F`` and ``|E·e_cr|² / F`` (see the module notes). Their sum is
        ``(R_s cos²ψ + R_p sin²ψ)/F`` with ψ the angle between ``e_i`` and ``ŝ``: 1 on average over ψ.
    """
    L = np.atleast_2d(np.asarray(light_dirs, np.float64))
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    v = np.asarray(view_dir, np.float64)
    v = v / np.linalg.norm(v)
    a = np.asarray(polariser_axis, np.float64)
    h = L + v
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    e_i = _perp_unit(a, L)
    e_par = _perp_unit(a, v[None])[0]
    e_cr = np.cross(v, e_par)
    s = np.cross(L, v)
    sn = np.linalg.norm(s, axis=1, keepdims=True)
    # light along the view: any direction perpendicular to it is an s direction
    s = np.where(sn > 1e-9, s / np.maximum(sn, 1e-12), e_i)
    p = np.cross(s, L)
    cos_i = np.clip(np.sum(L * h, axis=1), 0, 1)
    cos_t = np.sqrt(np.maximum(0.0, 1 - (1 - cos_i ** 2) / eta ** 2))
    r_s = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    r_p = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    Mp = p - 2 * np.sum(p * h, axis=1, keepdims=True) * h
    E = (r_s * np.sum(e_i * s, axis=1))[:, None] * s - (r_p * np.sum(e_i * p, axis=1))[:, None] * Mp
    F = fresnel_dielectric(cos_i, eta)
    return (E @ e_par) ** 2 / F, (E @ e_cr) ** 2 / F


@dataclass(frozen=True, eq=False)
class PolarisedRender:
    """Result of :func:`render_polarised`.

    Parameters
    ----------
    acquisition : Acquisition
        ``2K`` images: the ``K`` parallel ones, then the ``K`` crossed ones (``polariser`` says which), with the
        ground-truth normals and height.
    specular_parallel, specular_crossed : (K, H, W, C) float32 ndarray
        Noise-free specular light passed by each analyser state (image units; same in every channel).
    diffuse : (K, H, W, C) float32 ndarray
        Noise-free depolarised light ``M`` (each state passes ``M/2``).
    """

    acquisition: Acquisition
    specular_parallel: np.ndarray
    specular_crossed: np.ndarray
    diffuse: np.ndarray

    @property
    def specular(self) -> np.ndarray:
        """(K, H, W, C): the polarisation-preserving part ``I_par − I_per`` of the specular light (what eq. 5.1's
        ``S`` measures)."""
        return self.specular_parallel - self.specular_crossed


def render_polarised(height_mm, *, pixel_size_mm: float, light_dirs, albedo: dict | None = None, channels=None,
                     shadows: bool = True, interreflection=True, subsurface=True,
                     specular: bool | TorranceSparrowParams = True, noise: bool | NoiseParams = True,
                     bit_depth: int | None = 8, exposure: float = 1.0, seed: int = 0,
                     polariser_axis=DEFAULT_POLARISER_AXIS,
                     metadata: AcquisitionMetadata | dict | None = None) -> PolarisedRender:
    """Render parallel- and crossed-analyser images of a height field.

    Parameters
    ----------
    height_mm, pixel_size_mm, light_dirs, albedo, channels, shadows, interreflection, subsurface, specular
        As :func:`napari_skinps.synthetic.rendering.render_height_field`.
    noise : bool or NoiseParams
        Shot + read noise, applied to each image independently.
    bit_depth : {8, 16, None}
    exposure : float
        Fraction of full scale reached by an image value of 1.
    seed : int
        Noise seed.
    polariser_axis : (3,) array_like
        LED polariser / analyser axis (see :func:`specular_polarisation`).
    metadata : AcquisitionMetadata or dict, optional

    Returns
    -------
    PolarisedRender
    """
    spec = _effect(specular, TorranceSparrowParams)
    common = dict(pixel_size_mm=pixel_size_mm, light_dirs=light_dirs, channels=channels, shadows=shadows,
                  noise=False, bit_depth=None, metadata=metadata)
    diff_acq = render_height_field(height_mm, albedo=albedo, interreflection=interreflection,
                                   subsurface=subsurface, specular=False, **common)
    chans = diff_acq.channels
    K = diff_acq.n_lights
    diffuse = np.asarray(diff_acq.images, np.float32)
    if spec is not None:
        spec_acq = render_height_field(height_mm, albedo={c: 0.0 for c in chans}, interreflection=False,
                                       subsurface=False, specular=spec, **common)
        f_par, f_cr = specular_polarisation(diff_acq.light_dirs, eta=spec.eta, polariser_axis=polariser_axis)
        ts = np.asarray(spec_acq.images, np.float32)
        s_par = ts * f_par.astype(np.float32)[:, None, None, None]
        s_cr = ts * f_cr.astype(np.float32)[:, None, None, None]
    else:
        s_par = s_cr = np.zeros_like(diffuse)
    clean = np.concatenate([s_par + diffuse / 2, s_cr + diffuse / 2])
    out = _camera(clean, exposure=float(exposure), noise=_effect(noise, NoiseParams), bit_depth=bit_depth,
                  seed=seed)
    md = diff_acq.metadata
    settings = dict(md.extra.get("render_settings", {}), function="render_polarised",
                    specular=dataclasses.asdict(spec) if spec else False, noise=bool(noise), bit_depth=bit_depth,
                    exposure=float(exposure), seed=int(seed),
                    polariser_axis=[float(x) for x in polariser_axis])
    md = dataclasses.replace(md, device=md.device or RENDERER, source=f"{RENDERER}: render_polarised",
                             extra={**md.extra, "render_settings": settings})
    acq = Acquisition(images=out, channels=chans, light_dirs=np.concatenate([diff_acq.light_dirs] * 2),
                      pixel_size_mm=diff_acq.pixel_size_mm, polariser=("parallel",) * K + ("crossed",) * K,
                      metadata=md, ground_truth=GroundTruth(normals=diff_acq.ground_truth.normals,
                                                            height_mm=diff_acq.ground_truth.height_mm))
    return PolarisedRender(acquisition=acq, specular_parallel=s_par, specular_crossed=s_cr, diffuse=diffuse)


def _camera(images: np.ndarray, *, exposure: float, noise: NoiseParams | None, bit_depth: int | None,
            seed: int) -> np.ndarray:
    """Shot + read noise and quantisation as :func:`~napari_skinps.synthetic.rendering.render_height_field` applies them."""
    if not (np.isfinite(exposure) and exposure > 0):
        raise SyntheticError(f"exposure must be > 0, got {exposure}")
    if bit_depth not in (8, 16, None):
        raise SyntheticError(f"bit_depth must be 8, 16 or None, got {bit_depth}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9015]))
    ex = np.float32(exposure)
    if noise is not None:
        frac = _shot_noise(rng, np.maximum(images * (ex * np.float32(noise.full_well_e)), 0))
        frac += rng.standard_normal(frac.shape, dtype=np.float32) * np.float32(noise.read_noise_e)
        frac /= np.float32(noise.full_well_e)
    else:
        frac = images * ex
    if bit_depth is None:
        return (frac / ex).astype(np.float32)
    top = 2 ** bit_depth - 1
    return np.clip(np.rint(frac * top), 0, top).astype(np.uint8 if bit_depth == 8 else np.uint16)


def groove_plane_angles(normals, *, pixel_size_mm: float, half_width_mm: float, margin_mm: float = 0.15,
                        border_px: int = 10) -> np.ndarray:
    """Angles between the two faces of a groove along y, centred in the image (thesis eq. 5.3, per pixel).

    Each pixel of the left face is paired with its mirror image across the groove axis;
    ``A = arccos(n_left · n_right)``. Pixels within ``margin_mm`` of the crease or of the groove's edges and
    ``border_px`` rows at the top and bottom are left out.

    Parameters
    ----------
    normals : (H, W, 3) array_like
    pixel_size_mm, half_width_mm, margin_mm : float
    border_px : int

    Returns
    -------
    (n,) float64 ndarray
        Angles in degrees (compare with the groove's true angle; report the RMS of the difference).
    """
    n = np.asarray(normals, np.float64)
    H, W = n.shape[:2]
    x = (np.arange(W // 2) - W / 2 + 0.5) * float(pixel_size_mm)
    cols = np.flatnonzero((x < -margin_mm) & (x > -half_width_mm + margin_mm))
    if cols.size == 0 or H <= 2 * border_px:
        raise SyntheticError("no pixel left on the groove faces; check pixel_size_mm, half_width_mm and margin_mm")
    left = n[border_px:H - border_px, cols]
    right = n[border_px:H - border_px, W - 1 - cols]
    return np.degrees(np.arccos(np.clip(np.sum(left * right, axis=-1), -1, 1))).ravel()
