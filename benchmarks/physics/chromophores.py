"""Pigmented-skin scenes of the physics bench (issue 20): an independent skin-colour model, rendered by Mitsuba 3.

Usage (from the checkout; needs the ``physics`` extra)::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so nice -n 10 python benchmarks/physics/chromophores.py
    # → tests/data/physics/pigmentation/<name>.npz (a sub-folder: not in validation.bench.bench_scenes)

Why: the pigmentation stage inverts a Beer–Lambert model (OD = −ln ρ linear in the concentrations) and our own
renderer's albedo *is* a Beer–Lambert model, so targets met there prove little. Here every step differs:

Colour model — two-layer Kubelka–Munk skin, per wavelength (30 bins of 10 nm, 400–700 nm):

- epidermis (melanin), thickness ``EPIDERMIS_MM`` 0.1 mm (stratum corneum 20 µm + living epidermis 80 µm,
  Meglinski & Matcher 2002), over a semi-infinite dermis (blood);
- absorption µa per layer: ``f_m µa_mel + (1 − f_m) µa_base`` and ``f_b µa_blood + (1 − f_b) µa_base`` with the
  published data (melanosome µa = 6.6·10¹¹ λ^−3.33 cm⁻¹ and the baseline of bloodless skin, Jacques 1998; Prahl's
  haemoglobin ε table, reused from ``napari_skinps.pigmentation.spectra.PRAHL_HB``, 150 g/l), oxygen saturation
  ``SATURATION`` 0.8 (our method's model assumes 0.75);
- reduced scattering of skin µs'(λ) = a (λ / 500 nm)^−b, a = 46.0 cm⁻¹, b = 1.421 (Jacques 2013, Table 2, "skin");
- Kubelka–Munk coefficients from the transport ones in the diffusion limit, K = 2 µa, S = ¾ µs' (Star,
  Marijnissen & van Gemert 1988, who add −¼ µa to S: that turns S negative in a melanin-rich epidermis near
  400 nm, so it is left out); a layer of thickness d: a = 1 + K/S, b = √(a² − 1),
  R = sinh(bSd) / (a sinh(bSd) + b cosh(bSd)), T = b / (a sinh(bSd) + b cosh(bSd)); semi-infinite dermis R∞ = a − b; the layers combined by Kubelka's
  formula R = R_e + T_e² R_d / (1 − R_e R_d) (Kubelka 1948, 1954). R(λ) is the surface's Lambertian albedo.

Truth maps (this script's own generator and seeds, not ``synthetic.chromophores.chromophore_maps``): melanosome
fraction f_m = 0.035 · exp(0.35 · smooth field) + 25 freckles/nevi (Gaussian spots, r 0.1–0.3 mm, +0.02–0.08);
blood fraction f_b = 0.012 · exp(0.35 · smooth field) + 15 erythema patches (Gaussian, r 0.3–0.8 mm,
+0.004–0.015). Smooth fields: white noise low-passed with σ 0.3 mm (melanin) and 0.4 mm (blood), unit SD; short
correlation lengths so that the two maps' sample correlation over the view stays small (|r| ≤ 0.065 on the
committed seeds).

Renderer: Mitsuba 3 (``llvm_ad_rgb``), the bench's height-field mesh (:mod:`geometry`, its exact truth) with
per-vertex texture coordinates and a per-pixel bitmap texture of R(λ) (nearest filter: a camera pixel sees one
texel), orthographic camera, 4 directional lights at slant 40° (:mod:`scenes`), ``path`` with ``max_depth`` 12
(interreflection on). Mitsuba's RGB channels are independent for a diffuse BSDF under white light, so one render
carries 3 wavelength bins: 10 renders per light.

Camera: the rig's three dies lit together (dominant wavelengths 625 / 523 / 462 nm, ``spectra.
LED_WAVELENGTH_NM``; FWHM 20 / 30 / 25 nm, equal power) with Ohno's LED spectral model S(λ) = (g + 2g⁵)/3,
g = exp(−((λ − λ0)/w)²) (Ohno 2005), seen by the measured RGB sensitivities of a Nikon D5100 (Darrodi et al.
2015, NPL; ``colour.MSDS_CAMERA_SENSITIVITIES``): crosstalk — on a white target the camera's red channel takes
18 % of its signal from the green and blue dies, green 30 % from the blue and red ones, blue 23 % from the green
one. Channel c = Σ_b w_cb L_b / Σ_b w_cb (white-balanced on a white Lambertian target). Noise after rendering:
shot noise (full well ``FULL_WELL_E`` 20 000 e⁻ at radiance 1), read noise 10 e⁻ RMS, 14-bit quantisation.

Scenes (``SCENES``; held-out geometry seeds 31–34, map seeds 101–104): ``nominal`` optics, and ``perturbed``:
melanin's µa multiplied by a ramp 0.8 → 1.2 from 400 to 700 nm and blood's by 1.2 → 0.8 (per band ±20 %: a
uniform factor would only rescale a concentration, not change the vectors).

npz (bench format, :func:`render.write_scene`) plus ``melanin_fraction``, ``blood_fraction`` (H, W) float16 truth
and ``albedo_rgb`` (H, W, 3) float16: the camera-RGB albedo without interreflection (Σ_b w_cb R_b / Σ_b w_cb).

References
----------
S. L. Jacques, "Optical properties of biological tissues: a review", Phys. Med. Biol. 58 (2013) R37–R61.
S. L. Jacques, "Skin optics", Oregon Medical Laser Center News, January 1998.
I. V. Meglinski, S. J. Matcher, "Quantitative assessment of skin layers absorption and skin reflectance spectra
simulation in the visible and near-infrared spectral regions", Physiol. Meas. 23 (2002) 741–753.
W. M. Star, J. P. A. Marijnissen, M. J. C. van Gemert, "Light dosimetry in optical phantoms and in tissues: I.
Multiple flux and transport theory", Phys. Med. Biol. 33 (1988) 437–454.
P. Kubelka, "New contributions to the optics of intensely light-scattering materials. Part I", J. Opt. Soc. Am.
38 (1948) 448–457; "Part II: Nonhomogeneous layers", J. Opt. Soc. Am. 44 (1954) 330–335.
Y. Ohno, "Spectral design considerations for white LED color rendering", Opt. Eng. 44(11) (2005) 111302.
M. M. Darrodi, G. Finlayson, T. Goodman, M. Mackiewicz, "Reference data set for camera spectral sensitivity
estimation", J. Opt. Soc. Am. A 32(3) (2015) 381–391.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometry import make_heightfield  # noqa: E402
from render import OUT, set_variant, write_scene  # noqa: E402
from scenes import light_dirs, sensor_dict  # noqa: E402

PIG_OUT = OUT / "pigmentation"
BIN_NM = 10.0
BINS_NM = np.arange(405.0, 700.0, BIN_NM)          # 30 bin centres: 3 per render
FINE_NM = np.arange(400.0, 700.0, 1.0) + 0.5       # 1 nm grid the band weights are integrated on
EPIDERMIS_MM = 0.1
SATURATION = 0.8
MUS_A_PER_MM, MUS_B = 4.60, 1.421                  # Jacques 2013 Table 2, skin: 46.0 cm⁻¹, b 1.421
FULL_WELL_E, READ_NOISE_E, ADC_BITS = 20000.0, 10.0, 14
SLANT_DEG, N_LIGHTS, SPP, MAX_DEPTH = 40.0, 4, 128, 12
SCENES = {  # name: (family, geometry seed, maps seed, optics)
    "pig-cross-nominal-31": ("cross", 31, 101, "nominal"),
    "pig-cheek-nominal-32": ("cheek", 32, 102, "nominal"),
    "pig-forehead-perturbed-33": ("forehead", 33, 103, "perturbed"),
    "pig-cross-perturbed-34": ("cross", 34, 104, "perturbed"),
}


# ---- spectra (published data; the model functions are this script's own) ------------------------------------
def melanosome_mua(lam):
    """mm⁻¹, Jacques 1998: 6.6·10¹¹ λ^−3.33 cm⁻¹."""
    return 6.6e11 * lam ** -3.33 / 10.0


def baseline_mua(lam):
    """mm⁻¹, Jacques 1998: bloodless skin 0.244 + 85.3 exp(−(λ − 154)/66.2) cm⁻¹."""
    return (0.244 + 85.3 * np.exp(-(lam - 154.0) / 66.2)) / 10.0


def blood_mua(lam, saturation=SATURATION):
    """mm⁻¹: Prahl's molar extinction (cm⁻¹/M, decadic), 150 g/l haemoglobin of 64 500 g/mol."""
    from napari_skinps.pigmentation.spectra import PRAHL_HB

    t = PRAHL_HB
    lo = np.interp(lam, t[:, 0], np.log(t[:, 1]))  # constant beyond 420–680 nm (the dies emit ~nothing there)
    de = np.interp(lam, t[:, 0], np.log(t[:, 2]))
    eps = saturation * np.exp(lo) + (1 - saturation) * np.exp(de)
    return 2.303 * eps * 150.0 / 64500.0 / 10.0


