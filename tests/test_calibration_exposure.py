"""Exposure balance on the neutral row of a rendered chart with known channel sensitivities, and crosstalk from
a white target under each LED colour with a known mixing matrix (recovery, unmixing, conditioning)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from napari_skinps.calibration import colour_checker as cc
from napari_skinps.calibration.exposure import (
    CrosstalkWarning,
    balance_exposures,
    crosstalk_matrix,
    unmix,
)
from napari_skinps.calibration.errors import CalibrationError

CORNERS = np.array([[20.0, 16.0], [16.0, 176.0], [124.0, 182.0], [128.0, 12.0]])
#: Relative sensitivity of the red, green, blue channels to their LED (quantum efficiency × filter × LED).
SENSITIVITY = np.array([0.45, 0.7, 1.0])
MIXING = np.array([[1.0, 0.10, 0.02], [0.06, 1.0, 0.12], [0.01, 0.09, 1.0]])  # [channel, LED]


def neutral_chart():
    """Reference patches with an exactly grey last row (the real one is within 4 % of grey: white 9.5 has
    5 % less blue), so the true balance factors are exactly 1 / SENSITIVITY."""
    rgb = cc.reference_srgb_linear()
    n = list(cc.NEUTRAL_PATCHES)
    rgb[n] = rgb[n].mean(axis=1, keepdims=True)
    return rgb


def chart_under_leds(exposure_s, *, seed=0, level=4095):
    """12-bit image of the chart, channel c lit by LED c for exposure_s[c] seconds (signal ∝ time)."""
    rng = np.random.default_rng(seed)
    scene = cc.render_chart((144, 192), CORNERS, patch_rgb=neutral_chart())
    signal = np.clip(scene, 0, None) * SENSITIVITY * np.asarray(exposure_s) * 3.0e5  # white ≈ 2640 counts
    return np.clip(np.round(rng.poisson(signal).astype(np.float64)), 0, level).astype(np.uint16)


def test_balance_on_the_neutral_row_equalises_the_channels():
    t0 = {"red": 0.010, "green": 0.010, "blue": 0.010}
    img = chart_under_leds(list(t0.values()))
    stats = cc.patch_statistics(img, CORNERS)
    neutral = stats.values[list(cc.NEUTRAL_PATCHES)]
    bal = balance_exposures(neutral, exposure_times_s=t0, saturation_level=4095)
    assert bal.reference_channel == "blue"  # strongest response: the others get longer exposures, no gain
    assert np.allclose(bal.factors, 1 / SENSITIVITY, rtol=0.005), bal.factors  # measured within 0.07 %
    # thesis §4.5.2: red and green exposures longer than blue
    assert bal.exposure_times_s["red"] > bal.exposure_times_s["green"] > bal.exposure_times_s["blue"] == 0.010
    # capture again with the new exposures: the neutral patches now record equal R, G, B
    again = cc.patch_statistics(chart_under_leds(list(bal.exposure_times_s.values()), seed=1), CORNERS)
    n2 = again.values[list(cc.NEUTRAL_PATCHES)]
    assert np.abs(n2 / n2.mean(axis=1, keepdims=True) - 1).max() < 0.01  # measured 0.5 % (black 2), else < 0.32 %
    assert bal.residual < 0.01 and bal.predicted_peak < 1  # the chart's white stays below saturation


def test_balance_reference_channel_and_saturation_prediction():
    neutral = np.array([[0.30, 0.5, 0.6], [0.15, 0.25, 0.3]])
    bal = balance_exposures(neutral, reference_channel="green", saturation_level=0.55)
    assert bal.factors == pytest.approx([0.5 / 0.3, 1.0, 0.5 / 0.6])
    assert bal.predicted_peak == pytest.approx(0.5 / 0.55)
    bal = balance_exposures(neutral, saturation_level=0.55, saturated=[True, False])  # ref blue, white left out
    assert bal.predicted_peak == pytest.approx(0.3 / 0.55) and bal.factors[2] == 1


def test_balance_bad_input():
    with pytest.raises(CalibrationError, match=r"neutral must be \(P patches, 3 channels"):
        balance_exposures(np.ones((6, 2)))
    with pytest.raises(CalibrationError, match="every neutral patch is saturated"):
        balance_exposures(np.ones((2, 3)), saturated=[True, True])
    with pytest.raises(CalibrationError, match="must be finite and > 0"):
        balance_exposures(np.array([[0.2, 0.0, 0.3]]))
    with pytest.raises(CalibrationError, match="reference_channel 'white' is not one of"):
        balance_exposures(np.ones((2, 3)), reference_channel="white")
    with pytest.raises(CalibrationError, match=r"exposure_times_s lacks channels \['blue'\]"):
        balance_exposures(np.ones((2, 3)), exposure_times_s={"red": 1, "green": 1})


# ------------------------------------------------------------------------------------------------ crosstalk
def white_target_under_each_led(mixing, *, shape=(64, 80), noise=0.003, seed=0):
    """(3 LEDs, H, W, 3 channels): a white target with vignetting under each LED colour alone."""
    rng = np.random.default_rng(seed)
    rr, cc_ = np.indices(shape)
    vig = 1 - 0.2 * (((rr - shape[0] / 2) / shape[0]) ** 2 + ((cc_ - shape[1] / 2) / shape[1]) ** 2)
    led_level = np.array([0.6, 0.8, 0.7])
    imgs = vig[None, :, :, None] * (mixing.T * led_level[:, None])[:, None, None, :]
    return imgs + rng.normal(0, noise, imgs.shape)


def test_crosstalk_matrix_recovered_and_unmixed():
    xt = crosstalk_matrix(white_target_under_each_led(MIXING))
    # the vignetting is common to the three channels of one LED image: the median ratio is unaffected
    assert np.abs(xt.matrix - MIXING).max() < 0.002, xt.matrix  # measured 0.0002
    assert 1 < xt.condition < 1.5 and xt.channels == ("red", "green", "blue")
    rng = np.random.default_rng(1)
    truth = rng.uniform(0.05, 0.9, (4, 32, 40, 3)).astype(np.float32)  # K lights × H × W × LED colour
    observed = np.einsum("khwj,cj->khwc", truth, MIXING)
    out = unmix(observed, xt)
    assert out.shape == truth.shape and out.dtype == np.float32
    assert np.abs(out - truth).max() < 0.02 and np.abs(observed - truth).max() > 0.08


def test_crosstalk_warns_when_ill_conditioned_and_fails_when_singular():
    strong = np.array([[1.0, 0.8, 0.3], [0.7, 1.0, 0.7], [0.3, 0.8, 1.0]])
    with pytest.warns(CrosstalkWarning, match=r"ill-conditioned \(condition number [0-9.]+ > 10"):
        xt = crosstalk_matrix(strong.T)  # (LED, channel) values directly
    assert xt.condition > 10
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning for the mild matrix
        crosstalk_matrix(MIXING.T)
    singular = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(CalibrationError, match="crosstalk matrix is singular"):
        crosstalk_matrix(singular)


def test_crosstalk_bad_input():
    with pytest.raises(CalibrationError, match=r"images must be \(3 LED colours, H, W, 3 channels\)"):
        crosstalk_matrix(np.ones((2, 8, 8, 3)))
    imgs = white_target_under_each_led(MIXING)
    imgs[1] = 0.0
    with pytest.raises(CalibrationError, match=r"LED colour\(s\) \['green'\] give no response"):
        crosstalk_matrix(imgs)
    with pytest.raises(CalibrationError, match="images have 4 channels"):
        unmix(np.ones((2, 4, 4, 4)), crosstalk_matrix(MIXING.T))
