"""Tests of the light-transport building blocks (napari_skinps.synthetic.light_transport): cast shadows, Lambertian
interreflection, subsurface scattering, alone and as composed by napari_skinps.synthetic.rendering.render_height_field."""

import numpy as np
import pytest

import napari_skinps.synthetic.light_transport as light_transport
import napari_skinps.synthetic.rendering as rendering
from napari_skinps.synthetic.light_transport import (DIFFUSION_LENGTH_MM, InterreflectionParams, SubsurfaceParams,
                                           cast_shadows, interreflection_irradiance, subsurface_kernel)
from napari_skinps.synthetic.rendering import DEFAULT_ALBEDO, light_ring, render_height_field
from napari_skinps.synthetic.skin_surface import skin_height_field

OFF = dict(shadows=False, interreflection=False, subsurface=False, specular=False, noise=False, bit_depth=None)


@pytest.fixture(scope="module")
def skin():
    return skin_height_field((96, 96), pixel_size_mm=0.05, seed=1, n_wrinkles=1)


# ----------------------------------------------------------------------------------- helpers
def _v_groove(theta_deg, half_px, ps, margin=4, ncols=8):
    """Long V-groove along x (constant along columns), opening angle θ, facets ``half_px`` pixels wide."""
    slope = np.deg2rad(90 - theta_deg / 2)
    n = 2 * half_px + 1 + 2 * margin
    d = np.abs(np.arange(n) - n // 2).astype(float)
    h = np.where(d <= half_px, -(half_px - d) * ps * np.tan(slope), 0.0)
    return np.repeat(h[:, None], ncols, axis=1), slope


def _one_bounce_form_factor(u, w, theta):
    """Form factor from a point at distance u from the apex of a V-groove (facets of length w, opening θ)
    to the opposite facet: ½(1 − cos γ) (Nayar et al. 1991; 2-D point-to-strip form factor)."""
    r = np.sqrt(u * u + w * w - 2 * u * w * np.cos(theta))
    return 0.5 * (1 - (u - w * np.cos(theta)) / r)


def _v_groove_reference(theta, w, rho, direct, bounces, n=800):
    """Exitance along one facet after ``bounces`` bounces: 1-D Nyström solution with the exact 2-D kernel
    dF = cosθx cosθy / (2r) dl (independent of the height-field code)."""
    t = (np.arange(n) + 0.5) * w / n
    half = theta / 2
    a = np.stack([t * np.sin(half), t * np.cos(half)], 1)
    b = np.stack([-t * np.sin(half), t * np.cos(half)], 1)
    na, nb = np.array([-np.cos(half), np.sin(half)]), np.array([np.cos(half), np.sin(half)])
    d = b[None] - a[:, None]
    r = np.linalg.norm(d, axis=2)
    kernel = np.clip(d @ na / r, 0, None) * np.clip(-d @ nb / r, 0, None) / (2 * r) * (w / n)
    cur = np.full(n, direct)
    tot = cur.copy()
    for _ in range(bounces):
        cur = kernel @ (rho * cur)
        tot += cur
    return t, rho * tot


def _render_v_groove(theta_deg, bounces, rho=0.5, half=20, ps=0.01):
    h, slope = _v_groove(theta_deg, half, ps)
    radius = 2 * (2 * half * ps)                       # twice the groove width
    acq = render_height_field(h, pixel_size_mm=ps, light_dirs=[[0, 0, 1]], albedo={"red": rho},
                              **{**OFF, "interreflection": InterreflectionParams(bounces=bounces,
                                                                                  radius_mm=radius)})
    img = acq.images[0, :, :, 0]
    c = h.shape[0] // 2
    rows = np.arange(c + 2, c + half - 1)             # facet pixels, ≥ 2 px from apex and rim
    u = (rows - c) * ps / np.cos(slope)                # distance from the apex along the facet
    w = half * ps / np.cos(slope)
    return img, rows, u, w, slope


# ----------------------------------------------------------------------------------- interreflection
@pytest.mark.parametrize("theta_deg", [90, 120])
def test_v_groove_one_bounce_matches_closed_form(theta_deg):
    """Vertical light, uniform direct exitance ρ·cos(slope); one bounce adds ρ²·cos(slope)·F(u).

    Tolerance: 8 % pointwise on the interreflected part (worst 2 px from the apex / rim, where the
    polar quadrature is coarsest), 2.5 % on the facet mean (measured: ≈ 5.8 % / 1.1 % at 90°,
    ≈ 7.7 % / 2.0 % at 120°).
    """
    rho = 0.5
    img, rows, u, w, slope = _render_v_groove(theta_deg, bounces=1, rho=rho)
    direct = rho * np.cos(slope)
    for col in (0, 4, 7):                              # along the groove: edge-extended, so uniform
        got = img[rows, col] - direct
        ref = rho * rho * np.cos(slope) * _one_bounce_form_factor(u, w, np.deg2rad(theta_deg))
        assert np.abs(got / ref - 1).max() < 0.08
        assert got.mean() / ref.mean() == pytest.approx(1, abs=0.025)
    mirrored = img[2 * (img.shape[0] // 2) - rows, 4] - direct   # both facets alike
    np.testing.assert_allclose(mirrored, img[rows, 4] - direct, rtol=1e-5)
    # facet mean of the one-bounce form factor = crossed-strings facet-to-facet form factor 1 − sin(θ/2)
    facet = np.arange(img.shape[0] // 2 + 1, img.shape[0] // 2 + 21)   # every facet pixel
    ff = (img[facet, 4] - direct) / (rho * direct)
    assert ff.mean() == pytest.approx(1 - np.sin(np.deg2rad(theta_deg) / 2), rel=0.06)


def test_v_groove_multi_bounce_matches_reference():
    """Four bounces vs. a fine 1-D Nyström solution of the 2-D radiosity equation (tolerance 8 % / 3 %)."""
    rho, theta = 0.5, np.deg2rad(90)
    img, rows, u, w, slope = _render_v_groove(90, bounces=4, rho=rho)
    direct = rho * np.cos(slope)
    t, exitance = _v_groove_reference(theta, w, rho, np.cos(slope), bounces=4)
    ref = np.interp(u, t, exitance) - direct
    got = img[rows, 4] - direct
    assert np.abs(got / ref - 1).max() < 0.08
    assert got.mean() / ref.mean() == pytest.approx(1, abs=0.03)
    one = _render_v_groove(90, bounces=1, rho=rho)[0][rows, 4] - direct
    assert np.all(got > one)                           # more bounces, more light


def test_interreflection_albedo_map_path_matches_scalar_path(skin):
    kw = dict(pixel_size_mm=0.05, light_dirs=light_ring(2, 40), **{**OFF, "interreflection": True})
    scalar = render_height_field(skin.height_mm, albedo={"red": 0.55, "blue": 0.3}, **kw)
    maps = render_height_field(skin.height_mm, albedo={"red": np.full(skin.shape, 0.55), "blue": 0.3}, **kw)
    np.testing.assert_allclose(maps.images, scalar.images, rtol=1e-5, atol=1e-7)


def test_interreflection_zero_on_a_plane_and_form_factor_bounds():
    ps = 0.05
    rows, cols = np.mgrid[0:40, 0:40]
    plane = (0.3 * cols - 0.2 * rows) * ps
    e = interreflection_irradiance(plane, np.ones(plane.shape), pixel_size_mm=ps, radius_mm=0.5)
    assert np.abs(e).max() < 1e-6
    h, _ = _v_groove(60, 15, 0.02)
    ff = interreflection_irradiance(h, np.ones(h.shape), pixel_size_mm=0.02, radius_mm=1.2)
    assert ff.min() >= 0 and ff.max() < 1           # a form factor


def test_interreflection_brightens_concavities_more_for_higher_albedo(skin):
    L = light_ring(4, 40, 0)
    base = dict(pixel_size_mm=0.05, light_dirs=L, channels=("red", "blue"), **OFF)
    off = render_height_field(skin.height_mm, **base)
    on = render_height_field(skin.height_mm, **{**base, "interreflection": InterreflectionParams(bounces=2)})
    assert np.all(on.images >= off.images - 1e-6)    # light is only added
    gain = on.images / np.maximum(off.images, 1e-6) - 1
    lit = off.images > 0.05
    wr = skin.wrinkle_mask[None] & lit[..., 0]
    red, blue = gain[..., 0][wr].mean(), gain[..., 1][wr].mean()
    assert red > 0.02                                  # concave regions brighter
    assert red / blue == pytest.approx(DEFAULT_ALBEDO["red"] / DEFAULT_ALBEDO["blue"], rel=0.15)
    flat_gain = gain[..., 0][lit[..., 0] & ~skin.wrinkle_mask[None]].mean()
    assert red > 2 * flat_gain                         # wrinkles gain more than the rest


# ----------------------------------------------------------------------------------- shadows
def test_cast_shadow_behind_ridge():
    ps, ridge_h = 0.05, 0.5
    h = np.zeros((40, 200), np.float32)
    h[:, 150:153] = ridge_h                            # tall ridge along y
    slant = np.deg2rad(80)
    light = [[np.sin(slant), 0, np.cos(slant)]]         # grazing, from +x: shadows fall toward −x
    acq = render_height_field(h, pixel_size_mm=ps, light_dirs=light, albedo={"red": 0.5},
                              **{**OFF, "shadows": True})
    img = acq.images[0, :, :, 0]
    length_px = ridge_h * np.tan(slant) / ps           # 56.7 px
    assert np.all(img[:, 150 - 20] == 0)                # behind the ridge: dark
    assert np.all(img[:, 150 - int(length_px) + 2] == 0)
    assert np.allclose(img[:, 150 - int(length_px) - 2], 0.5 * np.cos(slant))   # beyond the shadow: lit
    assert np.allclose(img[:, 180], 0.5 * np.cos(slant))                        # lit side
    no = render_height_field(h, pixel_size_mm=ps, light_dirs=light, albedo={"red": 0.5}, **OFF)
    assert np.allclose(no.images[0, :, 130, 0], 0.5 * np.cos(slant))
    sh = cast_shadows(h, pixel_size_mm=ps, light_dirs=light)
    edge = np.flatnonzero(~sh[0, 20, :150])[-1]       # last lit column before the ridge
    assert abs((150 - 1 - edge) - length_px) <= 2


def test_shadows_none_on_smooth_skin_under_vertical_light(skin):
    sh = cast_shadows(skin.height_mm, pixel_size_mm=0.05, light_dirs=[[0, 0, 1], [0, 0.1, -1]])
    assert not sh[0].any() and sh[1].all()


# ----------------------------------------------------------------------------------- subsurface
def _edge_spread(channel_img, ref_img):
    """∫|I − I_sharp| across a step edge, per unit step: proportional to the mean |x| of the line-spread
    function, i.e. to the kernel length ℓ."""
    row = channel_img[channel_img.shape[0] // 2]
    ref = ref_img[ref_img.shape[0] // 2]
    return np.abs(row - ref).sum()


def test_subsurface_blurs_red_more_than_blue():
    ps = 0.05
    h = np.zeros((64, 400), np.float32)
    amap = np.where(np.arange(400) < 200, 0.2, 0.6).astype(np.float32)[None].repeat(64, 0)
    albedo = {"red": amap, "green": amap, "blue": amap, "white": amap}
    sss = SubsurfaceParams(scale=0.5, fraction=0.5)
    kw = dict(pixel_size_mm=ps, light_dirs=[[0, 0, 1]], albedo=albedo)
    sharp = render_height_field(h, **kw, **OFF).images[0]
    soft = render_height_field(h, **kw, **{**OFF, "subsurface": sss}).images[0]
    spread = {c: _edge_spread(soft[..., i], sharp[..., i]) for i, c in enumerate(("red", "green", "blue", "white"))}
    assert spread["red"] > spread["green"] > spread["blue"] > 0
    L = DIFFUSION_LENGTH_MM                  # the default lengths: 1/σ_tr of Jensen et al. 2001's Skin1
    assert spread["red"] / spread["blue"] == pytest.approx(L["red"] / L["blue"], rel=0.1)   # ∝ the length
    assert spread["white"] / spread["blue"] == pytest.approx(np.mean(list(L.values())) / L["blue"], rel=0.1)
    # energy is conserved away from the borders, and fraction 0 is the identity
    np.testing.assert_allclose(soft[:, 120:280].mean(axis=(0, 1)), sharp[:, 120:280].mean(axis=(0, 1)), rtol=2e-3)
    none = render_height_field(h, **kw, **{**OFF, "subsurface": SubsurfaceParams(fraction=0)}).images[0]
    np.testing.assert_allclose(none, sharp, atol=1e-7)


def test_subsurface_kernel_normalised_and_mean_radius():
    k = subsurface_kernel(0.5, 0.05)
    assert k.sum() == pytest.approx(1)
    r = np.hypot(*np.mgrid[-(k.shape[0] // 2):k.shape[0] // 2 + 1, -(k.shape[0] // 2):k.shape[0] // 2 + 1])
    assert (k * r).sum() * 0.05 == pytest.approx(0.5, rel=0.05)   # mean radius ℓ (truncated at 6ℓ)


# ----------------------------------------------------------------------------------- re-exports
def test_rendering_re_exports_light_transport():
    """``from napari_skinps.synthetic.rendering import cast_shadows, ...`` keeps working: the same objects."""
    for name in light_transport.__all__:
        assert name in rendering.__all__
        assert getattr(rendering, name) is getattr(light_transport, name)
