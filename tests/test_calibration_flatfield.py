"""Flat field: gain maps of LEDs a few cm from the field (inverse-square fall-off, beam pattern, vignetting)
recovered from a textured white target, and photometric stereo of a rendered skin patch under that uneven
illumination with and without the correction."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.calibration.flatfield import FlatFieldError, correct_flat_field, flat_field
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample
from napari_skinps.validation.metrics import angular_error_deg

SHAPE = (128, 128)
PIXEL_MM = 0.25  # a 32 mm field


def led_gain(light_dirs, shape=SHAPE, *, pixel_size_mm=PIXEL_MM, distance_mm=60.0):
    """(K, H, W) irradiance of point LEDs at distance_mm along each light direction from the field centre,
    relative to the centre: inverse square × cos of the beam's off-axis angle, times cos⁴ vignetting."""
    h, w = shape
    rr, cc = np.indices(shape, dtype=np.float64)
    x = (cc - (w - 1) / 2) * pixel_size_mm
    y = -(rr - (h - 1) / 2) * pixel_size_mm
    pts = np.stack([x, y, np.zeros_like(x)], -1)
    out = []
    for l in np.asarray(light_dirs, float):
        led = distance_mm * l / np.linalg.norm(l)
        d = led - pts
        r = np.linalg.norm(d, axis=-1)
        beam = np.einsum("hwc,c->hw", d / r[..., None], led / distance_mm)  # cos off the LED's axis
        out.append((distance_mm / r) ** 2 * beam)
    vig = (1 + (x**2 + y**2) / (2 * distance_mm) ** 2) ** -2
    g = np.array(out) * vig
    return g / g.mean(axis=(1, 2), keepdims=True)


def textured_white_target(gain, *, seed=0, channels=3):
    """(K, H, W, C) images of a white target with 2 % paper texture and 0.5 % noise under gain (K, H, W)."""
    rng = np.random.default_rng(seed)
    texture = 1 + 0.02 * rng.standard_normal(gain.shape[1:])
    levels = np.linspace(0.5, 0.8, channels)
    imgs = gain[..., None] * texture[None, :, :, None] * levels
    return imgs * (1 + 0.005 * rng.standard_normal(imgs.shape))


LIGHTS = np.array([[0.64, 0.0, 0.77], [0.0, 0.64, 0.77], [-0.64, 0.0, 0.77], [0.0, -0.64, 0.77]])


@pytest.mark.parametrize("method, options, border, tol", [
    ("polynomial", {"degree": 4}, 0, 0.01),
    ("gaussian", {"sigma_mm": 3.0, "pixel_size_mm": PIXEL_MM}, 24, 0.01)])  # 24 px = 2 σ
def test_gain_maps_recovered_from_a_textured_target(method, options, border, tol):
    gain = led_gain(LIGHTS)
    assert gain.max() / gain.min() > 2.0  # the illumination really is uneven (measured ratio 2.11)
    ff = flat_field(textured_white_target(gain), method=method, **options)
    assert ff.gain.shape == (4,) + SHAPE + (3,) and ff.gain.dtype == np.float32
    err = np.abs(ff.gain / gain[..., None] - 1)
    inner = err[:, border:SHAPE[0] - border, border:SHAPE[1] - border]
    # Measured max relative error: polynomial (degree 4) 0.70 % over the whole frame (degree 5: 0.41 %);
    # gaussian 0.69 % farther than 2 σ from the border, 5.4 % at the border (a gradient is biased there).
    assert inner.max() < tol, inner.max()
    assert np.all((ff.residual > 0.015) & (ff.residual < 0.03))  # the 2 % texture is not illumination
    corrected = correct_flat_field(textured_white_target(gain, seed=1), ff)
    per_image = corrected.std(axis=(1, 2)) / corrected.mean(axis=(1, 2))
    assert per_image.max() < 0.025  # only the texture and noise remain


def test_ps_of_rendered_skin_under_uneven_leds_with_and_without_flat_field():
    settings = SkinSampleSettings(shape=SHAPE, pixel_size_mm=PIXEL_MM, seed=4, channels=("red", "green", "blue"),
                                  shadows=False, interreflection=False, subsurface=False, specular=False,
                                  noise=False, bit_depth=None)
    acq = render_skin_sample(settings)
    gain = led_gain(acq.light_dirs)
    lit = acq.images * gain[..., None].astype(np.float32)
    ff = flat_field(textured_white_target(gain, seed=2), degree=4)
    truth = acq.ground_truth.normals
    err = {}
    for name, imgs in (("ideal", acq.images), ("uneven", lit), ("corrected", correct_flat_field(lit, ff))):
        nm = photometric_stereo(imgs[..., 1], acq.light_dirs, method="lsq")
        err[name] = float(np.nanmean(angular_error_deg(nm.normals, truth, nm.mask)))
    # Measured mean angular error: ideal 0.00°, uneven 15.9°, corrected 0.05°.
    assert err["ideal"] < 0.01 and err["uneven"] > 10.0, err
    assert err["corrected"] < 0.2, err


def test_flat_field_with_a_target_mask():
    gain = led_gain(LIGHTS)
    imgs = textured_white_target(gain)
    mask = np.zeros(SHAPE, bool)
    mask[10:118, 12:120] = True
    imgs[:, ~mask] = 0.01  # the target does not fill the frame
    ff = flat_field(imgs, mask=mask, degree=4)
    truth = gain[:, mask] / gain[:, mask].mean(axis=1, keepdims=True)  # the gain has mean 1 over the target
    assert np.abs(ff.gain[:, mask] / truth[..., None] - 1).max() < 0.01  # measured 0.49 %


def test_flat_field_bad_input():
    gain = led_gain(LIGHTS)
    ff = flat_field(textured_white_target(gain), degree=2)
    with pytest.raises(FlatFieldError,
                       match=r"images are \(4, 64, 64, 3\) .* but the flat field is \(4, 128, 128, 3\)"):
        correct_flat_field(np.ones((4, 64, 64, 3)), ff)
    with pytest.raises(FlatFieldError, match=r"images must be \(K lights, H, W, C channels\)"):
        flat_field(np.ones((4, 3)))
    with pytest.raises(FlatFieldError, match=r"mask must be \(128, 128\)"):
        flat_field(textured_white_target(gain), mask=np.ones((8, 8), bool))
    dark = textured_white_target(gain)
    dark[2, ..., 1] = 0
    with pytest.raises(FlatFieldError, match=r"\(light, channel\) \[\(2, 1\)\] are dark"):
        flat_field(dark)
    with pytest.raises(FlatFieldError, match="method 'median' is unknown; choose one of"):
        flat_field(textured_white_target(gain), method="median")
