"""Tests of the Phong, Blinn–Phong, Oren–Nayar and Ward models of napari_skinps.reflectance (thesis §3.1).

Expected values come from the published formulas written out with angles (not vectors) in this file.
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from napari_skinps import reflectance as rf
from napari_skinps import reflectance as rm

NEW_MODELS = ("phong", "blinn_phong", "oren_nayar", "ward", "ward_anisotropic")


def _dir(theta_deg, phi_deg=0.0):
    t, p = np.deg2rad(theta_deg), np.deg2rad(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _random_unit_upper(n, rng):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


Z = np.array([[0.0, 0.0, 1.0]])

# BRDF functions with parameters for which the models are reciprocal (all but Phong / Blinn–Phong)
RECIPROCAL = {
    "oren_nayar_full": (rm.oren_nayar_brdf, dict(albedo=0.7, sigma=0.4)),
    "oren_nayar_qualitative": (rm.oren_nayar_brdf, dict(albedo=0.7, sigma=0.4, variant="qualitative")),
    "ward": (rm.ward_brdf, dict(rho_d=0.3, rho_s=0.2, sigma=0.25)),
    "ward_anisotropic": (rm.ward_anisotropic_brdf, dict(rho_d=0.3, rho_s=0.2, sigma_x=0.1, sigma_y=0.35,
                                                        tangent=(0.6, 0.8, 0.1))),
}


# ------------------------------------------------------------------------------------- known values
def test_phong_known_value():
    """n = z, light 30° on one side, viewer 20° on the other: θs = 10° (eq. 3.11)."""
    out = rm.phong(Z, _dir(30), _dir(20, 180), ambient=0.05, k_d=0.6, k_s=0.3, alpha=20)
    expected = 0.05 + 0.6 * math.cos(math.radians(30)) + 0.3 * math.cos(math.radians(10)) ** 20
    assert out[0] == pytest.approx(expected, rel=1e-12)
    brdf = rm.phong_brdf(Z, _dir(30), _dir(20, 180), ambient=0.05, k_d=0.6, k_s=0.3, alpha=20)
    assert brdf[0] == pytest.approx((expected - 0.05) / (math.pi * math.cos(math.radians(30))), rel=1e-12)


def test_blinn_phong_known_value():
    """Same geometry: the half vector is 5° from the normal (eqs. 3.12–3.14)."""
    out = rm.blinn_phong(Z, _dir(30), _dir(20, 180), ambient=0.05, k_d=0.6, k_s=0.3, alpha=50)
    expected = 0.05 + 0.6 * math.cos(math.radians(30)) + 0.3 * math.cos(math.radians(5)) ** 50
    assert out[0] == pytest.approx(expected, rel=1e-12)


def _oren_nayar_reference(theta_i, theta_r, dphi, rho, sigma, full=True):
    """[ON94] written with angles (radians): π f cos θi."""
    s2 = sigma ** 2
    a, b = max(theta_i, theta_r), min(theta_i, theta_r)
    c1 = 1 - 0.5 * s2 / (s2 + 0.33)
    big_b = 0.45 * s2 / (s2 + 0.09)
    cp = math.cos(dphi)
    if not full:
        return rho * math.cos(theta_i) * (c1 + big_b * max(0.0, cp) * math.sin(a) * math.tan(b))
    c2 = big_b * math.sin(a) if cp >= 0 else big_b * (math.sin(a) - (2 * b / math.pi) ** 3)
    c3 = 0.125 * s2 / (s2 + 0.09) * (4 * a * b / math.pi ** 2) ** 2
    l1 = c1 + cp * c2 * math.tan(b) + (1 - abs(cp)) * c3 * math.tan((a + b) / 2)
    l2 = 0.17 * rho * s2 / (s2 + 0.13) * (1 - cp * (2 * b / math.pi) ** 2)
    return rho * math.cos(theta_i) * (l1 + l2)


@pytest.mark.parametrize("full", [True, False])
@pytest.mark.parametrize("ti, tr, dphi", [(30, 60, 0), (30, 60, 180), (30, 60, 90), (60, 30, 0), (50, 50, 135),
                                          (0, 40, 0), (70, 10, 45)])
def test_oren_nayar_known_values(full, ti, tr, dphi):
    out = rm.oren_nayar(Z, _dir(ti), _dir(tr, dphi), albedo=0.6, sigma=0.4,
                        variant="full" if full else "qualitative")
    expected = _oren_nayar_reference(math.radians(ti), math.radians(tr), math.radians(dphi), 0.6, 0.4, full)
    assert out[0] == pytest.approx(expected, rel=1e-10)


def test_oren_nayar_backscatter_brighter_than_lambert():
    """Retroreflection: viewer at the light (the effect the model exists for, thesis §3.1.3)."""
    light = _dir(60)
    on = rm.oren_nayar(Z, light, light, albedo=1.0, sigma=0.5)[0]
    assert on > 1.2 * rf.lambert(Z, light)[0]


def test_ward_isotropic_known_values():
    rho_d, rho_s, s = 0.3, 0.1, 0.2
    mirror = rm.ward_brdf(Z, _dir(30), _dir(30, 180), rho_d=rho_d, rho_s=rho_s, sigma=s)[0]   # θh = 0
    assert mirror == pytest.approx(rho_d / math.pi + rho_s / (4 * math.pi * s * s * math.cos(math.radians(30))),
                                   rel=1e-12)
    off = rm.ward_brdf(Z, _dir(30), _dir(0), rho_d=rho_d, rho_s=rho_s, sigma=s)[0]            # θh = 15°
    expected = rho_d / math.pi + rho_s * math.exp(-math.tan(math.radians(15)) ** 2 / s ** 2) / (
        4 * math.pi * s * s * math.sqrt(math.cos(math.radians(30))))
    assert off == pytest.approx(expected, rel=1e-12)
    image = rm.ward(Z, _dir(30), _dir(0), rho_d=rho_d, rho_s=rho_s, sigma=s)[0]
    assert image == pytest.approx(math.pi * expected * math.cos(math.radians(30)), rel=1e-12)


def test_ward_anisotropic_known_value():
    """Half vector at θh = 20°, φh = 30° from the tangent; l and v mirror each other about h (eq. 3.26)."""
    h = _dir(20, 30)
    light = _dir(35, -40)
    view = 2 * (light @ h) * h - light
    rho_d, rho_s, sx, sy = 0.2, 0.15, 0.15, 0.4
    out = rm.ward_anisotropic_brdf(Z, light, view, rho_d=rho_d, rho_s=rho_s, sigma_x=sx, sigma_y=sy,
                                   tangent=(1, 0, 0))[0]
    th, ph = math.radians(20), math.radians(30)
    expected = rho_d / math.pi + rho_s / math.sqrt(light[2] * view[2]) * math.exp(
        -math.tan(th) ** 2 * (math.cos(ph) ** 2 / sx ** 2 + math.sin(ph) ** 2 / sy ** 2)) / (4 * math.pi * sx * sy)
    assert out == pytest.approx(expected, rel=1e-10)
    # the tangent rotated by 90° swaps the roles of σx and σy
    swapped = rm.ward_anisotropic_brdf(Z, light, view, rho_d=rho_d, rho_s=rho_s, sigma_x=sy, sigma_y=sx,
                                       tangent=(0, 1, 0))[0]
    assert swapped == pytest.approx(expected, rel=1e-10)


# ------------------------------------------------------------------------------------- reciprocity
@pytest.mark.parametrize("name", sorted(RECIPROCAL))
def test_reciprocity(name):
    func, kw = RECIPROCAL[name]
    rng = np.random.default_rng(11)
    normals = _random_unit_upper(400, rng)
    for _ in range(6):
        l, v = _random_unit_upper(2, rng)
        f_lv, f_vl = func(normals, l, v, **kw), func(normals, v, l, **kw)
        assert np.count_nonzero(f_lv) > 50
        np.testing.assert_allclose(f_lv, f_vl, rtol=1e-10, atol=1e-14)


def test_ward_anisotropic_reciprocity_per_pixel_tangents():
    rng = np.random.default_rng(12)
    normals = _random_unit_upper(300, rng)
    tangents = rng.normal(size=(300, 3))
    kw = dict(rho_s=0.2, sigma_x=0.1, sigma_y=0.3, tangent=tangents)
    l, v = _random_unit_upper(2, rng)
    np.testing.assert_allclose(rm.ward_anisotropic_brdf(normals, l, v, **kw),
                               rm.ward_anisotropic_brdf(normals, v, l, **kw), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("func", [rm.phong_brdf, rm.blinn_phong_brdf])
def test_phong_family_not_reciprocal_by_exactly_the_incidence_cosine(func):
    """The thesis's Phong/Blinn–Phong add the lobe to the image, so f(l,v)(n·l) = f(v,l)(n·v), f(l,v) ≠ f(v,l)."""
    rng = np.random.default_rng(13)
    normals = _random_unit_upper(400, rng)
    l, v = _random_unit_upper(2, rng)
    kw = dict(k_d=0.0, k_s=0.5, alpha=10)
    f_lv, f_vl = func(normals, l, v, **kw), func(normals, v, l, **kw)
    np.testing.assert_allclose(f_lv * (normals @ l), f_vl * (normals @ v), rtol=1e-10, atol=1e-14)
    lit = f_lv > 1e-3
    assert lit.sum() > 20 and not np.allclose(f_lv[lit], f_vl[lit], rtol=1e-3)


