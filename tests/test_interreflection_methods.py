"""The methods that estimate the channels' bias from the three channels (albedo_extrapolation,
diffusion_deconvolution) and ``auto``, against analytic truths: a V-groove with one bounce of Lambertian
interreflection (Nayar, Ikeuchi & Kanade 1991), a blur whose transfer falls with albedo, equal channels."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.fft

from napari_skinps.interreflection.albedo_extrapolation import extrapolation_weights
from napari_skinps.interreflection.correction import (InterreflectionError, correct_interreflection,
                                                      gradients_from_reconstruction, albedo_from_reconstruction)
from napari_skinps.reconstruction.gradients import normals_to_gradients
from napari_skinps.reconstruction.integration import integrate
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.light_transport import InterreflectionParams
from napari_skinps.synthetic.rendering import light_ring, render_height_field

RGB = ("red", "green", "blue")
ALBEDO = {"red": 0.6, "green": 0.4, "blue": 0.3}


def test_extrapolation_weights_are_the_regression_intercept():
    w = extrapolation_weights([0.6, 0.4, 0.3])
    assert w.sum() == pytest.approx(1) and w @ [0.6, 0.4, 0.3] == pytest.approx(0, abs=1e-12)
    # scale-free: albedos known up to a common factor (light power, gain) give the same weights
    np.testing.assert_allclose(extrapolation_weights([6, 4, 3]), w)
    # the intercept of v = a + b ρ is a, whatever b
    assert w @ (2.0 + 5.0 * np.array([0.6, 0.4, 0.3])) == pytest.approx(2.0)
    assert np.linalg.norm(w) == pytest.approx(2.1, abs=0.05)           # the noise amplification documented
    with pytest.raises(InterreflectionError, match="equal"):
        extrapolation_weights([0.4, 0.4, 0.4])


@pytest.fixture(scope="module")
def vgroove():
    """A V-groove 0.3 mm deep, 1 mm wide (faces at 31°), one bounce of Lambertian interreflection, no shadows."""
    ps, H, W = 0.01, 48, 360
    x = (np.arange(W) - W / 2 + 0.5) * ps
    h = np.tile(np.minimum(0.0, -0.3 + 0.6 * np.abs(x)), (H, 1))
    acq = render_height_field(h, pixel_size_mm=ps, light_dirs=light_ring(4, 40, 0), albedo=ALBEDO, channels=RGB,
                              shadows=False, subsurface=False, specular=False, noise=False, bit_depth=None,
                              interreflection=InterreflectionParams(bounces=1, radius_mm=2.0, n_directions=32))
    rec = reconstruct(acq, channels=RGB, integrator="dct")
    face = (np.abs(x) > 0.05) & (np.abs(x) < 0.45)
    return rec, face, ps


def _face_slope(p, face):
    return float(np.median(np.abs(p[24, face]))) / 0.6


def test_albedo_extrapolation_recovers_the_v_groove_slope_exactly(vgroove):
    rec, face, ps = vgroove
    g, mask, _ = gradients_from_reconstruction(rec)
    ratios = {c: _face_slope(g[c][0], face) for c in RGB}
    # every channel too shallow, more so the higher its albedo (measured 0.857, 0.902, 0.926)
    assert ratios["red"] < ratios["green"] < ratios["blue"] < 0.95 and ratios["red"] < 0.88
    res = correct_interreflection(g, method="albedo_extrapolation", pixel_size_mm=ps, mask=mask,
                                  albedo=albedo_from_reconstruction(rec))
    # one bounce is linear in the albedo: the zero-albedo intercept is the true normal (measured 1.0000)
    assert _face_slope(res.p, face) == pytest.approx(1.0, abs=0.005)
    assert res.diagnostics["reference_channel"] == "blue"
    assert res.diagnostics["noise_amplification"] == pytest.approx(2.1, abs=0.05)


def test_methods_that_need_albedo_refuse_without_it(vgroove):
    rec, _, ps = vgroove
    g, mask, _ = gradients_from_reconstruction(rec)
    for method in ("albedo_extrapolation", "diffusion_deconvolution"):
        with pytest.raises(InterreflectionError, match="needs the PS albedo"):
            correct_interreflection(g, method=method, pixel_size_mm=ps, mask=mask)
    # auto without albedo: the recommended single channel, and it says why
    res = correct_interreflection(g, method="auto", pixel_size_mm=ps, mask=mask)
    assert res.params["auto"]["chosen"] == "blue" and "no PS albedo" in res.params["auto"]["reason"]


def _grooves(n=192, ps=0.05):
    r, c = np.mgrid[0:n, 0:n] * ps
    z = -0.15 * np.exp(-0.5 * ((c - 3.1) / 0.25) ** 2) - 0.1 * np.exp(-0.5 * ((r + 0.4 * c - 6.3) / 0.15) ** 2)
    return z - z.mean(), ps


def _grad(z, ps):
    d_row, d_col = np.gradient(z, ps)
    return d_col.astype(np.float32), (-d_row).astype(np.float32)


def _rms(a, b):
    return float(np.sqrt(np.mean(((a - a.mean()) - (b - b.mean())) ** 2)))


def test_diffusion_deconvolution_inverts_a_blur_of_its_family_and_finds_its_length():
    z, ps = _grooves()
    k = np.hypot(*np.meshgrid(np.pi * np.arange(z.shape[0]) / (z.shape[0] * ps),
                              np.pi * np.arange(z.shape[1]) / (z.shape[1] * ps), indexing="ij"))
    Z = scipy.fft.dctn(z, norm="ortho")
    # M_c(k) = 1/(1 + k ℓ_c), ℓ_c = ℓ₀ (ρ_c/ρ_red)^2.5, ℓ₀ = 0.8 mm: green 0.29, blue 0.14; a seeded noise of
    # 0.2 µm per pixel, independent between channels
    rng = np.random.default_rng(3)
    heights = {c: scipy.fft.idctn(Z / (1 + k * 0.8 * (ALBEDO[c] / 0.6) ** 2.5), norm="ortho")
                  + rng.normal(0, 2e-4, z.shape) for c in RGB}
    g = {c: _grad(h, ps) for c, h in heights.items()}
    albedo = {c: np.full(z.shape, ALBEDO[c], np.float32) for c in RGB}
    res = correct_interreflection(g, method="diffusion_deconvolution", pixel_size_mm=ps, albedo=albedo)
    best = min(_rms(h, z) for h in heights.values())
    assert res.diagnostics["l0_mm"] == pytest.approx(0.8, rel=0.1)
    assert res.diagnostics["blur_length_mm"]["blue"] == pytest.approx(0.14, rel=0.1)
    # measured 0.08 × the best channel (blue; ℓ₀ 0.78 mm): the gain cap 4 and the noise leave a residual
    assert _rms(res.height_mm, z) < 0.2 * best
    assert res.diagnostics["reference_channel"] == "blue" and res.diagnostics["max_gain_applied"] > 1.5


def test_diffusion_deconvolution_leaves_unblurred_channels_alone():
    """Three equal channels (no blur): the fitted blur length is ~0 and the result the channels' height."""
    z, ps = _grooves(96)
    g = {c: _grad(z, ps) for c in RGB}
    albedo = {c: np.full(z.shape, ALBEDO[c], np.float32) for c in RGB}
    res = correct_interreflection(g, method="diffusion_deconvolution", pixel_size_mm=ps, albedo=albedo)
    assert res.diagnostics["blur_length_mm"]["red"] < 1e-3
    assert _rms(res.height_mm, integrate(*g["blue"], pixel_size_mm=ps)) < 1e-3 * np.ptp(z)