def reduced_scattering(lam):
    return MUS_A_PER_MM * (lam / 500.0) ** -MUS_B


def optics_factors(lam, optics: str):
    """(melanin factor, blood factor) per wavelength: 1, or the ±20 % spectral ramps of the perturbed skin."""
    if optics == "nominal":
        return np.ones_like(lam), np.ones_like(lam)
    t = (lam - 400.0) / 300.0
    return 0.8 + 0.4 * t, 1.2 - 0.4 * t


def km_reflectance(f_mel, f_blood, lam, optics="nominal"):
    """Two-layer Kubelka–Munk diffuse reflectance (module docstring) of per-pixel fractions, (..., len(lam))."""
    fm, fb = np.asarray(f_mel)[..., None], np.asarray(f_blood)[..., None]
    km, kb = optics_factors(lam, optics)
    mua_e = fm * melanosome_mua(lam) * km + (1 - fm) * baseline_mua(lam)
    mua_d = fb * blood_mua(lam) * kb + (1 - fb) * baseline_mua(lam)
    mus = reduced_scattering(lam)

    def ab(mua):
        k, s = 2.0 * mua, 0.75 * mus
        a = 1.0 + k / s
        return a, np.sqrt(a * a - 1.0), s

    a, b, s = ab(mua_e)
    bsd = b * s * EPIDERMIS_MM
    den = a * np.sinh(bsd) + b * np.cosh(bsd)
    r_e, t_e = np.sinh(bsd) / den, b / den
    a_d, b_d, _ = ab(mua_d)
    r_d = a_d - b_d
    return r_e + t_e ** 2 * r_d / (1.0 - r_e * r_d)