# ------------------------------------------------------------------------------------- energy bounds
def _albedo_isotropic(brdf, theta_i_deg, nth=240, nph=480, **kw):
    """Directional albedo ∫ f(l, v) cos θo dω_o (n = z, midpoint rule). Uses only isotropy: the light is
    rotated by −φ instead of the viewer by +φ, so one call per θo row (the view is a single vector)."""
    ti = np.deg2rad(theta_i_deg)
    th = (np.arange(nth) + 0.5) * (np.pi / 2) / nth
    ph = (np.arange(nph) + 0.5) * 2 * np.pi / nph
    lights = np.stack([np.sin(ti) * np.cos(-ph), np.sin(ti) * np.sin(-ph), np.full_like(ph, np.cos(ti))], 1)
    total = sum(brdf(Z, lights, _dir(np.rad2deg(t)), **kw)[:, 0].sum() * np.cos(t) * np.sin(t) for t in th)
    return total * (np.pi / 2 / nth) * (2 * np.pi / nph)


def test_albedo_integrator_on_lambertian_parts():
    for ti in (0, 60):
        assert _albedo_isotropic(rm.phong_brdf, ti, k_d=0.7, k_s=0.0, alpha=1) == pytest.approx(0.7, abs=1e-4)
        assert _albedo_isotropic(rm.oren_nayar_brdf, ti, albedo=0.7, sigma=0.0) == pytest.approx(0.7, abs=1e-4)


