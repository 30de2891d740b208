"""ISO 25178-2 areal parameters against closed forms and independent numerics (no values from the code)."""

import numpy as np
import pytest
from scipy import integrate

from napari_skinps.roughness.result import RoughnessError, RoughnessResult
from napari_skinps.roughness.areal import (AREAL_FAMILIES, AREAL_PARAMETERS, Smc, Smr, Vm, Vv,
                                           areal_parameters, autocorrelation)

DX = 0.01  # mm


def grid(n_rows, n_cols):
    row, col = np.mgrid[0:n_rows, 0:n_cols].astype(float)
    return col * DX, -row * DX  # x right, y up


def test_sinusoid_height_parameters():
    a, lam = 0.05, 0.64  # 64 pixels per period, 8 periods
    x, _ = grid(128, 512)
    r = areal_parameters(a * np.sin(2 * np.pi * x / lam + 0.1), pixel_size_mm=DX)
    assert r["Sa"] == pytest.approx(2 * a / np.pi, rel=1e-3)
    assert r["Sq"] == pytest.approx(a / np.sqrt(2), rel=1e-4)
    assert r["Ssk"] == pytest.approx(0.0, abs=1e-6)
    assert r["Sku"] == pytest.approx(1.5, rel=1e-4)
    assert r["Sp"] == pytest.approx(a, rel=1e-3) and r["Sv"] == pytest.approx(a, rel=1e-3)
    assert r["Sz"] == pytest.approx(2 * a, rel=1e-3)
    # ACF of a sinusoid is cos(2 pi t / lam): it first reaches s = 0.2 at t = lam acos(0.2) / (2 pi)
    # (the estimate over a finite window is exact only for whole periods of overlap: 2 % tolerance)
    assert r["Sal"] == pytest.approx(lam * np.arccos(0.2) / (2 * np.pi), rel=0.02)
    assert r["Std"] == pytest.approx(90.0, abs=0.5)  # grooves run along y
    assert r.units["Sdr"] == "%" and r.units["Sa"] == "mm" and r.units["Vmp"] == "mm3/mm2"
    assert set(r.values) == set(AREAL_PARAMETERS) - {"Smr", "Smc"}


def test_sdq_sdr_against_analytic_and_numeric_integral():
    a, lam, b, mu = 0.05, 1.28, 0.03, 0.64
    x, y = grid(256, 256)
    z = a * np.sin(2 * np.pi * x / lam) + b * np.cos(2 * np.pi * y / mu)
    r = areal_parameters(z, pixel_size_mm=DX, families=["hybrid"])
    ka, kb = 2 * np.pi * a / lam, 2 * np.pi * b / mu
    assert r["Sdq"] == pytest.approx(np.sqrt(ka ** 2 / 2 + kb ** 2 / 2), rel=0.005)
    area, _ = integrate.dblquad(
        lambda yy, xx: np.sqrt(1 + (ka * np.cos(2 * np.pi * xx / lam)) ** 2
                               + (kb * np.sin(2 * np.pi * yy / mu)) ** 2) - 1, 0, lam, 0, mu)
    sdr_true = 100 * area / (lam * mu)
    assert r["Sdr"] == pytest.approx(sdr_true, rel=0.01)
    assert set(r.values) == {"Sdq", "Sdr"}


def gaussian_random_surface(n, sigma_px, seed):
    """White noise convolved (periodically) with a Gaussian of std sigma: ACF = exp(-r^2 / (4 sigma^2))."""
    rng = np.random.default_rng(seed)
    f2 = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.fftfreq(n)[None, :] ** 2
    kernel_ft = np.exp(-2 * np.pi ** 2 * sigma_px ** 2 * f2)
    return np.real(np.fft.ifft2(np.fft.fft2(rng.standard_normal((n, n))) * kernel_ft))


def test_sal_str_of_isotropic_gaussian_random_surface():
    sigma = 4.0
    sal_true = 2 * sigma * DX * np.sqrt(np.log(5))  # exp(-Sal^2 / (4 sigma^2)) = 0.2
    sal = []
    for seed in range(3):
        r = areal_parameters(gaussian_random_surface(512, sigma, seed), pixel_size_mm=DX, families=["spatial"])
        assert r["Sal"] == pytest.approx(sal_true, rel=0.06)
        assert r["Str"] > 0.85  # isotropic
        assert not r.settings["Str_upper_bound"]
        sal.append(r["Sal"])
    assert np.mean(sal) == pytest.approx(sal_true, rel=0.03)