def led_emission(lam):
    """(3, len(lam)) Ohno 2005 spectra of the red, green, blue dies, each summing to 1 on the 1 nm grid."""
    from napari_skinps.pigmentation.spectra import LED_FWHM_NM, LED_WAVELENGTH_NM

    half = brentq(lambda g: (g + 2 * g ** 5) / 3 - 0.5, 0.01, 0.99)  # g at half maximum
    out = []
    for ch in ("red", "green", "blue"):
        w = 0.5 * LED_FWHM_NM[ch] / np.sqrt(-np.log(half))
        g = np.exp(-((lam - LED_WAVELENGTH_NM[ch]) / w) ** 2)
        s = (g + 2 * g ** 5) / 3
        out.append(s / s.sum())
    return np.array(out)


def camera_sensitivity(lam):
    """(3, len(lam)) Nikon D5100 red, green, blue (NPL, Darrodi et al. 2015)."""
    import colour

    s = colour.MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"]
    return np.array([np.interp(lam, s.wavelengths, s.values[:, i]) for i in range(3)])


def band_weights():
    """(3 channels, n bins) weights w_cb = Σ_{λ in bin} E(λ) S_c(λ), rows summing to 1; and the crosstalk: the
    share of each channel's signal (white target) from each die, (channel, die)."""
    e, s = led_emission(FINE_NM), camera_sensitivity(FINE_NM)
    per = (e.sum(0)[None] * s)                                   # (3, fine)
    idx = np.clip(((FINE_NM - 400.0) // BIN_NM).astype(int), 0, len(BINS_NM) - 1)
    w = np.stack([np.bincount(idx, per[c], len(BINS_NM)) for c in range(3)])
    share = s @ e.T                                              # (channel, die)
    return w / w.sum(1, keepdims=True), share / share.sum(1, keepdims=True)


# ---- truth maps -----------------------------------------------------------------------------------------------
def _smooth(rng, shape, sigma_px):
    f = ndimage.gaussian_filter(rng.standard_normal(shape), sigma_px, mode="wrap")
    return (f - f.mean()) / f.std()


def _spots(rng, shape, ps, n, radius_mm, amp):
    yy, xx = np.mgrid[:shape[0], :shape[1]] * ps
    out = np.zeros(shape)
    for _ in range(n):
        cy, cx = rng.uniform(0, shape[0] * ps), rng.uniform(0, shape[1] * ps)
        r, a = rng.uniform(*radius_mm), rng.uniform(*amp)
        out += a * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
    return out


def truth_maps(shape, ps, seed):
    """Melanosome and blood volume fractions on ``shape`` pixels of ``ps`` mm (module docstring)."""
    rm, rb = np.random.default_rng([seed, 1]), np.random.default_rng([seed, 2])
    mel = 0.035 * np.exp(0.35 * _smooth(rm, shape, 0.3 / ps)) + _spots(rm, shape, ps, 25, (0.1, 0.3), (0.02, 0.08))
    blood = 0.012 * np.exp(0.35 * _smooth(rb, shape, 0.4 / ps)) + _spots(rb, shape, ps, 15, (0.3, 0.8),
                                                                          (0.004, 0.015))
    return mel, blood


# ---- rendering ------------------------------------------------------------------------------------------------
def textured_mesh(hf, texture):
    """The height-field mesh of ``hf`` with texture coordinates mapping texel (i, j) onto pixel (i, j) of the
    full grid (view + margins, row 0 at the top), diffuse with the (rows, cols, 3) ``texture`` as reflectance."""
    import mitsuba as mi

    v, f = hf.vertices(), hf.faces()
    half = 0.5 * (hf.z_mm.shape[0] - 1) * hf.step_mm
    uv = np.stack([(v[:, 0] + half) / (2 * half), (half - v[:, 1]) / (2 * half)], 1)  # Mitsuba's v runs down
    bsdf = mi.load_dict({"type": "diffuse", "reflectance": {
        "type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(texture, np.float32)), "raw": True,
        "filter_type": "nearest", "wrap_mode": "clamp"}})
    props = mi.Properties()
    props["bsdf"] = bsdf
    mesh = mi.Mesh("heightfield", len(v), len(f), props=props, has_vertex_normals=False, has_vertex_texcoords=True)
    p = mi.traverse(mesh)
    p["vertex_positions"] = mi.Float(v.astype(np.float32).ravel())
    p["faces"] = mi.UInt32(f.astype(np.uint32).ravel())
    p["vertex_texcoords"] = mi.Float(uv.astype(np.float32).ravel())
    p.update()
    return mesh


def render_bins(hf, reflectance, lights, seed0):
    """(L, H, W, n bins) radiance: 3 bins per render (Mitsuba's RGB channels), interreflection on."""
    import mitsuba as mi

    nb = reflectance.shape[-1]
    out = np.zeros((len(lights), hf.view_px, hf.view_px, nb), np.float32)
    seeds = []
    for j in range(0, nb, 3):
        tex = np.zeros(reflectance.shape[:2] + (3,), np.float32)
        tex[..., :min(3, nb - j)] = reflectance[..., j:j + 3]
        mesh = textured_mesh(hf, tex)
        for k, light in enumerate(lights):
            s = seed0 + 100 * k + j
            scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": MAX_DEPTH,
                                                                  "rr_depth": 64},
                                  "sensor": sensor_dict(hf, spp=SPP), "surface": mesh,
                                  "light": {"type": "directional", "direction": (-np.asarray(light)).tolist(),
                                            "irradiance": {"type": "rgb", "value": [float(np.pi)] * 3}}})
            img = np.asarray(mi.render(scene, spp=SPP, seed=s), np.float32)[..., :3]
            out[k, ..., j:j + 3] = img[..., :min(3, nb - j)]
            seeds.append(s)
    return out, seeds