@pytest.mark.parametrize("theta_i", [0, 30, 60, 75])
@pytest.mark.parametrize("brdf, kw", [
    (rm.phong_brdf, dict(k_d=0.5, k_s=0.5, alpha=20)),
    (rm.blinn_phong_brdf, dict(k_d=0.5, k_s=0.5, alpha=80)),
    (rm.ward_brdf, dict(rho_d=0.5, rho_s=0.5, sigma=0.05)),
    (rm.ward_brdf, dict(rho_d=0.5, rho_s=0.5, sigma=0.2)),
    (rm.ward_brdf, dict(rho_d=0.0, rho_s=1.0, sigma=0.5)),
    (rm.oren_nayar_brdf, dict(albedo=1.0, sigma=0.5, variant="qualitative")),
], ids=["phong", "blinn_phong", "ward_0.05", "ward_0.2", "ward_0.5", "oren_nayar_qualitative"])
def test_energy_bound(brdf, kw, theta_i):
    albedo = _albedo_isotropic(brdf, theta_i, **kw)
    assert 0.2 < albedo <= 1.0


@pytest.mark.parametrize("sigma", [0.1, 0.3, 0.5, 1.0])
@pytest.mark.parametrize("theta_i", [0, 45, 75, 89])
def test_oren_nayar_full_energy_bound(sigma, theta_i):
    """ρ = 0.8 (skin is darker): albedo ≤ ρ·1.04 < 1 at every incidence."""
    albedo = _albedo_isotropic(rm.oren_nayar_brdf, theta_i, nth=120, nph=240, albedo=0.8, sigma=sigma)
    assert 0.5 < albedo <= 0.8 * 1.04


