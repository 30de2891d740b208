"""Mitsuba 3 scene dictionaries of the physics bench: height-field mesh, orthographic camera, directional lights.

Reused by ``polarised.py`` (polarised variants) as well as ``render.py``. Units: scene units are mm (media
coefficients in mm⁻¹). World frame = camera frame of the project: x right, y up, z toward the camera; the
orthographic camera looks down −z and maps the view exactly onto the film (row 0 = top = largest y). The
reconstruction filter is a box of one pixel, so a pixel is the plain mean of the radiance over its footprint
(what the truth normals of :mod:`geometry` assume).

Lights: Mitsuba ``directional`` emitters of irradiance π (so a white Lambertian facing the light has radiance
1); ``light_dirs`` gives the project's vectors (surface toward light).

Materials (``MATERIALS``): per-channel parameters are RGB triples (red, green, blue); Mitsuba's RGB mode makes
each channel an independent material under white light.

Subsurface materials are rendered one channel at a time (a grey medium per channel, ``channel=``): Mitsuba's
chromatic-medium sampling made the red channel ~3.5× noisier than a grey render of the same coefficients.
Their boundary is index-matched (a ``null`` BSDF) so that next-event estimation reaches the directional light
from every scattering vertex; the thin glossy layer (rough dielectric, GGX α 0.3, η 1.4: Mitsuba
``roughplastic`` with a black base) is rendered separately on the same surface and added (``gloss``). A true
η = 1.4 rough-dielectric boundary was tried: with a delta light every light path must end in one BTDF
evaluation at the interface, and a pixel sample's standard deviation was 7–8× its mean (vs 0.9× index-matched),
i.e. ~60× the samples for the same noise. What the sum leaves out: the Fresnel transmission factors at entry
and exit (≈ 3–5 % at these angles) and internal reflection at the boundary (which lengthens the diffusion).
"""

from __future__ import annotations

import numpy as np

#: Skin-like, pale and dark albedo sets of the Lambertian scenes (red, green, blue).
ALBEDOS = {"skin": (0.6, 0.4, 0.3), "pale": (0.75, 0.6, 0.5), "dark": (0.35, 0.2, 0.12)}

#: Measured skin scattering (mm⁻¹): reduced scattering σs' and absorption σa per channel (red, green, blue),
#: Jensen, Marschner, Levoy & Hanrahan 2001, "A practical model for subsurface light transport",
#: SIGGRAPH 2001, Fig. 5 (table of measured media: Skin1, Skin2).
SKIN_OPTICS = {
    "skin1": {"sigma_s_reduced": (0.74, 0.88, 1.01), "sigma_a": (0.032, 0.17, 0.48)},
    "skin2": {"sigma_s_reduced": (1.09, 1.59, 1.79), "sigma_a": (0.013, 0.070, 0.145)},
}
SKIN_OPTICS_SOURCE = ("Jensen H.W., Marschner S.R., Levoy M., Hanrahan P. (2001) A practical model for subsurface "
                      "light transport. SIGGRAPH 2001, Fig. 5 (Skin1, Skin2; mm^-1)")
#: Refractive index of the skin surface (stratum corneum ≈ 1.4; Donner & Jensen 2006, "A spectral BSSRDF for
#: shading human skin", EGSR 2006, use 1.4 for the epidermis).
SKIN_ETA = 1.4
ETA_SOURCE = "Donner C., Jensen H.W. (2006) A spectral BSSRDF for shading human skin. EGSR 2006 (eta 1.4)"

MATERIALS = {
    # name: (kind, parameters)
    "lambert_direct": ("lambert", {"albedo": ALBEDOS["skin"], "max_depth": 2}),  # no interreflection: the check
    "lambert_skin": ("lambert", {"albedo": ALBEDOS["skin"], "max_depth": 12}),
    "lambert_pale": ("lambert", {"albedo": ALBEDOS["pale"], "max_depth": 12}),
    "lambert_dark": ("lambert", {"albedo": ALBEDOS["dark"], "max_depth": 12}),
    "roughplastic": ("roughplastic", {"albedo": ALBEDOS["skin"], "alpha": 0.3, "eta": SKIN_ETA,
                                      "distribution": "ggx", "max_depth": 12}),
    "sss_skin1": ("subsurface", {"optics": "skin1", "eta": SKIN_ETA, "alpha": 0.3, "max_depth": 512,
                                 "thickness_mm": 8.0, "boundary": "index-matched (null)"}),
    "sss_skin2": ("subsurface", {"optics": "skin2", "eta": SKIN_ETA, "alpha": 0.3, "max_depth": 512,
                                 "thickness_mm": 8.0, "boundary": "index-matched (null)"}),
}


