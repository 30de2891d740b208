"""Separation of specular and diffuse light and the degree of polarisation (thesis eq. 5.1), against Malus's law
and the closed-form Fresnel / Lambert light of a flat plate (tests/polarisation_truth.py)."""

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition
from napari_skinps.polarisation.separation import PolarisationError, polariser_pairs, separate, separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised
from polarisation_truth import fresnel_rs_rp, malus


SLANT = 60.0                 # on a flat plate G = 1 up to 60°: the closed form below needs no masking term
LOBE = TorranceSparrowParams(rho_s=0.5, m=0.4)
ALBEDO = {"red": 0.6, "green": 0.35, "blue": 0.2}


def _plate(**kw):
    """Flat plate under s- and p-polarised LEDs (azimuths 0/180: plane of incidence ⟂ the polariser axis y;
    90/270: ∥), uniform albedo per channel, no interreflection on a plane."""
    H, W = 24, 32
    albedo = {c: np.full((H, W), a, np.float32) for c, a in ALBEDO.items()}
    return render_polarised(np.zeros((H, W), np.float32), pixel_size_mm=0.05, light_dirs=light_ring(4, SLANT, 0),
                            albedo=albedo, specular=LOBE, interreflection=False, subsurface=False,
                            polariser_axis=(0, 1, 0), **kw)


def _plate_truth():
    """Per light (s, p, s, p): specular S through the parallel analyser, and the diffuse M, in closed form.

    Microfacet normal h at θ/2 from the plate's normal, Fresnel at incidence θ/2: S = ρs R exp(−tan²(θ/2)/m²) /
    (m² cos⁴(θ/2)) with R = R_s or R_p; nothing specular reaches the crossed analyser (Malus, 90°); M = ρ cos θ.
    """
    half = np.deg2rad(SLANT / 2)
    R_s, R_p = fresnel_rs_rp(half, LOBE.eta)
    lobe = LOBE.rho_s * np.exp(-np.tan(half) ** 2 / LOBE.m ** 2) / (LOBE.m ** 2 * np.cos(half) ** 4)
    S = lobe * np.array([R_s, R_p, R_s, R_p])
    M = {c: a * np.cos(np.deg2rad(SLANT)) for c, a in ALBEDO.items()}
    return S, M


def test_separation_under_a_polariser_follows_malus_law():
    """Polarised light at angle α to the parallel analyser: I_par = S cos²α + M/2, I_per = S sin²α + M/2."""
    rng = np.random.default_rng(1)
    S, M = rng.uniform(0.05, 0.3, 400), rng.uniform(0.05, 0.6, 400)
    for alpha_deg in (0.0, 20.0, 35.0):
        a = np.deg2rad(alpha_deg)
        sep = separate(malus(S, a) + M / 2, malus(S, np.pi / 2 - a) + M / 2)
        np.testing.assert_allclose(sep.specular, S * np.cos(2 * a), rtol=1e-5)     # cos²α − sin²α
        np.testing.assert_allclose(sep.diffuse, M + 2 * S * np.sin(a) ** 2, rtol=1e-5)
        np.testing.assert_allclose(sep.dop, S * np.cos(2 * a) / (S + M), rtol=1e-5)


def test_plate_separates_into_fresnel_specular_and_lambert_diffuse():
    sep = separate_acquisition(_plate(noise=False, bit_depth=None).acquisition)
    S, M = _plate_truth()
    assert S[0] / S[1] > 2.0                                            # s reflects much more than p: a real test
    for c, ch in enumerate(sep.channels):
        np.testing.assert_allclose(sep.specular[..., c].mean(axis=(1, 2)), S, rtol=1e-4)
        np.testing.assert_allclose(sep.diffuse[..., c], M[ch], rtol=1e-4)
        np.testing.assert_allclose(sep.dop[..., c].mean(axis=(1, 2)), S / (S + M[ch]), rtol=1e-4)
    # Umov: the darker channel is more polarised
    dop = np.nanmean(sep.dop, axis=(0, 1, 2))
    assert dop[sep.channels.index("blue")] > dop[sep.channels.index("green")] > dop[sep.channels.index("red")]


def test_plate_separation_with_noise_8bit():
    exposure = 1.5
    sep = separate_acquisition(_plate(seed=4, bit_depth=8, exposure=exposure).acquisition)
    S, M = _plate_truth()
    scale = 255 * exposure                                              # normalised units per unit radiance
    for c, ch in enumerate(sep.channels):
        assert abs(sep.diffuse[..., c].mean() / (scale * M[ch]) - 1) < 0.03
        # each pixel carries only a few counts of specular light; its mean per light is within 15 %
        np.testing.assert_allclose(sep.specular[..., c].mean(axis=(1, 2)), scale * S, rtol=0.15)
    for ch, f in sep.fractions.items():
        assert set(f) == {"dark", "saturated", "negative", "invalid"}
        assert 0 <= f["invalid"] < 0.01 and 0 <= f["negative"] < 0.05


def test_dark_and_saturated_reported():
    par = np.array([0.0, 0.9, 0.5, 0.4])
    cro = np.array([0.0, 0.3, 0.2, 0.1])
    sat = np.array([False, True, False, False])
    sep = separate(par, cro, saturated=sat, black_level=0.01)
    assert sep.fractions["dark"] == 0.25 and sep.fractions["saturated"] == 0.25
    assert sep.fractions["invalid"] == 0.5
    assert np.isnan(sep.dop[:2]).all() and np.all(sep.specular[:2] == 0)
    np.testing.assert_allclose(sep.dop[2:], [0.3 / 0.7, 0.3 / 0.5], rtol=1e-6)


def test_negative_within_noise_clipped_and_swapped_states_rejected():
    sep = separate(np.array([0.50, 0.49, 0.8]), np.array([0.50, 0.50, 0.2]))
    assert sep.specular[1] == 0 and sep.fractions["negative"] == 0
    with pytest.raises(PolarisationError, match="swapped"):
        separate(np.array([0.2, 0.3, 0.5]), np.array([0.5, 0.6, 0.5]))


def test_missing_polariser_states():
    acq = Acquisition(images=np.ones((3, 4, 4, 1), np.float32), channels=("red",), light_dirs=light_ring(3))
    with pytest.raises(PolarisationError, match="no polariser states"):
        separate_acquisition(acq)
    with pytest.raises(PolarisationError, match="0 'crossed'"):
        polariser_pairs(acq.replace(polariser="parallel"))
    L = light_ring(4)
    acq2 = Acquisition(images=np.ones((4, 4, 4, 1), np.float32), channels=("red",),
                       light_dirs=np.concatenate([L[:2], L[2:]]), polariser=("parallel",) * 2 + ("crossed",) * 2)
    with pytest.raises(PolarisationError, match="no crossed image under the same light"):
        polariser_pairs(acq2)


def test_separated_acquisitions():
    r = _plate(noise=False, bit_depth=None)
    sep = separate_acquisition(r.acquisition, channels=["green"])
    spec = sep.specular_acquisition()
    assert spec.n_lights == 4 and spec.channels == ("green",) and spec.polariser == ("none",) * 4
    assert spec.pixel_size_mm == 0.05 and spec.metadata.extra["polarisation_component"] == "specular"
    # I_par + I_per: the images as captured (parallel first, then crossed), without an analyser
    g = r.acquisition.channels.index("green")
    both = r.acquisition.images[:4, ..., g] + r.acquisition.images[4:, ..., g]
    np.testing.assert_allclose(sep.diffuse_specular_acquisition().images[..., 0], both, rtol=1e-6)