def camera(radiance_bins, weights, rng):
    """Camera RGB (L, H, W, 3) from bin radiances: band weights, then shot + read noise and 14-bit quantisation."""
    rgb = radiance_bins @ weights.T
    e = rng.poisson(np.clip(rgb, 0, None) * FULL_WELL_E) + rng.normal(0.0, READ_NOISE_E, rgb.shape)
    levels = 2 ** ADC_BITS - 1
    return (np.clip(np.round(e / FULL_WELL_E * levels), 0, levels) / levels).astype(np.float32)


def render_scene(name: str, variant: str, *, scenes=SCENES, reflectance=km_reflectance, material="km_skin_",
                 kind="kubelka-munk pigmented skin (issue 20)", extra_meta=None) -> Path:
    """Render scene ``name`` of ``scenes`` with the skin colour ``reflectance(mel, blood, bins, optics)``;
    ``extra_meta()`` adds to (overrides) the meta. ``chromophores_mc.py`` passes its Monte-Carlo slab table."""
    import mitsuba as mi

    family, gseed, mseed, optics = scenes[name]
    hf = make_heightfield(family, gseed)
    full = hf.view_px + 2 * hf.margin_px
    mel, blood = truth_maps((full, full), hf.pixel_size_mm, mseed)
    refl = reflectance(mel, blood, BINS_NM, optics)                          # (full, full, bins)
    weights, crosstalk = band_weights()
    lights = light_dirs(N_LIGHTS, SLANT_DEG)
    t0 = time.perf_counter()
    bins, seeds = render_bins(hf, refl, lights, 1000 * gseed)
    seconds = time.perf_counter() - t0
    images = camera(bins, weights, np.random.default_rng([mseed, 7]))
    m = hf.margin_px
    view = (slice(m, m + hf.view_px),) * 2
    meta = {"material": material + optics, "kind": kind, "optics": optics,
            "maps_seed": mseed, "n_lights": N_LIGHTS, "light_slant_deg": SLANT_DEG,
            "light_azimuths_deg": (45.0 + 360.0 * np.arange(N_LIGHTS) / N_LIGHTS).tolist(), "spp": SPP,
            "max_depth": MAX_DEPTH, "seed": gseed, "render_seeds": seeds, "split": "test",
            "wavelength_bins_nm": BINS_NM.tolist(), "bin_width_nm": BIN_NM, "epidermis_mm": EPIDERMIS_MM,
            "oxygen_saturation": SATURATION, "reduced_scattering": f"{MUS_A_PER_MM} mm^-1 (lambda/500)^-{MUS_B}",
            "camera": "Nikon D5100 (NPL) sensitivities, dies 625/523/462 nm Ohno 2005 FWHM 20/30/25, white-balanced",
            "crosstalk_channel_by_die": np.round(crosstalk, 4).tolist(),
            "noise": {"full_well_e": FULL_WELL_E, "read_noise_e": READ_NOISE_E, "adc_bits": ADC_BITS,
                      "seed": [mseed, 7]},
            "mitsuba_version": mi.__version__, "variant": variant, "render_seconds": round(seconds, 1),
            "source": "benchmarks/physics/chromophores.py (module docstring: model, citations)",
            **(extra_meta() if extra_meta else {})}
    path = write_scene(PIG_OUT / f"{name}.npz", hf, images, lights, meta)
    albedo = refl[view] @ weights.T
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    np.savez_compressed(path, **d, melanin_fraction=mel[view].astype(np.float16),
                        blood_fraction=blood[view].astype(np.float16), albedo_rgb=albedo.astype(np.float16))
    print(f"{path.name}: {path.stat().st_size / 1e6:.2f} MB with the truth maps", flush=True)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help=f"scenes (default all): {', '.join(SCENES)}")
    ap.add_argument("--variant", default=None)
    a = ap.parse_args(argv)
    variant = set_variant(a.variant)
    for name in a.names or SCENES:
        render_scene(name, variant)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