def test_diffusion_deconvolution_refuses_the_earlier_methods_parameters():
    """``min_coherence`` and ``reference`` were removed with the joint deconvolution (issue 13): a params dict
    that still names them fails before any work, naming the parameter and the valid ones."""
    z, ps = _grooves(64)
    g = {c: _grad(z, ps) for c in RGB}
    albedo = {c: np.full(z.shape, ALBEDO[c], np.float32) for c in RGB}
    for old in ({"min_coherence": 0.5}, {"reference": "blue"}):
        with pytest.raises(InterreflectionError, match=rf"unknown parameter\(s\) {next(iter(old))}; valid: .*"
                                                       "albedo_power"):
            correct_interreflection(g, method="diffusion_deconvolution", pixel_size_mm=ps, albedo=albedo,
                                    params=old)
    with pytest.raises(InterreflectionError, match="albedo_power must be a number > 0, got 0"):
        correct_interreflection(g, method="diffusion_deconvolution", pixel_size_mm=ps, albedo=albedo,
                                params={"albedo_power": 0})


def test_auto_with_equal_channels_returns_the_least_biased_channel_unchanged():
    z, ps = _grooves(96)
    g = {c: _grad(z, ps) for c in RGB}
    albedo = {c: np.full(z.shape, ALBEDO[c], np.float32) for c in RGB}
    res = correct_interreflection(g, method="auto", pixel_size_mm=ps, albedo=albedo)
    assert res.params["auto"]["chosen"] == "blue" and "no measurable" in res.params["auto"]["reason"]
    # blue's own height, unchanged (the DCT integration of these gradients is within 0.3 % of the truth)
    assert not res.wrinkle_mask.any() and _rms(res.height_mm, integrate(*g["blue"], pixel_size_mm=ps)) < 1e-7
    assert _rms(res.height_mm, z) < 0.005 * np.ptp(z)


def test_auto_on_the_v_groove_chooses_the_extrapolation(vgroove):
    rec, face, ps = vgroove
    g, mask, _ = gradients_from_reconstruction(rec)
    res = correct_interreflection(g, method="auto", pixel_size_mm=ps, mask=mask,
                                  albedo=albedo_from_reconstruction(rec))
    auto = res.params["auto"]
    assert auto["chosen"] == "albedo_extrapolation" and "interreflection" in auto["reason"]
    # green's gradients lie where a bias linear in albedo puts them: (0.4 − 0.3)/(0.6 − 0.3) = 1/3
    assert res.params["albedo_extrapolation"]["basis"] == "albedo" and auto["evidence"]["model"] == "albedo"
    assert auto["evidence"]["position"] == pytest.approx(1 / 3, abs=0.02)
    assert _face_slope(res.p, face) == pytest.approx(1.0, abs=0.005)
    n = np.stack([-res.p, -res.q, np.ones_like(res.p)], -1)
    np.testing.assert_allclose(normals_to_gradients(n / np.linalg.norm(n, axis=-1, keepdims=True))[0], res.p,
                               atol=1e-5)
