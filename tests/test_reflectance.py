"""Tests of napari_skinps.reflectance: Fresnel, Beckmann, masking, Torrance–Sparrow, Lambert, the registry."""

import numpy as np
import pytest
from scipy import integrate

from napari_skinps import reflectance as rf
from napari_skinps.errors import SkinpsError


def _random_unit_upper(n, rng):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# ------------------------------------------------------------------------------------------ Fresnel
@pytest.mark.parametrize("eta", [1.33, 1.38, 1.5, 2.0])
def test_fresnel_normal_incidence_known_value(eta):
    f0 = ((eta - 1) / (eta + 1)) ** 2
    assert rf.fresnel_normal_incidence(eta) == pytest.approx(f0, rel=1e-12)
    assert rf.fresnel_dielectric(1.0, eta) == pytest.approx(f0, rel=1e-12)
    assert rf.fresnel_schlick(1.0, eta) == pytest.approx(f0, rel=1e-12)
    assert rf.fresnel_dielectric(0.0, eta) == pytest.approx(1.0)   # grazing incidence


def test_fresnel_exact_equals_mean_of_s_and_p():
    eta = rf.SKIN_REFRACTIVE_INDEX
    c = np.linspace(0.01, 1.0, 200)
    sin_t = np.sqrt(1 - c ** 2) / eta
    cos_t = np.sqrt(1 - sin_t ** 2)
    rs = ((c - eta * cos_t) / (c + eta * cos_t)) ** 2
    rp = ((cos_t - eta * c) / (cos_t + eta * c)) ** 2
    np.testing.assert_allclose(rf.fresnel_dielectric(c, eta), 0.5 * (rs + rp), rtol=1e-10, atol=1e-14)


def test_fresnel_monotone_and_bounded():
    c = np.linspace(0, 1, 501)
    f = rf.fresnel_dielectric(c, 1.38)
    assert np.all((f >= 0) & (f <= 1))
    assert np.all(np.diff(f) <= 1e-15)            # decreases from grazing to normal incidence


def test_schlick_close_to_exact():
    c = np.linspace(0, 1, 1001)
    err = np.abs(rf.fresnel_schlick(c, 1.38) - rf.fresnel_dielectric(c, 1.38))
    # skin (η = 1.38): 0.0012 up to 30°, 0.0125 up to 60°, 0.049 near grazing
    assert err[c >= np.cos(np.deg2rad(30))].max() < 0.002
    assert err[c >= np.cos(np.deg2rad(60))].max() < 0.015
    assert err.max() < 0.06


def test_fresnel_total_internal_reflection():
    assert rf.fresnel_dielectric(0.2, 1 / 1.38) == 1.0


# ------------------------------------------------------------------------------------------ Beckmann
@pytest.mark.parametrize("m", [0.1, 0.3, 0.35, 0.45, 0.8])
def test_beckmann_normalised(m):
    """∫ D(α) cos α dω = 2π ∫ D cos α sin α dα = 1 (projected microfacet area = 1)."""
    val, _ = integrate.quad(lambda a: 2 * np.pi * float(rf.beckmann_distribution(np.cos(a), m))
                            * np.cos(a) * np.sin(a), 0, np.pi / 2, limit=200)
    assert val == pytest.approx(1.0, abs=1e-6)


def test_beckmann_values():
    m = 0.35
    assert rf.beckmann_distribution(1.0, m) == pytest.approx(1 / (np.pi * m * m))
    assert rf.beckmann_distribution(-0.5, m) == 0.0
    a = np.deg2rad(30)
    expected = np.exp(-(np.tan(a) / m) ** 2) / (np.pi * m * m * np.cos(a) ** 4)
    assert rf.beckmann_distribution(np.cos(a), m) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError):
        rf.beckmann_distribution(1.0, 0.0)


# ------------------------------------------------------------------------------------------ G
def test_geometric_attenuation_bounds_and_symmetry():
    rng = np.random.default_rng(1)
    n = np.array([0.0, 0.0, 1.0])
    ls, vs = _random_unit_upper(500, rng), _random_unit_upper(500, rng)
    h = (ls + vs) / np.linalg.norm(ls + vs, axis=1, keepdims=True)
    nh, nl, nv, vh = h @ n, ls @ n, vs @ n, np.sum(vs * h, axis=1)
    g = rf.geometric_attenuation(nh, nv, nl, vh)
    assert np.all((g >= 0) & (g <= 1))
    np.testing.assert_allclose(g, rf.geometric_attenuation(nh, nl, nv, vh))
    assert rf.geometric_attenuation(1.0, 1.0, 1.0, 1.0) == 1.0


# ------------------------------------------------------------------------------------------ TS
def test_torrance_sparrow_reciprocity():
    rng = np.random.default_rng(2)
    normals = _random_unit_upper(400, rng)
    for _ in range(5):
        l, v = _random_unit_upper(2, rng)
        f_lv = rf.torrance_sparrow_brdf(normals, l, v, rho_s=0.15, m=0.35)
        f_vl = rf.torrance_sparrow_brdf(normals, v, l, rho_s=0.15, m=0.35)
        assert np.count_nonzero(f_lv) > 50
        np.testing.assert_allclose(f_lv, f_vl, rtol=1e-10, atol=1e-14)


