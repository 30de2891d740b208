"""Polarised Mitsuba 3 scenes of the bench: a linear polariser on every directional light, an analyser on the camera.

Reuses :mod:`geometry` (height fields + truth) and :mod:`scenes` (mesh, orthographic camera, light vectors) and
adds the two polariser sheets. What works in Mitsuba 3.9 (each point measured on a flat patch):

- emitters are unpolarised; the polarising BSDFs include ``pplastic`` (GGX lobe with the Fresnel Mueller
  matrix over a depolarising diffuse body) but NOT ``roughplastic`` (its reflection of unpolarised light at 60°
  has S1 = 0 in ``llvm_ad_mono_polarized``) — so the skin here is ``pplastic``;
- polarised RGB variants are not shipped (``scalar_rgb_polarized`` is absent from the wheel); this uses
  ``llvm_ad_mono_polarized``, one render per colour channel;
- the light is polarised by an ideal ``polarizer`` sheet crossed only by that light's rays (far out along the
  light direction) and analysed by a second sheet just below the camera, crossed only by camera rays;
- ``path`` stops shadow rays at any surface (the light sheet would block the light); ``volpath`` passes
  null-flagged surfaces (the ``polarizer`` is one) on shadow rays with their Mueller matrix;
- a ``rectangle``'s polariser axis follows its normal and ``theta`` only (turning the sheet's ``to_world``
  about its normal changes nothing), and on ``volpath`` shadow rays the light sheet's ``theta`` does not map to
  a fixed world axis (+90° and −90°, one physical polariser, gave different crossed images). So the analyser is
  set by geometry (checked: with unpolarised light its two states give the s and p Fresnel reflectances) and
  each light's sheet is ALIGNED as one aligns a real rig: turned until a flat dielectric's crossed image is
  dark (:func:`calibrate_light_polariser`; extinction ≤ 1e-7).

Light polariser: transmission axis horizontal, perpendicular to the light's azimuth (s-polarised on a flat
patch); analyser "parallel" transmits that axis, "crossed" the perpendicular one.

Public objects
--------------
pplastic                 the polarised skin BSDF dict of one channel
scene_dict               one light, one analyser state: mesh + camera + the two sheets
common_axis              the rig's polariser axis
calibrate_light_polariser  the light sheet's theta that darkens a flat dielectric's crossed image
render_polarised         {"parallel", "crossed"} → (L, H, W, C) images of a height field
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import make_shapes, sensor_dict  # noqa: E402

VARIANT = "llvm_ad_mono_polarized"
#: Radiance unit of the bench (scenes.py): irradiance π, a white Lambertian facing the light has radiance 1
#: (before the light's polariser, which passes half).
IRRADIANCE = float(np.pi)


def set_variant():
    import mitsuba as mi

    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    mi.set_log_level(mi.LogLevel.Error)
    return mi


def pplastic(albedo: float, *, eta: float, alpha: float) -> dict:
    """Mitsuba ``pplastic``: GGX specular lobe (roughness ``alpha``) with Fresnel Mueller matrices of index
    ``eta`` over a depolarising diffuse body of albedo ``albedo``."""
    return {"type": "pplastic", "diffuse_reflectance": float(albedo), "alpha": float(alpha), "int_ior": float(eta),
            "ext_ior": 1.0, "distribution": "ggx"}


def _coordinate_system(n):
    """The tangent frame Mitsuba builds from a normal alone (Duff et al. 2017, "Building an orthonormal basis,
    revisited", JCGT 6(1)); the polariser's absorbing axis at ``theta`` = 0 is its second vector."""
    sign = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    return (np.array([1.0 + sign * n[0] ** 2 * a, sign * b, -sign * n[0]]),
            np.array([b, sign + n[1] ** 2 * a, -n[1]]))


def _sheet(center, toward_scene, half_size, *, absorbing_axis=None, theta=None):
    """An ideal linear polariser on a square of side 2·``half_size`` facing the scene; give its absorbing axis
    (projected onto the sheet) or ``theta`` (degrees)."""
    mi = set_variant()
    c = np.asarray(center, float)
    n = np.asarray(toward_scene, float) / np.linalg.norm(toward_scene)
    up = [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [0.0, 1.0, 0.0]
    to_world = (mi.ScalarTransform4f().look_at(origin=c.tolist(), target=(c + n).tolist(), up=up)
                @ mi.ScalarTransform4f().scale([half_size, half_size, 1.0]))
    if theta is None:
        s, t = _coordinate_system(n)                    # the rectangle's normal is its local +z = n
        d = np.asarray(absorbing_axis, float)
        theta = np.degrees(np.arctan2(d @ s, d @ t))
    return {"type": "rectangle", "to_world": to_world, "bsdf": {"type": "polarizer", "theta": float(theta)}}


def common_axis(lights) -> np.ndarray:
    """The rig's polariser axis: horizontal, along the first light's azimuth. Every light's polariser transmits
    it (projected across the light) and the analyser's "parallel" state too, as on a rig with one analyser;
    lights in that azimuth or at 90° to it are then p- or s-polarised on a flat patch (no specular leaks into
    the crossed image)."""
    l = np.asarray(lights, float)[0]
    r = float(np.hypot(l[0], l[1]))
    return np.array([1.0, 0.0, 0.0]) if r < 1e-9 else np.array([l[0] / r, l[1] / r, 0.0])


def scene_dict(hf, shapes, light, *, analyser, axis, spp, max_depth, light_theta=None) -> dict:
    """One light, one analyser state ("parallel", "crossed" or None) over the height field ``hf``.

    ``axis``: the rig's polariser axis (:func:`common_axis`), transmitted by the "parallel" analyser.
    ``light_theta``: the light sheet's ``theta`` (:func:`calibrate_light_polariser`); None: no light polariser.
    """
    mi = set_variant()
    l = np.asarray(light, float) / np.linalg.norm(light)
    a0 = np.asarray(axis, float)
    extent = (hf.z_mm.shape[0] - 1) * hf.step_mm                # the whole mesh, margin included
    half = 0.75 * np.sqrt(2.0) * extent
    sin_slant = max(float(np.hypot(l[0], l[1])), 0.2)
    cam_h = float(hf.z_mm.max()) + 2.0 * half / sin_slant       # light rays pass beside the analyser
    dist = 2.0 * cam_h / sin_slant                              # no camera ray meets the light sheet
    sensor = sensor_dict(hf, spp=spp)
    view = 0.5 * hf.view_px * hf.pixel_size_mm
    sensor["to_world"] = (mi.ScalarTransform4f().look_at(origin=[0, 0, 2 * dist], target=[0, 0, 0], up=[0, 1, 0])
                          @ mi.ScalarTransform4f().scale([view, view, 1.0]))
    sensor["far_clip"] = 4.0 * dist
    d = {"type": "scene", "integrator": {"type": "volpath", "max_depth": int(max_depth), "rr_depth": 64},
         "sensor": sensor, **shapes,
         "light": {"type": "directional", "direction": (-l).tolist(), "irradiance": IRRADIANCE}}
    if light_theta is not None:
        d["polariser"] = _sheet(dist * l, -l, half, theta=light_theta)
    if analyser is not None:
        absorb = np.cross([0.0, 0.0, 1.0], a0) if analyser == "parallel" else a0
        d["analyser"] = _sheet([0.0, 0.0, cam_h], [0.0, 0.0, -1.0], 1.5 * view, absorbing_axis=absorb)
    return d


#: The flat dielectric the light polarisers are aligned on (black body: its crossed image must vanish).
_ALIGN = pplastic(0.0, eta=1.45, alpha=0.3)


def _flat(light, axis, analyser, light_theta, bsdf=_ALIGN, spp=4):
    from geometry import HeightField

    mi = set_variant()
    hf = HeightField(np.zeros((17, 17)), 0.1, 8, 0, 2, np.zeros((17, 17), np.int16), "flat", 0)
    sd = scene_dict(hf, make_shapes(hf, "roughplastic", bsdf=bsdf), light, analyser=analyser, axis=axis,
                    spp=spp, max_depth=2, light_theta=light_theta)
    return float(np.array(mi.render(mi.load_dict(sd))).mean())


def light_state(light, axis) -> str:
    """"s" when the rig axis lies across the light's plane of incidence on a flat patch, "p" when in it."""
    l = np.asarray(light, float)
    c = abs(float(np.dot(l[:2] / max(np.hypot(l[0], l[1]), 1e-12), np.asarray(axis, float)[:2])))
    if c < 1e-6:
        return "s"
    if c > 1 - 1e-6:
        return "p"
    raise ValueError(f"light {l.round(4).tolist()} is neither along nor across the polariser axis {axis}")


def calibrate_light_polariser(light, axis) -> tuple[float, float]:
    """Turn the light's polariser until it is s-polarised on a flat black dielectric: the analyser state that
    transmits the light's p direction sees nothing (Malus: that intensity is ``A + B cos 2θ + C sin 2θ`` in the
    sheet angle θ; three renders fix it, the minimum is closed form).

    Returns
    -------
    theta_deg : float
    extinction : float
        Flat dark / bright analyser state at that angle (0 for an ideal alignment).
    """
    dark, bright = ("crossed", "parallel") if light_state(light, axis) == "s" else ("parallel", "crossed")
    th = np.radians([0.0, 60.0, 120.0])
    y = [_flat(light, axis, dark, float(np.degrees(t))) for t in th]
    _, b, c = np.linalg.solve(np.stack([np.ones(3), np.cos(2 * th), np.sin(2 * th)], 1), y)
    theta = float(np.degrees(0.5 * np.arctan2(-c, -b)))
    return theta, _flat(light, axis, dark, theta) / max(_flat(light, axis, bright, theta), 1e-30)


def render_polarised(hf, lights, channel_bsdfs, *, spp, max_depth, seed=0, thetas=None):
    """``{"parallel", "crossed"}`` → (L, H, W, C) float32 images of ``hf``, one mono render per channel.

    Every light is polarised along the rig axis (:func:`common_axis`). A light across the axis is s-polarised
    by its sheet (:func:`calibrate_light_polariser`). A light along it must be p-polarised, but a sheet turned
    90° from that alignment does not act as one on ``volpath`` shadow rays (measured: a flat's crossed image
    then held twice the diffuse light of the parallel one); so its image is made by linearity in the incident
    Stokes vector: p light of intensity ½ = unpolarised light of intensity 1 − s light of intensity ½, i.e.
    ``I_p = I_unpolarised − I_s``, both rendered with the same samples (the difference carries little noise).
    ``thetas``: the lights' s-alignment angles (default: calibrated).
    """
    mi = set_variant()
    axis = common_axis(lights)
    thetas = [calibrate_light_polariser(l, axis)[0] for l in lights] if thetas is None else thetas
    H = W = hf.view_px
    out = {a: np.zeros((len(lights), H, W, len(channel_bsdfs)), np.float32) for a in ("parallel", "crossed")}

    def one(shapes, light, a, theta, rseed):
        sd = scene_dict(hf, shapes, light, analyser=a, axis=axis, spp=spp, max_depth=max_depth, light_theta=theta)
        return np.asarray(mi.render(mi.load_dict(sd), spp=spp, seed=rseed), np.float32)[..., 0]

    for c, bsdf in enumerate(channel_bsdfs):
        shapes = make_shapes(hf, "roughplastic", bsdf=bsdf)
        for k, light in enumerate(lights):
            for a in out:
                rseed = seed + 1000 * c + 10 * k + (a == "crossed")
                img = one(shapes, light, a, thetas[k], rseed)
                if light_state(light, axis) == "p":
                    img = one(shapes, light, a, None, rseed) - img
                out[a][k, :, :, c] = img
    return out