def test_oren_nayar_full_gains_energy_near_grazing_at_unit_albedo():
    """Documented limitation of the functional approximation: ρ = 1, σ = 0.3 rad, θi = 85° gives ≈ 1.03."""
    albedo = _albedo_isotropic(rm.oren_nayar_brdf, 85, nth=120, nph=240, albedo=1.0, sigma=0.3)
    assert 1.0 < albedo < 1.05


@pytest.mark.parametrize("theta_i", [0, 30, 60])
def test_ward_albedo_follows_cosine(theta_i):
    """[War92] normalisation: a narrow lobe's albedo is ≈ ρs cos θi (Notes of ``ward``)."""
    albedo = _albedo_isotropic(rm.ward_brdf, theta_i, rho_s=1.0, sigma=0.1)
    assert albedo == pytest.approx(math.cos(math.radians(theta_i)), rel=0.04)


@pytest.mark.parametrize("theta_i_deg, phi_deg", [(0, 0), (45, 0), (45, 90), (70, 30)])
def test_ward_anisotropic_energy_bound(theta_i_deg, phi_deg):
    """Outgoing directions passed as "lights", the incidence as "view" (reciprocity, tested above)."""
    th, ph = np.meshgrid((np.arange(240) + 0.5) * (np.pi / 2) / 240, (np.arange(480) + 0.5) * 2 * np.pi / 480,
                         indexing="ij")
    dirs = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    f = rm.ward_anisotropic_brdf(Z, dirs, _dir(theta_i_deg, phi_deg), rho_d=0.4, rho_s=0.6, sigma_x=0.08,
                                 sigma_y=0.3)[:, 0]
    dw = (np.pi / 2 / 240) * (2 * np.pi / 480) * np.sin(th).ravel()
    albedo = np.sum(f * np.cos(th).ravel() * dw)
    assert 0.4 < albedo <= 1.0


# ------------------------------------------------------------------------------------- limits
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("variant", ["full", "qualitative"])
def test_oren_nayar_sigma_zero_is_lambert_exactly(dtype, variant):
    rng = np.random.default_rng(14)
    normals = _random_unit_upper(6 * 7, rng).reshape(6, 7, 3).astype(dtype)
    lights = np.array([[0.3, -0.2, 1.0], [-0.9, 0.1, 0.4], [0.0, 0.0, 1.0]])
    albedo = rng.uniform(0.2, 0.9, size=(6, 7)).astype(dtype)
    on = rm.oren_nayar(normals, lights, albedo=albedo, sigma=0.0, variant=variant)
    lam = rf.lambert(normals, lights, albedo=albedo)
    assert on.dtype == lam.dtype == dtype
    np.testing.assert_array_equal(on, lam)