def test_torrance_sparrow_radiance_factor_and_bounds():
    rng = np.random.default_rng(3)
    normals = _random_unit_upper(300, rng)
    lights = np.array([[0.5, 0.2, 0.8], [-0.3, 0.4, 0.6], [0.9, 0.0, -0.1]])
    lights /= np.linalg.norm(lights, axis=1, keepdims=True)
    rfac = rf.torrance_sparrow(normals, lights, rho_s=0.15, m=0.35)
    brdf = rf.torrance_sparrow_brdf(normals, lights, rho_s=0.15, m=0.35)
    nl = lights @ normals.T
    assert rfac.shape == (3, 300)
    assert np.all(rfac >= 0)
    np.testing.assert_allclose(rfac, np.pi * brdf * np.maximum(nl, 0), rtol=1e-10, atol=1e-14)
    assert np.all(rfac[nl <= 0] == 0)                          # light below the facet's horizon
    back = np.array([[0.0, 0.0, -1.0]])                        # normals facing away from the camera
    assert np.all(rf.torrance_sparrow(back, [0, 0, 1], rho_s=0.15, m=0.35) == 0)


@pytest.mark.parametrize("theta_i_deg", [0, 30, 60, 75])
def test_torrance_sparrow_energy_bound(theta_i_deg):
    """With ρs = 1/4 (the Cook–Torrance normalisation) and F → 1 the directional albedo is ≤ 1.

    The outgoing directions are passed as "lights" with the incidence as "view" (reciprocity).
    """
    n = np.array([[0.0, 0.0, 1.0]])
    ti = np.deg2rad(theta_i_deg)
    incidence = np.array([np.sin(ti), 0, np.cos(ti)])
    th, ph = np.meshgrid(np.linspace(0, np.pi / 2, 401)[1:-1], np.linspace(0, 2 * np.pi, 401)[:-1],
                         indexing="ij")
    dirs = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    f = rf.torrance_sparrow_brdf(n, dirs, incidence, rho_s=0.25, m=0.35, eta=1e6)[:, 0]
    dw = (th[1, 0] - th[0, 0]) * (ph[0, 1] - ph[0, 0]) * np.sin(th).ravel()
    albedo = np.sum(f * np.cos(th).ravel() * dw)
    assert 0.3 < albedo <= 1.0


def test_torrance_sparrow_peak_at_half_vector():
    light = np.array([np.sin(np.deg2rad(40)), 0, np.cos(np.deg2rad(40))])
    slants = np.deg2rad(np.linspace(0, 40, 401))
    normals = np.stack([np.sin(slants), 0 * slants, np.cos(slants)], 1)
    val = rf.torrance_sparrow(normals, light, rho_s=0.15, m=0.05)
    assert np.rad2deg(slants[np.argmax(val)]) == pytest.approx(20.0, abs=0.2)


def test_torrance_sparrow_shapes_and_dtype():
    normals = np.zeros((5, 7, 3), np.float32)
    normals[..., 2] = 1
    out = rf.torrance_sparrow(normals, np.array([[0.2, 0, 1], [0, 0.3, 1]]), rho_s=0.1, m=0.3)
    assert out.shape == (2, 5, 7) and out.dtype == np.float32
    assert rf.torrance_sparrow(normals, [0.2, 0, 1], rho_s=0.1, m=0.3).shape == (5, 7)
    with pytest.raises(ValueError):
        rf.torrance_sparrow(normals, [0, 0, 1], rho_s=0.1, m=0.3, fresnel="nope")


# ------------------------------------------------------------------------------------------ Lambert
def test_lambert():
    normals = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 0, -1.0]])
    lights = np.array([[0, 0, 2.0], [np.sin(0.5), 0, np.cos(0.5)]])
    out = rf.lambert(normals, lights, albedo=0.5)
    np.testing.assert_allclose(out, [[0.5, 0, 0], [0.5 * np.cos(0.5), 0.5 * np.sin(0.5), 0]])
    amap = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(rf.lambert(normals, [0, 0, 1], albedo=amap), [0.1, 0, 0])


# ------------------------------------------------------------------------------------------ registry
def test_registry():
    assert {"lambert", "torrance_sparrow"} <= set(rf.REFLECTANCE_MODELS)
    model = rf.reflectance_model("torrance_sparrow")
    assert model.kind == "specular" and model.params_type is rf.TorranceSparrowParams
    normals = _random_unit_upper(20, np.random.default_rng(4))
    p = rf.TorranceSparrowParams(rho_s=0.2, m=0.4)
    np.testing.assert_array_equal(model(normals, [[0.3, 0, 1]], params=p),
                                  rf.torrance_sparrow(normals, [[0.3, 0, 1]], rho_s=0.2, m=0.4))
    assert rf.reflectance_model("lambert")(normals, [0, 0, 1]).shape == (20,)
    with pytest.raises(ValueError, match="torrance_sparrow") as err:
        rf.reflectance_model("phong-typo")
    assert isinstance(err.value, SkinpsError)
    with pytest.raises(TypeError) as err:
        model(normals, [0, 0, 1], params=rf.LambertParams())
    assert isinstance(err.value, rf.ReflectanceError)
    with pytest.raises(rf.ReflectanceError, match="light_dirs must be"):
        rf.lambert(normals, [0, 0])


def test_params_validation():
    assert rf.TorranceSparrowParams().eta == pytest.approx(1.38)
    for bad in (dict(rho_s=-1), dict(m=0), dict(eta=0), dict(fresnel="x")):
        with pytest.raises(ValueError):
            rf.TorranceSparrowParams(**bad)
    with pytest.raises(ValueError):
        rf.LambertParams(albedo=1.5)
