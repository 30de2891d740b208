"""ISO 16610-21/-61 Gaussian filters and form removal against analytic transmission and exact forms."""


import numpy as np
import pytest

from napari_skinps.roughness.filters import (ALPHA, FILTER_KINDS, FilterError, areal_filter, fit_polynomial_form,
                                   gaussian_weights, profile_filter, remove_form)


def transmission(lc, lam):
    """Analytic Gaussian low-pass transmission ``exp(-pi (alpha lc / lam)^2) = 2^-(lc/lam)^2`` (ISO 16610-21)."""
    return 2.0 ** (-(lc / lam) ** 2)


def test_alpha_value():
    assert ALPHA == pytest.approx(0.4697, abs=1e-4)
    assert np.exp(-np.pi * ALPHA ** 2) == pytest.approx(0.5)


@pytest.mark.parametrize("lc, dx", [(0.8, 0.005), (2.5, 0.02), (0.25, 0.002)])
@pytest.mark.parametrize("ratio", [0.5, 1.0, 2.0])
def test_profile_transmission(lc, dx, ratio):
    lam = lc * ratio
    x = np.arange(int(round(8 * lc / dx))) * dx
    z = np.sin(2 * np.pi * x / lam)
    centre = slice(len(x) // 2 - int(lam / dx), len(x) // 2 + int(lam / dx))  # away from the ends
    lo = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    hi = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, kind="highpass")
    t = transmission(lc, lam)
    assert np.abs(lo[centre]).max() == pytest.approx(t, abs=0.01)
    assert np.abs(hi[centre]).max() == pytest.approx(1 - t, abs=0.01)
    if ratio == 1.0:  # the 50 % point of the standard, both filters
        assert np.abs(lo[centre]).max() == pytest.approx(0.5, abs=0.01)
        assert np.abs(hi[centre]).max() == pytest.approx(0.5, abs=0.01)


def test_profile_bandpass_transmission():
    ls, lc, dx, lam = 0.025, 0.8, 0.001, 0.1
    x = np.arange(4000) * dx
    z = np.sin(2 * np.pi * x / lam)
    b = profile_filter(z, cutoff_mm=lc, short_cutoff_mm=ls, pixel_size_mm=dx, kind="bandpass")
    assert np.abs(b[1500:2500]).max() == pytest.approx(transmission(ls, lam) - transmission(lc, lam), abs=0.01)