def diffusion_length_mm(sigma_s_reduced, sigma_a) -> np.ndarray:
    """1/σ_tr with σ_tr = √(3 σa (σa + σs')), the diffusion length (Jensen et al. 2001, eq. 5)."""
    sa = np.asarray(sigma_a, float)
    return 1.0 / np.sqrt(3.0 * sa * (sa + np.asarray(sigma_s_reduced, float)))


def material_meta(name: str) -> dict:
    """JSON-ready per-channel parameters of material ``name`` (with citations)."""
    kind, p = MATERIALS[name]
    meta = {"material": name, "kind": kind, **{k: list(v) if isinstance(v, tuple) else v for k, v in p.items()}}
    if kind == "subsurface":
        o = SKIN_OPTICS[p["optics"]]
        meta.update(sigma_s_reduced_per_mm=list(o["sigma_s_reduced"]), sigma_a_per_mm=list(o["sigma_a"]),
                    diffusion_length_mm=diffusion_length_mm(o["sigma_s_reduced"], o["sigma_a"]).round(4).tolist(),
                    phase="isotropic (sigma_s = sigma_s', the similarity relation)", optics_source=SKIN_OPTICS_SOURCE,
                    eta_source=ETA_SOURCE,
                    gloss=f"rough dielectric reflection (roughplastic, black base) ggx alpha {p['alpha']} eta {p['eta']}, "
                          "rendered separately and added; images_subsurface holds the subsurface part alone",
                    per_channel_render="grey medium per channel")
    if kind == "roughplastic":
        meta["eta_source"] = ETA_SOURCE
    return meta


def light_dirs(n: int, slant_deg: float, azimuth0_deg: float = 45.0) -> np.ndarray:
    """(n, 3) unit vectors toward ``n`` lights evenly spaced in azimuth at ``slant_deg`` from the camera axis."""
    az = np.deg2rad(azimuth0_deg + 360.0 * np.arange(n) / n)
    t = np.deg2rad(slant_deg)
    return np.stack([np.sin(t) * np.cos(az), np.sin(t) * np.sin(az), np.full(n, np.cos(t))], axis=1)


def _rgb(v):
    return {"type": "rgb", "value": [float(c) for c in v]}


def bsdf_dict(name: str, *, gloss: bool = False) -> dict:
    """Mitsuba BSDF of the surface of material ``name`` (``gloss``: a subsurface material's glossy layer)."""
    kind, p = MATERIALS[name]
    if kind == "lambert":
        return {"type": "diffuse", "reflectance": _rgb(p["albedo"])}
    if kind == "roughplastic" or gloss:
        albedo = p["albedo"] if kind == "roughplastic" else (0.0, 0.0, 0.0)
        return {"type": "roughplastic", "distribution": p.get("distribution", "ggx"), "alpha": p["alpha"],
                "int_ior": p["eta"], "ext_ior": 1.0, "diffuse_reflectance": _rgb(albedo), "nonlinear": False}
    return {"type": "null"}


def medium_dict(name: str, channel: int) -> dict | None:
    """The grey homogeneous interior medium of a subsurface material for ``channel`` (0 red, 1 green, 2 blue);
    None for surface materials. σs = σs' with an isotropic phase function (the similarity relation)."""
    kind, p = MATERIALS[name]
    if kind != "subsurface":
        return None
    o = SKIN_OPTICS[p["optics"]]
    ss, sa = o["sigma_s_reduced"][channel], o["sigma_a"][channel]
    return {"type": "homogeneous", "sigma_t": float(ss + sa), "albedo": float(ss / (ss + sa)), "scale": 1.0,
            "phase": {"type": "isotropic"}}


def integrator_dict(name: str, *, gloss: bool = False) -> dict:
    kind, p = MATERIALS[name]
    if kind == "subsurface" and not gloss:
        return {"type": "volpath", "max_depth": p["max_depth"], "rr_depth": 64}
    return {"type": "path", "max_depth": 12 if gloss else p["max_depth"], "rr_depth": 64}