@pytest.mark.parametrize("lay_deg", [0.0, 30.0, 75.0, 120.0, 161.0])
def test_grooves_give_small_str_and_std_lay_direction(lay_deg):
    x, y = grid(256, 256)
    t = np.deg2rad(lay_deg)
    u = (-x * np.sin(t) + y * np.cos(t)) / 0.2  # across the grooves, groove spacing 0.2 mm
    z = 0.02 * (np.sin(2 * np.pi * u) + 0.3 * np.sin(4 * np.pi * u + 1.0))
    z += 0.002 * np.random.default_rng(0).standard_normal(z.shape)
    r = areal_parameters(z, pixel_size_mm=DX, families=["spatial"])
    assert r["Str"] < 0.1
    assert r.settings["Str_upper_bound"]
    d = (r["Std"] - lay_deg + 90) % 180 - 90
    assert abs(d) < 0.5


def test_material_ratio_and_volumes_of_uniform_surface():
    h = 0.03  # heights uniform in [-h, h]: Smr(c) = (h - c) / 2h, Smc(mr) = h (1 - 2 mr / 100)
    z = np.random.default_rng(0).uniform(-h, h, (400, 500))
    assert Smr(z, 0.01) == pytest.approx(100 * (h - 0.01) / (2 * h), abs=0.3)
    np.testing.assert_allclose(Smr(z, [-h, 0.0, h * 1.01]), [100, 50, 0], atol=0.3)
    np.testing.assert_allclose(Smc(z, [10, 25, 80]), h * (1 - 2 * np.array([0.1, 0.25, 0.8])), atol=0.01 * h)
    # Vm(mr) = (h - c)^2 / 4h, Vv(mr) = (c + h)^2 / 4h with c = Smc(mr)
    assert Vm(z, 10) == pytest.approx(0.01 * h, rel=0.05)
    assert Vv(z, 80) == pytest.approx(0.04 * h, rel=0.03)
    r = areal_parameters(z, pixel_size_mm=DX, families=["functional"], Smr_c_mm=0.01, Smc_mr_percent=25)
    assert r["Vmp"] == pytest.approx(0.01 * h, rel=0.05)
    assert r["Vmc"] == pytest.approx(0.63 * h, rel=0.01)
    assert r["Vvc"] == pytest.approx(0.77 * h, rel=0.01)
    assert r["Vvv"] == pytest.approx(0.04 * h, rel=0.03)
    assert r["Sk"] == pytest.approx(2 * h, rel=0.02)  # the material ratio curve is one straight line
    assert r["Smr1"] < 1 and r["Smr2"] > 99 and r["Spk"] < 0.01 * h and r["Svk"] < 0.01 * h
    assert r["Smr"] == pytest.approx(100 / 3, abs=0.3) and r["Smc"] == pytest.approx(h / 2, abs=0.01 * h)


def test_rk_construction_on_piecewise_linear_material_ratio_curve():
    # Heights whose material ratio curve is: 6 -> 1 over mr 0..10 %, 1 -> -1 over 10..90 %, -1 -> -4 over 90..100 %.
    # By hand (ISO 13565-2): least-gradient 40 % secant = core line c = 1.25 - 0.025 mr -> Sk = 2.5;
    # Smr1 = 9.5 %, Smr2 = 90.833 %; peak triangle height Spk = 4.75, valley Svk = 2.75.
    mr = (np.arange(200_000) + 0.5) / 2000.0
    c = np.piecewise(mr, [mr < 10, (mr >= 10) & (mr < 90), mr >= 90],
                     [lambda m: 1 + (10 - m) * 0.5, lambda m: 1 - (m - 10) / 40, lambda m: -1 - (m - 90) * 0.3])
    z = 0.01 * np.random.default_rng(2).permutation(c).reshape(400, 500)
    r = areal_parameters(z, pixel_size_mm=DX, families=["functional"], reference="none")
    assert r["Sk"] == pytest.approx(0.025, rel=1e-3)
    assert r["Smr1"] == pytest.approx(9.5, abs=0.01) and r["Smr2"] == pytest.approx(90 + 2.5 / 3, abs=0.01)
    assert r["Spk"] == pytest.approx(0.0475, rel=1e-3) and r["Svk"] == pytest.approx(0.0275, rel=1e-3)
    # volumes by hand: Vm(10) = area of the peak triangle / 100 = 0.25; Vv(80) = 0.1875 (units of 0.01 mm)
    assert r["Vmp"] == pytest.approx(0.0025, rel=1e-3) and r["Vvv"] == pytest.approx(0.001875, rel=1e-3)


