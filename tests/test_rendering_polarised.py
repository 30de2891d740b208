"""Polarised renders: depolarised diffuse light, Fresnel s/p split of the single surface reflection."""

import numpy as np
import pytest

from napari_skinps.reflectance import TorranceSparrowParams, fresnel_dielectric
from napari_skinps.synthetic.rendering import light_ring, render_height_field
from napari_skinps.synthetic.errors import SyntheticError
from napari_skinps.synthetic.rendering_polarised import render_polarised, specular_polarisation
from polarisation_truth import fresnel_rs_rp


def _bumps(n=64, ps=0.05):
    y, x = np.mgrid[0:n, 0:n] * ps
    return (0.05 * np.sin(2 * np.pi * x / 1.2) * np.cos(2 * np.pi * y / 0.9)).astype(np.float32)


def test_normal_incidence_keeps_polarisation():
    f_par, f_cr = specular_polarisation([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose([f_par[0], f_cr[0]], [1.0, 0.0], atol=1e-12)


def test_s_and_p_lights_match_fresnel_and_do_not_leak():
    slant = np.deg2rad(40.0)
    L = light_ring(4, 40.0, 0.0)  # azimuths 0, 90, 180, 270; axis y: s-polarised at 0/180, p at 90/270
    f_par, f_cr = specular_polarisation(L, eta=1.38, polariser_axis=(0, 1, 0))
    rs, rp = fresnel_rs_rp(slant / 2, 1.38)
    F = fresnel_dielectric(np.cos(slant / 2), 1.38)
    np.testing.assert_allclose(F, (rs + rp) / 2, rtol=1e-9)
    np.testing.assert_allclose(f_par, [rs / F, rp / F, rs / F, rp / F], rtol=1e-9)
    np.testing.assert_allclose(f_cr, 0, atol=1e-12)


@pytest.mark.parametrize("eta", [1.38, 1.5])
def test_brewster_angle_reflects_no_p_light(eta):
    """Light and view 2·arctan(η) apart: the facet sees the Brewster angle, where R_p = 0 and F = R_s / 2."""
    phase = 2 * np.arctan(eta)
    L = [[np.sin(phase), 0.0, np.cos(phase)]]                   # plane of incidence x–z
    p_par, p_cr = specular_polarisation(L, eta=eta, polariser_axis=(1, 0, 0))     # polariser in that plane
    assert p_par[0] + p_cr[0] == pytest.approx(0.0, abs=1e-12)
    s_par, s_cr = specular_polarisation(L, eta=eta, polariser_axis=(0, 1, 0))     # perpendicular to it
    assert s_par[0] == pytest.approx(2.0, rel=1e-9) and s_cr[0] == pytest.approx(0.0, abs=1e-12)
    # slightly off Brewster, p light comes back: R_p / F from the textbook formulas
    L = [[np.sin(phase - 0.2), 0.0, np.cos(phase - 0.2)]]
    rs, rp = fresnel_rs_rp(phase / 2 - 0.1, eta)
    assert sum(specular_polarisation(L, eta=eta, polariser_axis=(1, 0, 0)))[0] == pytest.approx(
        2 * rp / (rs + rp), rel=1e-9)


def test_diagonal_light_leaks_and_averages_to_unpolarised():
    L = light_ring(1, 50.0, 45.0)
    f_par, f_cr = specular_polarisation(L)
    assert f_cr[0] > 1e-3
    # incident polarisation turned evenly in the plane perpendicular to the light: the mean total reflectance
    # (f_par + f_cr = (R_s cos²ψ + R_p sin²ψ)/F) is the unpolarised one
    s = np.cross(L[0], [0, 0, 1.0])
    s /= np.linalg.norm(s)
    p = np.cross(s, L[0])
    tot = [sum(specular_polarisation(L, polariser_axis=np.cos(a) * s + np.sin(a) * p)) for a in
           np.linspace(0, np.pi, 180, endpoint=False)]
    assert abs(np.mean(tot) - 1.0) < 1e-9


def test_components_split_as_documented():
    h = _bumps()
    L = light_ring(4, 40.0, 45.0)
    ts = TorranceSparrowParams(rho_s=0.3, m=0.3)
    r = render_polarised(h, pixel_size_mm=0.05, light_dirs=L, specular=ts, noise=False, bit_depth=None)
    acq = r.acquisition
    assert acq.polariser == ("parallel",) * 4 + ("crossed",) * 4 and acq.n_lights == 8
    base = dict(pixel_size_mm=0.05, light_dirs=L, noise=False, bit_depth=None)
    diffuse = render_height_field(h, specular=False, **base).images
    np.testing.assert_allclose(r.diffuse, diffuse, rtol=1e-6)
    ts_img = render_height_field(h, albedo={c: 0.0 for c in acq.channels}, specular=ts, **base).images
    f_par, f_cr = specular_polarisation(L, eta=ts.eta)
    np.testing.assert_allclose(acq.images[:4], f_par[:, None, None, None] * ts_img + diffuse / 2, rtol=1e-5,
                               atol=1e-7)
    np.testing.assert_allclose(acq.images[4:], f_cr[:, None, None, None] * ts_img + diffuse / 2, rtol=1e-5,
                               atol=1e-7)
    np.testing.assert_allclose(acq.ground_truth.height_mm, h)


def test_noise_is_seeded_and_quantised():
    h = _bumps(32)
    a = render_polarised(h, pixel_size_mm=0.05, light_dirs=light_ring(4), seed=7).acquisition
    b = render_polarised(h, pixel_size_mm=0.05, light_dirs=light_ring(4), seed=7).acquisition
    c = render_polarised(h, pixel_size_mm=0.05, light_dirs=light_ring(4), seed=8).acquisition
    assert a.images.dtype == np.uint8 and np.array_equal(a.images, b.images)
    assert not np.array_equal(a.images, c.images)
    with pytest.raises(SyntheticError, match="polariser_axis is parallel"):
        specular_polarisation([[0, 0, 1.0]], polariser_axis=(0, 0, 1))
