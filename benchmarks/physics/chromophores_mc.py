"""Pigmented-skin scenes from a second skin-colour model (issue 20): radiative transfer by Monte Carlo.

Usage (from the checkout; needs the ``physics`` extra)::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so nice -n 10 python benchmarks/physics/chromophores_mc.py
    # → tests/data/physics/pigmentation/mc-lut-slab.npz (the slab table; reused when present, --lut to redo)
    #   and tests/data/physics/pigmentation/mc-<family>-nominal-<seed>.npz

Why: ``chromophores.py`` makes its skin colour with a two-layer Kubelka–Munk (two-flux) model, and the default
method ``layered`` inverts a two-layer Kubelka–Munk model too (other constants): same model *family*. Here the skin's
remittance comes from light transport itself — Mitsuba 3's volumetric path tracer (``volpath``) in a flat
two-layer slab — with no two-flux or diffusion approximation:

- **epidermis** ``chromophores.EPIDERMIS_MM`` 0.1 mm thick (Meglinski & Matcher 2002), µa = f_m µa_mel +
  (1 − f_m) µa_base (Jacques 1998 melanosome and bloodless-skin baseline), over a **dermis** ``DERMIS_MM`` 20 mm
  thick (optically semi-infinite; a black floor below), µa = f_b µa_blood + (1 − f_b) µa_base (Prahl's
  haemoglobin, 150 g/l, saturation 0.8); the spectra are ``chromophores.py``'s functions (not re-implemented);
- scattering: the reduced scattering of skin µs' = 46 cm⁻¹ (λ/500 nm)^−1.421 (Jacques 2013, Table 2) in both
  layers, with an **isotropic** phase function and µs = µs' (the similarity relation µs' = µs(1 − g); an HG phase
  with g 0.8 would need 5× the scattering events for the same diffuse remittance, beyond this render budget);
- **boundary**: a smooth dielectric, η 1.4 (skin, Tuchin 2007) against air — Fresnel reflection and total internal
  reflection of the escaping light, which Kubelka–Munk ignores; the two layers are index-matched (null interface);
- **illumination**: uniform from the whole sky (Mitsuba ``constant`` emitter, radiance 1), an orthographic camera
  looking straight down, 32² px × 64 spp = 65 536 paths per render, Russian roulette from depth 50 (unbiased);
  a render whose relative standard error exceeds 1 % (the noise is heavy-tailed: rare long paths in the red
  bins, and RGB mode's spectral MIS when the 3 bins' µt differ) is rendered again with more samples (up to
  4096 spp), pooled by sample count (:func:`refine_lut`). The
  image mean is the slab's hemispherical–normal reflectance factor (by reciprocity its albedo for light along the
  normal): the value a white Lambertian surface gives as 1. The specular (delta) reflection of the boundary is not
  seen (PS treats gloss apart); 3 adjacent 10 nm bins per RGB render (Mitsuba's channels: one medium per channel).

Lookup table R(λ, m, b): ``GRID_M`` × ``GRID_B`` = 7 × 7 melanosome and blood fractions (square-root spacing over
the truth maps' range, 0.005–0.17 and 0.003–0.045) × 30 bins, 10 renders per grid point (490 renders). A
pixel's R(λ) is the cubic interpolation of ln R in (√m, √b) (``scipy.interpolate.RegularGridInterpolator``). The
table's own Monte-Carlo noise (standard error of the image mean) and the interpolation error (the same table
built from ``chromophores.km_reflectance`` and compared with it at every pixel: a smooth stand-in for R) are
recorded in the npz meta.

Then everything as in ``chromophores.py`` (its functions, reused): truth maps from this script's own seeds
(held-out geometry seeds 35, 36; maps 105, 106), the bench's height-field mesh with R(λ) as per-pixel texture,
path-traced with interreflection under 4 directional lights at 40°, the dies + Nikon D5100 camera with crosstalk,
shot/read noise, 14 bits; ``nominal`` optics only (a ±20 % skin needs its own table: another 490 renders).

References
----------
S. L. Jacques, "Optical properties of biological tissues: a review", Phys. Med. Biol. 58 (2013) R37–R61.
S. L. Jacques, "Skin optics", Oregon Medical Laser Center News, January 1998.
V. V. Tuchin, "Tissue optics", 2nd ed., SPIE Press (2007): refractive index of skin ~1.4.
W. Jakob, S. Speierer, N. Roussel et al., "Mitsuba 3 renderer" (2022), https://mitsuba-renderer.org (volpath).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import chromophores as km  # noqa: E402
from render import set_variant  # noqa: E402

LUT_PATH = km.PIG_OUT / "mc-lut-slab.npz"
GRID_M = np.linspace(np.sqrt(0.005), np.sqrt(0.17), 7) ** 2
GRID_B = np.linspace(np.sqrt(0.003), np.sqrt(0.045), 7) ** 2
DERMIS_MM, SLAB_HALF_MM, ETA = 20.0, 400.0, 1.4
LUT_PX, LUT_SPP, RR_DEPTH, NOISE_TARGET = 32, 64, 50, 0.01
SCENES = {  # name: (family, geometry seed, maps seed, optics)
    "mc-cheek-nominal-35": ("cheek", 35, 105, "nominal"),
    "mc-forehead-nominal-36": ("forehead", 36, 106, "nominal"),
}


def layer_coefficients(f_mel, f_blood, lam):
    """(µa epidermis, µa dermis, µs') in mm⁻¹ at wavelengths ``lam``, from ``chromophores.py``'s spectra."""
    mua_e = f_mel * km.melanosome_mua(lam) + (1 - f_mel) * km.baseline_mua(lam)
    mua_d = f_blood * km.blood_mua(lam) + (1 - f_blood) * km.baseline_mua(lam)
    return mua_e, mua_d, km.reduced_scattering(lam)


def _medium(name, mua, mus):
    # sigma_t as an RGB "texture" must lie in [0, 1]: carry its maximum in ``scale``.
    st = mua + mus
    return {"type": "homogeneous", "id": name, "scale": float(st.max()),
            "sigma_t": {"type": "rgb", "value": (st / st.max()).tolist()},
            "albedo": {"type": "rgb", "value": (mus / st).tolist()}, "phase": {"type": "isotropic"}}


def _plane(z, exterior, interior, bsdf):
    import mitsuba as mi

    d = {"type": "rectangle", "bsdf": bsdf,  # normal +z: "exterior" above, "interior" below
         "to_world": mi.ScalarTransform4f().translate([0, 0, z]).scale([SLAB_HALF_MM, SLAB_HALF_MM, 1])}
    for key, mid in (("exterior", exterior), ("interior", interior)):
        if mid:
            d[key] = {"type": "ref", "id": mid}
    return d


def slab_scene(mua_e, mua_d, mus) -> dict:
    """The two-layer slab (module docstring) for 3 wavelengths (arrays of 3, mm⁻¹)."""
    import mitsuba as mi

    return {"type": "scene", "integrator": {"type": "volpath", "max_depth": -1, "rr_depth": RR_DEPTH},
            "epi": _medium("epi", mua_e, mus), "der": _medium("der", mua_d, mus),
            "top": _plane(0.0, None, "epi", {"type": "dielectric", "int_ior": ETA, "ext_ior": 1.0}),
            "mid": _plane(-km.EPIDERMIS_MM, "epi", "der", {"type": "null"}),
            "floor": _plane(-km.EPIDERMIS_MM - DERMIS_MM, "der", None,
                            {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0] * 3}}),
            "sensor": {"type": "orthographic",
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": LUT_PX, "height": LUT_PX, "rfilter": {"type": "box"},
                                "pixel_format": "rgb"},
                       "sampler": {"type": "independent", "sample_count": LUT_SPP}},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0] * 3}}}


def _render_unit(i, j, k, spp, seed):
    """Mean and standard error of one slab render: grid point (i, j), bins k..k+2."""
    import mitsuba as mi

    scene = mi.load_dict(slab_scene(*layer_coefficients(GRID_M[i], GRID_B[j], km.BINS_NM[k:k + 3])))
    px = np.asarray(mi.render(scene, spp=int(spp), seed=int(seed)), np.float64)[..., :3].reshape(-1, 3)
    return px.mean(0), px.std(0) / np.sqrt(len(px))


def render_lut(variant: str) -> dict:
    """R and its standard error, (len(GRID_M), len(GRID_B), bins), one render per grid point and 3 bins; then
    :func:`refine_lut`."""
    import mitsuba as mi

    shape = (len(GRID_M), len(GRID_B), len(km.BINS_NM))
    r, se = np.zeros(shape), np.zeros(shape)
    t0 = time.perf_counter()
    for i in range(len(GRID_M)):
        for j in range(len(GRID_B)):
            for k in range(0, len(km.BINS_NM), 3):
                r[i, j, k:k + 3], se[i, j, k:k + 3] = _render_unit(i, j, k, LUT_SPP, 10000 * i + 100 * j + k)
            print(f"m {GRID_M[i]:.4f} b {GRID_B[j]:.4f}: R {r[i, j, ::6].round(3)}  {time.perf_counter() - t0:.0f} s",
                  flush=True)
    meta = {"grid_melanin": GRID_M.tolist(), "grid_blood": GRID_B.tolist(), "wavelength_bins_nm": km.BINS_NM.tolist(),
            "px": LUT_PX, "spp": LUT_SPP, "rr_depth": RR_DEPTH, "eta": ETA, "dermis_mm": DERMIS_MM,
            "epidermis_mm": km.EPIDERMIS_MM, "phase": "isotropic, mus = mus'", "variant": variant,
            "mitsuba_version": mi.__version__, "render_seconds": round(time.perf_counter() - t0, 1)}
    return refine_lut({"reflectance": r, "standard_error": se, "meta": meta})


def refine_lut(lut: dict, target=NOISE_TARGET) -> dict:
    """Render again, with more samples, every (grid point, 3 bins) whose relative standard error exceeds
    ``target`` (Monte-Carlo noise is heavy-tailed in the long red paths), pooling the estimates by sample count;
    writes the table."""
    r, se, meta = lut["reflectance"], lut["standard_error"], lut["meta"]
    spp = np.asarray(meta.get("spp_per_unit", np.full(r.shape[:2] + (r.shape[2] // 3,), LUT_SPP).tolist()), float)
    t0 = time.perf_counter()
    for _ in range(3):
        todo = np.argwhere((se / r).reshape(spp.shape + (3,)).max(-1) > target)
        print(f"{len(todo)} renders above {target:.0%}", flush=True)
        for i, j, u in todo:
            k, q = 3 * u, float((se[i, j, 3 * u:3 * u + 3] / r[i, j, 3 * u:3 * u + 3]).max())
            n = int(min(4096, np.ceil(spp[i, j, u] * ((1.3 * q / target) ** 2 - 1) / 16) * 16))
            m2, s2 = _render_unit(i, j, k, n, 7 + 10000 * i + 100 * j + k + int(spp[i, j, u]))
            n1, sl = spp[i, j, u], slice(k, k + 3)
            r[i, j, sl], se[i, j, sl] = ((n1 * r[i, j, sl] + n * m2) / (n1 + n),
                                         np.hypot(n1 * se[i, j, sl], n * s2) / (n1 + n))
            spp[i, j, u] = n1 + n
    meta.update(spp_per_unit=spp.astype(int).tolist(), max_relative_se=float((se / r).max()),
                refine_seconds=round(time.perf_counter() - t0 + meta.get("refine_seconds", 0.0), 1))
    np.savez_compressed(LUT_PATH, reflectance=r.astype(np.float32), standard_error=se.astype(np.float32),
                        meta=json.dumps(meta))
    return lut


def load_lut() -> dict:
    with np.load(LUT_PATH, allow_pickle=False) as z:
        return {"reflectance": z["reflectance"].astype(np.float64),
                "standard_error": z["standard_error"].astype(np.float64), "meta": json.loads(str(z["meta"]))}


def interpolator(table):
    """f(m, b) → (..., bins): cubic interpolation of ln ``table`` (grid × grid × bins) in (√m, √b)."""
    from scipy.interpolate import RegularGridInterpolator

    g = RegularGridInterpolator((np.sqrt(GRID_M), np.sqrt(GRID_B)), np.log(table), method="cubic",
                                bounds_error=False, fill_value=None)

    def f(f_mel, f_blood):
        pts = np.stack([np.sqrt(np.clip(f_mel, GRID_M[0], GRID_M[-1])),
                        np.sqrt(np.clip(f_blood, GRID_B[0], GRID_B[-1]))], -1)
        return np.exp(g(pts.reshape(-1, 2))).reshape(np.shape(f_mel) + (table.shape[-1],))
    return f


def interpolation_error(f_mel, f_blood) -> float:
    """Max relative error of the table's interpolation at these fractions, with Kubelka–Munk as a stand-in R."""
    mm, bb = np.meshgrid(GRID_M, GRID_B, indexing="ij")
    approx = interpolator(km.km_reflectance(mm, bb, km.BINS_NM))(f_mel, f_blood)
    exact = km.km_reflectance(np.clip(f_mel, GRID_M[0], GRID_M[-1]), np.clip(f_blood, GRID_B[0], GRID_B[-1]),
                              km.BINS_NM)
    return float(np.abs(approx / exact - 1).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help=f"scenes (default all): {', '.join(SCENES)}")
    ap.add_argument("--lut", action="store_true", help="render the slab table again even if it exists")
    ap.add_argument("--variant", default=None)
    a = ap.parse_args(argv)
    variant = set_variant(a.variant)
    lut = render_lut(variant) if a.lut or not LUT_PATH.exists() else load_lut()
    f = interpolator(lut["reflectance"])
    for name in a.names or SCENES:
        def reflectance(mel, blood, lam, optics, _f=f):
            if optics != "nominal":
                raise SystemExit("the slab table is rendered for the nominal optics only")
            err = interpolation_error(mel, blood)
            print(f"{name}: interpolation error (Kubelka-Munk stand-in) max {err:.2%}", flush=True)
            reflectance.meta = {"interpolation_max_relative_error_km_standin": round(err, 5)}
            return _f(mel, blood)
        km.render_scene(name, variant, scenes=SCENES, reflectance=reflectance, material="mc_skin_",
                        kind="Monte-Carlo (volpath) two-layer slab pigmented skin (issue 20)",
                        extra_meta=lambda: {
                            **reflectance.meta, "lut": lut["meta"], "phase": "isotropic, mus = mus'", "eta": ETA,
                            "source": "benchmarks/physics/chromophores_mc.py (module docstring: model, citations)"})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
