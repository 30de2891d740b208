"""Per-channel subsurface fraction of the renderer: only the channel whose fraction changes changes, a scalar
fraction is the same value in every channel, and the default is derived from published skin optics."""

import numpy as np
import pytest

from napari_skinps.synthetic.light_transport import (DIFFUSION_LENGTH_MM, SKIN_OPTICS, SUBSURFACE_FRACTION,
                                                     SubsurfaceParams, subsurface_scatter)
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

SMALL = dict(shape=(96, 96), pixel_size_mm=0.065, seed=3, bit_depth=None, noise=False)


def _render(fraction):
    return render_skin_sample(SkinSampleSettings(subsurface=SubsurfaceParams(fraction=fraction), **SMALL))


def test_scalar_and_uniform_dict_render_identically_and_the_default_is_derived_from_published_optics():
    uniform = _render(0.5).images
    # a dict with the same value everywhere (white = mean = 0.5) is bit-identical to the scalar
    np.testing.assert_array_equal(_render({"red": 0.5, "green": 0.5, "blue": 0.5}).images, uniform)
    # the default: one fraction for every channel (not chosen per channel), lengths 1/σ_tr of Jensen et al.
    # 2001's Skin1 (σ_s', σ_a per channel), i.e. 3.67, 1.37, 0.68 mm
    assert SUBSURFACE_FRACTION == {"red": 0.5, "green": 0.5, "blue": 0.5}
    for c, (ss, sa) in SKIN_OPTICS.items():
        assert DIFFUSION_LENGTH_MM[c] == pytest.approx(1 / np.sqrt(3 * sa * (sa + ss)), abs=1e-3)
    assert DIFFUSION_LENGTH_MM == pytest.approx({"red": 3.673, "green": 1.367, "blue": 0.683}, abs=1e-3)
    assert SubsurfaceParams().fraction_for("white") == pytest.approx(0.5)
    default = render_skin_sample(SkinSampleSettings(**SMALL)).images
    np.testing.assert_array_equal(default, uniform)


def test_per_channel_fraction_changes_only_that_channel():
    base = _render(0.5).images                                      # (K, H, W, C) red green blue white
    var = _render({"red": 0.5, "green": 0.1, "blue": 0.5, "white": 0.5}).images
    np.testing.assert_array_equal(var[..., [0, 2, 3]], base[..., [0, 2, 3]])
    # green: the spread light is the blurred part; with f = 0.1 the image is 0.1/0.5 as blurred,
    # i.e. I(0.1) − I(0.5) = −0.4·(K∗D − D); it differs measurably (≫ float noise) and keeps the energy
    d = var[..., 1] - base[..., 1]
    assert np.abs(d).max() > 1e-2 * base[..., 1].max()
    assert abs(float(var[..., 1].mean() / base[..., 1].mean()) - 1) < 0.01


def test_per_channel_fraction_matches_the_formula_and_white_is_the_mean():
    p = SubsurfaceParams(fraction={"red": 0.5, "green": 0.1, "blue": 0.3})
    assert p.fraction_for("green") == 0.1 and p.fraction_for("white") == pytest.approx(0.3)
    img = np.random.default_rng(0).random((40, 40)).astype(np.float32)
    a = subsurface_scatter(img, length_mm=0.3, pixel_size_mm=0.065, fraction=p.fraction_for("green"))
    full = subsurface_scatter(img, length_mm=0.3, pixel_size_mm=0.065, fraction=1.0)
    np.testing.assert_allclose(a, 0.9 * img + 0.1 * full, atol=1e-6)


def test_less_spread_in_green_deepens_green_wrinkles():
    """The §4.2 mechanism: a smaller spread fraction makes the green image of a wrinkle more contrasted."""
    s = SkinSampleSettings(**SMALL)
    wr = skin_surface_for(s).wrinkle_mask
    base, var = _render(0.5).images, _render({"red": 0.5, "green": 0.1, "blue": 0.1}).images
    # the darkest light's image inside the wrinkles minus outside: larger contrast with less spread
    contrast = [np.abs(im[..., 1][:, wr].mean(axis=1) - im[..., 1][:, ~wr].mean(axis=1)).sum() for im in (base, var)]
    assert contrast[1] > 1.05 * contrast[0]


@pytest.mark.parametrize("bad", [1.5, -0.1, {"red": 0.5, "green": 0.1}, {"red": 0.5, "green": 2, "blue": 0.1},
                                 {"red": 0.5, "green": 0.1, "blue": 0.1, "Green": 0.2},
                                 "0.5", True])
def test_bad_fraction_is_rejected(bad):
    with pytest.raises(ValueError, match="fraction"):
        SubsurfaceParams(fraction=bad)