def test_mask_equals_crop_and_nan_is_excluded():
    x, y = grid(200, 240)
    rng = np.random.default_rng(3)
    z = 0.02 * np.sin(2 * np.pi * x / 0.4) * np.cos(2 * np.pi * y / 0.6) + 0.003 * rng.standard_normal(x.shape)
    mask = np.zeros(z.shape, bool)
    mask[40:160, 30:210] = True
    garbage = np.where(mask, z, 5.0)
    a = areal_parameters(garbage, pixel_size_mm=DX, mask=mask, families=["height", "functional", "hybrid"])
    b = areal_parameters(z[40:160, 30:210], pixel_size_mm=DX, families=["height", "functional", "hybrid"])
    for name in ("Sa", "Sq", "Ssk", "Sku", "Sp", "Sv", "Sz", "Sk", "Spk", "Svk", "Smr1", "Smr2", "Vmp", "Vmc",
                 "Vvc", "Vvv"):
        assert a[name] == pytest.approx(b[name], rel=1e-9), name
    # slopes: central differences on the ROI pixels whose both neighbours are inside the ROI (by hand)
    zz = z[39:161, 29:211]
    gx = (zz[1:-1, 2:] - zz[1:-1, :-2]) / (2 * DX)
    gy = (zz[2:, 1:-1] - zz[:-2, 1:-1]) / (2 * DX)
    g2 = (gx ** 2 + gy ** 2)[1:-1, 1:-1]
    assert a["Sdq"] == pytest.approx(np.sqrt(g2.mean()), rel=1e-9)
    assert a["Sdr"] == pytest.approx(100 * np.mean(np.sqrt(1 + g2) - 1), rel=1e-9)
    with_nan = np.where(mask, z, np.nan)
    c = areal_parameters(with_nan, pixel_size_mm=DX)
    d = areal_parameters(garbage, pixel_size_mm=DX, mask=mask)
    for name in c.values:
        assert c[name] == pytest.approx(d[name], rel=1e-9, abs=1e-12), name
    assert c.settings["n_valid"] == mask.sum()


def test_autocorrelation_is_one_at_zero_lag():
    z = gaussian_random_surface(64, 2.0, 0)
    acf, lag = autocorrelation(z, pixel_size_mm=DX)
    assert acf.shape == (127, 127) and acf[63, 63] == pytest.approx(1.0) and lag == DX
    np.testing.assert_allclose(acf, acf[::-1, ::-1], atol=1e-12, equal_nan=True)  # ACF(t) = ACF(-t)


def test_autocorrelation_with_fewer_lags_is_the_centre_of_the_full_one():
    z = gaussian_random_surface(64, 2.0, 3)[:, :50]
    mask = np.ones(z.shape, bool)
    mask[5:20, 10:30] = False
    full, _ = autocorrelation(z, pixel_size_mm=DX, mask=mask)
    part, _ = autocorrelation(z, pixel_size_mm=DX, mask=mask, max_lag_mm=20 * DX)
    assert part.shape == (41, 41)
    np.testing.assert_allclose(part, full[63 - 20:63 + 21, 49 - 20:49 + 21], rtol=1e-9, atol=1e-12, equal_nan=True)


def test_result_record_is_frozen_and_lists_names():
    r = areal_parameters(gaussian_random_surface(64, 2.0, 0), pixel_size_mm=DX, families=["height"])
    assert isinstance(r, RoughnessResult)
    with pytest.raises(TypeError):
        r.values["Sa"] = 0.0
    with pytest.raises(KeyError, match="available: Sa, Sq"):
        r["Ra"]
    assert r.as_rows()[0] == ("Sa", r["Sa"], "mm")
    assert set(AREAL_FAMILIES) == {"height", "hybrid", "spatial", "functional"}


@pytest.mark.parametrize("kw, match", [
    ({"pixel_size_mm": None}, "pixel_size_mm must be a positive"),
    ({"families": ["height", "texture"]}, r"unknown parameter famil\(ies\) \['texture'\]; valid: height"),
    ({"mask": np.zeros((10, 10), bool)}, "0 valid sample"),
    ({"mask": np.ones((5, 5), bool)}, r"mask must have height_mm's shape \(10, 10\)"),
    ({"acf_threshold": 1.5}, "acf_threshold must be in"),
    ({"p_percent": 90}, "p_percent < q_percent"),
    ({"reference": "plane"}, "reference must be"),
])
def test_errors_name_the_argument(kw, match):
    args = {"pixel_size_mm": DX, **kw}
    with pytest.raises(RoughnessError, match=match):
        areal_parameters(np.random.default_rng(0).standard_normal((10, 10)), **args)


def test_all_nan_and_constant_surface_errors():
    with pytest.raises(RoughnessError, match="0 valid sample"):
        areal_parameters(np.full((8, 8), np.nan), pixel_size_mm=DX)
    with pytest.raises(RoughnessError, match="constant"):
        areal_parameters(np.zeros((8, 8)), pixel_size_mm=DX, families=["spatial"])
    with pytest.raises(RoughnessError, match="mr_percent must be in"):
        Smc(np.zeros((4, 4)), 120)