@pytest.mark.parametrize("angle_deg", [0.0, 37.0, 90.0])
def test_areal_transmission_at_cutoff_is_half(angle_deg):
    dx, lc = 0.01, 0.5
    n = 360
    row, col = np.mgrid[0:n, 0:n]
    x, y = col * dx, -row * dx
    t = np.deg2rad(angle_deg)
    z = np.sin(2 * np.pi * (x * np.cos(t) + y * np.sin(t)) / lc)
    lo = areal_filter(z, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    hi = areal_filter(z, cutoff_mm=lc, pixel_size_mm=dx)
    c = slice(n // 2 - 60, n // 2 + 60)
    assert np.abs(lo[c, c]).max() == pytest.approx(0.5, abs=0.01)
    assert np.abs(hi[c, c]).max() == pytest.approx(0.5, abs=0.01)


def test_kernel_unit_sum_and_shape():
    k = gaussian_weights(0.8, 0.01)
    assert k.sum() == pytest.approx(1.0)
    assert k.size == 2 * 80 + 1 and np.argmax(k) == 80


@pytest.mark.parametrize("end_effect", ["normalised", "reflect"])
def test_constant_is_preserved_to_the_edges(end_effect):
    z = np.full((50, 70), 3.0)
    lo = areal_filter(z, cutoff_mm=0.2, pixel_size_mm=0.01, kind="lowpass", end_effect=end_effect)
    np.testing.assert_allclose(lo, 3.0, rtol=0, atol=1e-12)


def test_reflect_end_effect_is_exact_for_a_mirror_symmetric_profile():
    # cos about the half-sample edge is its own mirror image: 'reflect' padding transmits 50 % up to the ends
    lc, dx = 0.8, 0.004
    x = (np.arange(1000) + 0.5) * dx
    z = np.cos(2 * np.pi * x / lc)
    lo = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass", end_effect="reflect")
    np.testing.assert_allclose(lo[:200], 0.5 * z[:200], atol=0.005)
    # the renormalised ("normalised") mode: exact at the edge for data even about it, biased for odd data
    norm = profile_filter(z, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    assert norm[0] == pytest.approx(0.5 * z[0], abs=0.01)
    odd = profile_filter(np.sin(2 * np.pi * x / lc), cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    assert np.isfinite(odd).all() and odd[0] > 0.5  # zero-order end effect: ~0.61 where 0.5 sin ~ 0.008


def test_areal_bandpass_transmission():
    dx, ls, lc, lam = 0.01, 0.08, 1.0, 0.25
    row, col = np.mgrid[0:300, 0:300]
    z = np.sin(2 * np.pi * (col - row) * dx / (lam * np.sqrt(2)))
    b = areal_filter(z, cutoff_mm=lc, short_cutoff_mm=ls, pixel_size_mm=dx, kind="bandpass")
    assert np.abs(b[120:180, 120:180]).max() == pytest.approx(transmission(ls, lam) - transmission(lc, lam),
                                                             abs=0.01)


def test_nan_and_mask_are_respected():
    rng = np.random.default_rng(0)
    dx, lc = 0.01, 0.3
    row, col = np.mgrid[0:120, 0:150]
    z = np.sin(2 * np.pi * col * dx / 0.7) + 0.1 * rng.standard_normal((120, 150))
    mask = np.ones(z.shape, bool)
    mask[40:70, 50:90] = False
    garbage = z.copy()
    garbage[~mask] = 1e6
    with_nan = z.copy()
    with_nan[~mask] = np.nan
    a = areal_filter(garbage, cutoff_mm=lc, pixel_size_mm=dx, mask=mask, kind="lowpass")
    b = areal_filter(with_nan, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    np.testing.assert_allclose(a, b, equal_nan=True)
    assert np.isnan(a[~mask]).all() and np.isfinite(a[mask]).all()
    assert np.nanmax(np.abs(a)) < 2  # nothing of the 1e6 leaked
    # a constant with holes stays exactly constant (normalised convolution)
    const = np.where(mask, 2.0, np.nan)
    lo = areal_filter(const, cutoff_mm=lc, pixel_size_mm=dx, kind="lowpass")
    np.testing.assert_allclose(lo[mask], 2.0, atol=1e-12)


def test_profile_filter_float32_and_batch():
    z = np.sin(np.arange(3 * 500).reshape(3, 500) * 0.01).astype(np.float32)
    out = profile_filter(z, cutoff_mm=0.8, pixel_size_mm=0.01)
    assert out.dtype == np.float32 and out.shape == (3, 500)


def test_plane_removed_exactly_with_mask_and_nan():
    row, col = np.mgrid[0:80, 0:100].astype(float)
    x, y = col * 0.02, -row * 0.02
    z = 0.3 + 0.05 * x - 0.02 * y
    mask = np.hypot(row - 40, col - 50) < 35
    z_bad = np.where(mask, z, 1e3)
    z_bad[40, 50] = np.nan
    res = remove_form(z_bad, method="plane", mask=mask & np.isfinite(z_bad), pixel_size_mm=0.02)
    assert np.nanmax(np.abs(res)) < 1e-10
    assert np.isnan(res[~mask]).all()


def test_polynomial_form_removed_exactly():
    row, col = np.mgrid[0:60, 0:90].astype(float)
    x, y = col * 0.1, -row * 0.1
    z = 1 + x - 2 * y + 0.3 * x ** 2 - 0.1 * x * y + 0.05 * y ** 2
    assert np.abs(remove_form(z, method="polynomial", degree=2)).max() < 1e-9
    assert np.abs(remove_form(z, method="plane")).max() > 0.1  # a plane cannot remove a quadric
    prof = 2 - 0.5 * np.arange(200) * 0.01
    assert np.abs(remove_form(prof)).max() < 1e-12
    np.testing.assert_allclose(fit_polynomial_form(z, degree=2), z, atol=1e-9)


def test_registry_lists_kinds():
    assert set(FILTER_KINDS) == {"lowpass", "highpass", "bandpass"}


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "median"}, "valid kinds: 'lowpass', 'highpass', 'bandpass'"),
    ({"kind": "bandpass"}, "needs short_cutoff_mm"),
    ({"kind": "bandpass", "short_cutoff_mm": 1.0}, r"short_cutoff_mm \(λs\) must be smaller"),
    ({"short_cutoff_mm": 0.1}, "only used by kind='bandpass'"),
    ({"cutoff_mm": -1.0}, "cutoff_mm must be a positive"),
    ({"pixel_size_mm": None}, "pixel_size_mm must be a positive"),
    ({"end_effect": "wrap"}, "unknown end_effect"),
    ({"mask": np.ones((3, 3), bool)}, r"mask must have the data's shape \(10, 10\)"),
])
def test_errors_name_the_argument(kwargs, match):
    args = {"cutoff_mm": 0.5, "pixel_size_mm": 0.01, **kwargs}
    with pytest.raises(FilterError, match=match):
        areal_filter(np.zeros((10, 10)), **args)


def test_all_invalid_and_form_errors():
    with pytest.raises(FilterError, match="no valid sample"):
        profile_filter(np.full(10, np.nan), cutoff_mm=0.1, pixel_size_mm=0.01)
    with pytest.raises(FilterError, match="unknown form-removal method 'cubic'; valid methods: 'plane'"):
        remove_form(np.zeros((4, 4)), method="cubic")
    with pytest.raises(FilterError, match="needs at least 3 valid samples"):
        remove_form(np.zeros((4, 4)), mask=np.eye(4, dtype=bool) & (np.arange(4) < 2))


@pytest.mark.parametrize("shape, axis", [((300, 200), 0), ((300, 200), 1), ((120,), 0)])
def test_long_kernels_by_fft_equal_the_direct_sum(shape, axis):
    """Kernels beyond FFT_TAPS go through an FFT product: the same numbers as scipy's direct correlation."""
    from scipy import ndimage

    from napari_skinps.roughness.filters import FFT_TAPS, correlate_along, gaussian_weights

    x = np.random.default_rng(3).standard_normal(shape)
    k = gaussian_weights(8.0, 0.065)  # 249 taps, longer than the 120-sample profile too
    assert k.size > FFT_TAPS
    np.testing.assert_allclose(correlate_along(x, k, axis, "constant"),
                               ndimage.correlate1d(x, k, axis=axis, mode="constant", cval=0.0), atol=1e-13)