def slab_sides(vertices: np.ndarray, n: int, thickness_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Side walls and floor closing a height-field mesh (n × n vertices, row-major) into a slab down to
    ``z = −thickness``: (all vertices, the new faces), faces oriented outward, sharing the top's border."""
    idx = np.arange(n * n).reshape(n, n)
    ring = np.concatenate([idx[0, :-1], idx[:-1, -1], idx[-1, ::-1][:-1], idx[::-1, 0][:-1]])  # clockwise in x-y
    bottom = vertices[ring].copy()
    bottom[:, 2] = -thickness_mm
    centre = np.array([[vertices[:, 0].mean(), vertices[:, 1].mean(), -thickness_mm]])
    v = np.concatenate([vertices, bottom, centre])
    nb = len(ring)
    b = n * n + np.arange(nb)
    t_top, t_next = ring, np.roll(ring, -1)
    b_next = np.roll(b, -1)
    # the ring runs clockwise seen from +z (row 0 = top, left to right first), so (top, next, bottom) is outward
    walls = np.concatenate([np.stack([t_top, t_next, b], 1), np.stack([t_next, b_next, b], 1)])
    floor = np.stack([np.full(nb, n * n + nb), b, b_next], 1)
    return v, np.concatenate([walls, floor]).astype(np.uint32)


def _mesh(name, v, f, bsdf, interior=None):
    import mitsuba as mi

    props = mi.Properties()
    props["bsdf"] = bsdf
    if interior is not None:
        props["interior"] = interior
    mesh = mi.Mesh(name, len(v), len(f), props=props, has_vertex_normals=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(np.asarray(f, np.uint32).ravel())
    params.update()
    return mesh


def make_shapes(hf, name: str, *, bsdf: dict | None = None, channel: int | None = None,
                gloss: bool = False) -> dict:
    """Mitsuba shapes of height field ``hf`` in material ``name``: ``{"surface": mesh}``, plus ``"sides"`` for
    the subsurface render of ``channel``.

    A subsurface slab is the height-field surface (the index-matched boundary) over the grey medium of
    ``channel``, closed by walls and a floor that absorb (black diffuse, same interior medium): an infinite
    slab has no sides through which light could enter. ``gloss`` gives the glossy layer's surface alone.
    ``bsdf`` replaces the surface's BSDF (e.g. a polarised scene's); requires a Mitsuba variant to be set.
    """
    import mitsuba as mi

    v, f = hf.vertices(), hf.faces()
    surface_bsdf = mi.load_dict(bsdf or bsdf_dict(name, gloss=gloss))
    med = None if gloss or channel is None else medium_dict(name, channel)
    if MATERIALS[name][0] == "subsurface" and not gloss and channel is None:
        raise ValueError("a subsurface render needs channel= (0, 1, 2) or gloss=True")
    if med is None:
        return {"surface": _mesh("heightfield", v, f, surface_bsdf)}
    medium = mi.load_dict(med)
    va, fs = slab_sides(v, hf.z_mm.shape[0], MATERIALS[name][1]["thickness_mm"])
    black = mi.load_dict({"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))})
    return {"surface": _mesh("heightfield", v, f, surface_bsdf, medium),
            "sides": _mesh("slab_sides", va, fs, black, medium)}


def sensor_dict(hf, *, spp: int, seed: int = 0) -> dict:
    """Orthographic camera looking down −z whose film is exactly the view (one film pixel per pixel)."""
    import mitsuba as mi

    half = 0.5 * hf.view_px * hf.pixel_size_mm
    top = float(hf.z_mm.max()) + 5.0
    to_world = (mi.ScalarTransform4f().look_at(origin=[0, 0, top], target=[0, 0, 0], up=[0, 1, 0])
                @ mi.ScalarTransform4f().scale([half, half, 1.0]))
    return {"type": "orthographic", "to_world": to_world, "near_clip": 0.01, "far_clip": 100.0,
            "film": {"type": "hdrfilm", "width": hf.view_px, "height": hf.view_px, "rfilter": {"type": "box"},
                     "pixel_format": "rgb", "component_format": "float32"},
            "sampler": {"type": "independent", "sample_count": spp, "seed": seed}}


def scene_dict(hf, name: str, light, *, spp: int, shapes: dict | None = None, bsdf: dict | None = None,
               integrator: dict | None = None, emitter: dict | None = None, channel: int | None = None,
               gloss: bool = False) -> dict:
    """Scene of ``hf`` in material ``name`` lit by one directional light toward ``light`` (3-vector).

    ``shapes`` reuses shapes built by :func:`make_shapes` (else built with ``bsdf``, ``channel``, ``gloss``);
    ``integrator``/``emitter`` replace the defaults (e.g. a polarised scene's).
    """
    d = -np.asarray(light, float)
    shapes = shapes if shapes is not None else make_shapes(hf, name, bsdf=bsdf, channel=channel, gloss=gloss)
    return {"type": "scene", "integrator": integrator or integrator_dict(name, gloss=gloss),
            "sensor": sensor_dict(hf, spp=spp), **shapes,
            "light": emitter or {"type": "directional", "direction": d.tolist(), "irradiance": _rgb((np.pi,) * 3)}}