def test_ward_anisotropic_equal_sigmas_is_isotropic():
    rng = np.random.default_rng(15)
    normals = _random_unit_upper(500, rng)
    lights = _random_unit_upper(4, rng)
    view = _random_unit_upper(1, rng)[0]
    iso = rm.ward(normals, lights, view, rho_d=0.2, rho_s=0.3, sigma=0.17)
    for tangent in ((1, 0, 0), (0.3, -0.5, 0.8), rng.normal(size=(500, 3))):
        aniso = rm.ward_anisotropic(normals, lights, view, rho_d=0.2, rho_s=0.3, sigma_x=0.17, sigma_y=0.17,
                                    tangent=tangent)
        np.testing.assert_allclose(aniso, iso, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("func", [rm.blinn_phong, rm.phong])
def test_phong_family_peak_at_half_vector_normal(func):
    """With k_d = 0 the lobe's maximum over normals is k_s, at n = h (Blinn: cos θh = 1; Phong: R = v)."""
    light, view = _dir(50), _dir(10, 180)
    h = (light + view) / np.linalg.norm(light + view)                  # 20° from z toward +x
    slants = np.deg2rad(np.linspace(-10, 50, 601))
    normals = np.stack([np.sin(slants), 0 * slants, np.cos(slants)], 1)
    val = func(normals, light, view, k_d=0.0, k_s=0.4, alpha=60)
    assert np.rad2deg(slants[np.argmax(val)]) == pytest.approx(20.0, abs=0.1)
    assert func(h, light, view, k_d=0.0, k_s=0.4, alpha=60) == pytest.approx(0.4, rel=1e-12)


def test_phong_without_lobe_is_lambert():
    rng = np.random.default_rng(16)
    normals = _random_unit_upper(200, rng)
    lights = _random_unit_upper(3, rng)
    for func in (rm.phong, rm.blinn_phong):
        np.testing.assert_allclose(func(normals, lights, k_d=0.55, k_s=0.0, alpha=5),
                                   rf.lambert(normals, lights, albedo=0.55), rtol=1e-12, atol=1e-15)


# ------------------------------------------------------------------------------------- back-facing
@pytest.mark.parametrize("name", NEW_MODELS)
def test_back_facing_light_or_view_gives_zero(name):
    model = rf.reflectance_model(name)
    below = [0.6, 0.0, -0.8]
    assert model(Z, below, [0, 0, 1])[0] == 0                       # light below the horizon
    assert model(Z, [0, 0, 1], below)[0] == 0                       # viewer below the horizon
    assert model(np.array([[0.0, 0, -1]]), [0, 0, 1])[0] == 0       # normal facing away from both


def test_phong_ambient_without_direct_light():
    out = rm.phong(Z, [[0.6, 0.0, -0.8], [0, 0, 1]], ambient=0.1, k_d=0.5, k_s=0.2, alpha=10)
    np.testing.assert_allclose(out[:, 0], [0.1, 0.1 + 0.5 + 0.2])
    assert rm.phong(Z, [0, 0, 1], [0.6, 0.0, -0.8], ambient=0.1, k_d=0.5, k_s=0.2, alpha=10)[0] == 0


# ------------------------------------------------------------------------------------- shapes, registry
@pytest.mark.parametrize("name", NEW_MODELS)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_shapes_and_dtype(name, dtype):
    rng = np.random.default_rng(17)
    normals = _random_unit_upper(5 * 7, rng).reshape(5, 7, 3).astype(dtype)
    lights = np.array([[0.2, 0, 1], [0, 0.3, 1], [-0.5, 0.1, 0.8], [0.1, 0.1, 1.0]])
    model = rf.reflectance_model(name)
    out = model(normals, lights)
    assert out.shape == (4, 5, 7) and out.dtype == dtype
    assert np.all(np.isfinite(out)) and np.all(out >= 0) and np.count_nonzero(out) > 0
    single = model(normals, lights[1])
    assert single.shape == (5, 7)
    np.testing.assert_allclose(single, out[1], rtol=1e-6 if dtype == np.float32 else 1e-12)
    brdf = getattr(rm, model.function.__name__ + "_brdf")
    f = brdf(normals, lights, **{k: v for k, v in vars(model.params_type()).items()})
    nl = np.maximum(np.tensordot(lights / np.linalg.norm(lights, axis=1, keepdims=True), normals, ([1], [2])), 0)
    ambient = getattr(model.params_type(), "ambient", 0.0)
    np.testing.assert_allclose(out, np.pi * f * nl + ambient, rtol=1e-5 if dtype == np.float32 else 1e-10,
                               atol=1e-6)


def test_ward_anisotropic_per_pixel_tangent_map():
    rng = np.random.default_rng(18)
    normals = _random_unit_upper(4 * 6, rng).reshape(4, 6, 3)
    angles = rng.uniform(0, np.pi, size=(4, 6))
    tangents = np.stack([np.cos(angles), np.sin(angles), 0 * angles], -1)
    lights = _random_unit_upper(3, rng)
    kw = dict(rho_s=0.3, sigma_x=0.08, sigma_y=0.3)
    out = rm.ward_anisotropic(normals, lights, tangent=tangents, **kw)
    assert out.shape == (3, 4, 6)
    for i, j in [(0, 0), (2, 3), (3, 5)]:
        np.testing.assert_allclose(out[:, i, j], rm.ward_anisotropic(normals[i, j], lights,
                                                                     tangent=tangents[i, j], **kw), rtol=1e-12)


def test_tangent_frame():
    n = np.array([[0, 0, 1.0], [0.6, 0, 0.8], [1.0, 0, 0]])
    x, y = rm.tangent_frame(n, (1, 0, 0))
    np.testing.assert_allclose(np.sum(x * n, -1), 0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(x, axis=-1), 1)
    np.testing.assert_allclose(np.cross(x, y), n, atol=1e-15)        # (x̂, ŷ, n) right-handed
    np.testing.assert_allclose(x[0], [1, 0, 0])
    assert np.all(np.isfinite(x[2]))                                 # tangent parallel to the normal: fallback


def test_registry_entries():
    expected = {"phong": (rm.PhongParams, "diffuse+specular"), "blinn_phong": (rm.BlinnPhongParams,
                "diffuse+specular"), "oren_nayar": (rm.OrenNayarParams, "diffuse"),
                "ward": (rm.WardParams, "diffuse+specular"),
                "ward_anisotropic": (rm.WardAnisotropicParams, "diffuse+specular")}
    rng = np.random.default_rng(19)
    normals = _random_unit_upper(30, rng)
    for name, (ptype, kind) in expected.items():
        model = rf.reflectance_model(name)
        assert model.params_type is ptype and model.kind == kind and "thesis eq" in model.reference
        p = ptype()
        np.testing.assert_array_equal(model(normals, [[0.3, 0, 1]], params=p),
                                      model.function(normals, [[0.3, 0, 1]], **vars(p)))
    with pytest.raises(ValueError, match="ward_anisotropic"):
        rf.reflectance_model("ward-aniso")
    with pytest.raises(TypeError):
        rf.reflectance_model("ward")(normals, [0, 0, 1], params=rm.PhongParams())


@pytest.mark.parametrize("ptype, bad, match", [
    (rm.PhongParams, dict(k_s=-0.1), "k_s must be >= 0"),
    (rm.BlinnPhongParams, dict(alpha=float("nan")), "alpha"),
    (rm.OrenNayarParams, dict(albedo=1.2), "albedo must be >= 0 and <= 1.0"),
    (rm.OrenNayarParams, dict(sigma=-0.1), "sigma"),
    (rm.OrenNayarParams, dict(variant="simple"), "variant must be one of"),
    (rm.WardParams, dict(sigma=0.0), "sigma must be > 0"),
    (rm.WardAnisotropicParams, dict(sigma_y=0.0), "sigma_y"),
    (rm.WardAnisotropicParams, dict(tangent=(0, 0, 0)), "tangent"),
    (rm.WardAnisotropicParams, dict(tangent=(1, 0)), "tangent"),
])
def test_params_validation(ptype, bad, match):
    with pytest.raises(ValueError, match=match):
        ptype(**bad)


def test_function_argument_validation():
    with pytest.raises(ValueError, match="albedo must be in"):
        rm.oren_nayar(Z, [0, 0, 1], albedo=np.array([1.5]), sigma=0.2)
    with pytest.raises(ValueError, match="view_dir must be a single"):
        rm.ward(Z, [0, 0, 1], [[0, 0, 1], [0, 1, 1]], rho_s=0.1, sigma=0.2)
    with pytest.raises(ValueError, match="tangent"):
        rm.ward_anisotropic(Z, [0, 0, 1], rho_s=0.1, sigma_x=0.1, sigma_y=0.2, tangent=(1, 0))
    assert rm.WardAnisotropicParams(tangent=[0, 1, 0]).tangent == (0.0, 1.0, 0.0)   # stored as a tuple


@pytest.mark.parametrize("first", ["reflectance", "reflectance.registry", "reflectance.ward"])
def test_importing_the_package_registers_every_model(first):
    # a fresh interpreter: importing any module of the package (even the registry alone) registers every model
    code = (f"import sys, napari_skinps.{first}; "
            "from napari_skinps.reflectance.registry import REFLECTANCE_MODELS as R; "
            "print(sorted(R))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert set(eval(res.stdout)) == {"lambert", "torrance_sparrow", *NEW_MODELS}  # Qt-free: tests/test_qt_free.py


def test_registry_imports_no_model_module():
    import ast
    from pathlib import Path

    tree = ast.parse(Path(rf.registry.__file__).read_text(encoding="utf-8"))
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert not imported & {"lambert", "torrance_sparrow", "phong", "oren_nayar", "ward"}
