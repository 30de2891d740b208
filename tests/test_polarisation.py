"""Separation of specular and diffuse light and the degree of polarisation (thesis eq. 5.1)."""

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition
from napari_skinps.polarisation.separation import PolarisationError, polariser_pairs, separate, separate_acquisition
from napari_skinps.synthetic.rendering import light_ring, skin_surface_for, SkinSampleSettings
from napari_skinps.synthetic.rendering_polarised import render_polarised


@pytest.fixture(scope="module")
def skin_render():
    surf = skin_surface_for(SkinSampleSettings(shape=(96, 96), pixel_size_mm=0.065, seed=2))
    return render_polarised(surf.height_mm, pixel_size_mm=0.065, light_dirs=light_ring(4, 40, 45),
                            noise=False, bit_depth=None)


def test_eq_5_1_on_known_components():
    rng = np.random.default_rng(0)
    S, M = rng.uniform(0, 0.3, 500), rng.uniform(0.05, 0.6, 500)
    sep = separate(S + M / 2, M / 2)
    np.testing.assert_allclose(sep.specular, S, atol=1e-6)
    np.testing.assert_allclose(sep.diffuse, M, atol=1e-6)
    np.testing.assert_allclose(sep.dop, S / (S + M), atol=1e-6)
    assert sep.fractions == {"dark": 0.0, "saturated": 0.0, "negative": 0.0, "invalid": 0.0}


def test_renderer_components_recovered_noise_free(skin_render):
    sep = separate_acquisition(skin_render.acquisition)
    truth_s = skin_render.specular
    truth_d = skin_render.diffuse + 2 * skin_render.specular_crossed
    assert np.abs(sep.specular - truth_s).max() < 1e-5
    assert np.abs(sep.diffuse - truth_d).max() < 1e-5
    assert np.nanmin(sep.dop) >= 0 and np.nanmax(sep.dop) <= 1
    # blue skin reflects less diffuse light than red: more polarised (Umov)
    red, blue = sep.channels.index("red"), sep.channels.index("blue")
    assert np.nanmean(sep.dop[..., blue]) > 1.3 * np.nanmean(sep.dop[..., red])


def test_renderer_components_recovered_with_noise_8bit():
    surf = skin_surface_for(SkinSampleSettings(shape=(96, 96), pixel_size_mm=0.065, seed=2))
    r = render_polarised(surf.height_mm, pixel_size_mm=0.065, light_dirs=light_ring(4, 40, 45), seed=4,
                         bit_depth=8, exposure=1.5)
    sep = separate_acquisition(r.acquisition)
    scale = 255 * 1.5
    rel_d = np.abs(sep.diffuse - scale * (r.diffuse + 2 * r.specular_crossed)).mean() / (scale * r.diffuse.mean())
    assert rel_d < 0.03
    # mean specular per light is recovered within 15 % although each pixel carries only a few counts
    mean_s = sep.specular.mean(axis=(1, 2, 3))
    np.testing.assert_allclose(mean_s, scale * r.specular.mean(axis=(1, 2, 3)), rtol=0.15)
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


def test_separated_acquisitions(skin_render):
    sep = separate_acquisition(skin_render.acquisition, channels=["green"])
    spec = sep.specular_acquisition()
    assert spec.n_lights == 4 and spec.channels == ("green",) and spec.polariser == ("none",) * 4
    assert spec.pixel_size_mm == 0.065 and spec.metadata.extra["polarisation_component"] == "specular"
    np.testing.assert_allclose(sep.diffuse_specular_acquisition().images,
                               sep.specular + sep.diffuse, rtol=1e-6)
