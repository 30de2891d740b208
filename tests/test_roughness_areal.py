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
    # slopes: the ROI edge is treated as the array border of the crop (lower-order stencils, no outside pixel)
    assert a["Sdq"] == pytest.approx(b["Sdq"], rel=1e-9) and a["Sdr"] == pytest.approx(b["Sdr"], rel=1e-9)
    assert abs(a["Sdq"] - areal_parameters(garbage, pixel_size_mm=DX, families=["hybrid"])["Sdq"]) > 0.1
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


# --- slopes on sinusoids down to 8 pixels per period: truths in closed form / by quadrature of the analytic gradient
def _sdr_quadrature(grad, lx, ly):
    """100 x mean over one period cell of sqrt(1 + |grad z|^2) - 1, by adaptive quadrature (not the code)."""
    area, _ = integrate.dblquad(lambda yy, xx: np.sqrt(1 + sum(g ** 2 for g in grad(xx, yy))) - 1, 0, lx, 0, ly,
                                epsabs=1e-12, epsrel=1e-10)
    return 100 * area / (lx * ly)


@pytest.mark.parametrize("period_px", [8, 12, 16, 32])
@pytest.mark.parametrize("kind", ["x", "y", "sum", "product"])
def test_sdq_sdr_of_sinusoids_within_1_and_2_percent(period_px, kind):
    n = 192  # whole periods of every wavelength below
    x, y = grid(n, n)
    lx, ly = period_px * DX, 2 * period_px * DX
    kx, ky = 2 * np.pi / lx, 2 * np.pi / ly
    a = 0.8 / kx  # peak slope 0.8 along x (skin slopes reach this)
    if kind == "x":
        z, grad, sdq2 = a * np.sin(kx * x + 0.3), lambda u, v: (a * kx * np.cos(kx * u),), (a * kx) ** 2 / 2
    elif kind == "y":
        z, grad, sdq2 = a * np.sin(kx * y + 0.3), lambda u, v: (a * kx * np.cos(kx * v),), (a * kx) ** 2 / 2
    elif kind == "sum":
        z = a * np.sin(kx * x) + a * np.cos(ky * y)
        grad = lambda u, v: (a * kx * np.cos(kx * u), -a * ky * np.sin(ky * v))  # noqa: E731
        sdq2 = (a * kx) ** 2 / 2 + (a * ky) ** 2 / 2
    else:
        z = a * np.sin(kx * x) * np.sin(ky * y)
        grad = lambda u, v: (a * kx * np.cos(kx * u) * np.sin(ky * v),  # noqa: E731
                             a * ky * np.sin(kx * u) * np.cos(ky * v))
        sdq2 = a ** 2 * (kx ** 2 + ky ** 2) / 4
    r = areal_parameters(z, pixel_size_mm=DX, families=["hybrid"])
    assert r["Sdq"] == pytest.approx(np.sqrt(sdq2), rel=0.01)
    assert r["Sdr"] == pytest.approx(_sdr_quadrature(grad, lx, ly), rel=0.02)


# --- surfaces without relief are refused, tiny real relief is measured
@pytest.mark.parametrize("z", [np.zeros((64, 64)), np.full((64, 64), 7.3), np.full((64, 64), -1e-7)])
def test_constant_map_is_refused(z):
    with pytest.raises(RoughnessError, match="no relief.*constant"):
        areal_parameters(z, pixel_size_mm=DX)


def _plane(n, base_mm):
    x, y = grid(n, n)
    return x, y, base_mm + 0.3 * x - 0.2 * y


@pytest.mark.parametrize("form", ["plane", "polynomial"])
def test_constant_or_plane_flattened_by_form_removal_is_refused_naming_the_roi(form):
    from napari_skinps.roughness.measurement import MeasurementSettings, measure
    from napari_skinps.roughness.settings import MeasurementError

    settings = MeasurementSettings(cutoff_mm=None, form=form, segmentation="none", fractal_methods=())
    for z in (np.full((96, 96), 1.25), _plane(96, 10.0)[2]):
        with pytest.raises(MeasurementError, match="ROI 'map': height_mm has no relief"):
            measure(z, pixel_size_mm=0.065, settings=settings)


def test_one_nanometre_sinusoid_on_a_10_mm_plane_is_measured():
    from napari_skinps.roughness.measurement import MeasurementSettings, measure

    x, _, plane = _plane(256, 10.0)
    a = 1e-6  # 1 nm in mm
    z = plane + a * np.cos(2 * np.pi * x / (32 * DX))  # cos over whole periods: orthogonal to the plane
    rep = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, form="plane", segmentation="none",
                                                                     fractal_methods=()))
    assert rep.rois[0].values["Sq"] == pytest.approx(a / np.sqrt(2), rel=1e-3)
    assert areal_parameters(a * np.cos(2 * np.pi * x / 0.32), pixel_size_mm=DX)["Sq"] == pytest.approx(
        a / np.sqrt(2), rel=1e-6)


# --- ISO 13565-2 construction on a pure sinusoid (closed form of its material ratio curve)
def _sinusoid_rk_truth(amp, width=0.4):
    """For z = A sin, the material ratio curve is c(m) = A cos(pi m), m in [0, 1]: steepest at 50 %, so the
    least-gradient 40 % secants are 0-40 % and 60-100 % (a tie; ISO 13565-2 takes the first). Least-squares line
    over m in [0, L] in closed form; returns Sk, Smr1, Smr2 (%), Svk (Spk = 0: the line starts above A)."""
    L = width
    mean_c = amp * np.sin(np.pi * L) / (np.pi * L)
    mean_mc = amp / L * (L * np.sin(np.pi * L) / np.pi + (np.cos(np.pi * L) - 1) / np.pi ** 2)
    slope = (mean_mc - L / 2 * mean_c) / (L ** 2 / 12)
    upper = mean_c - slope * L / 2
    lower = upper + slope
    assert upper > amp  # -> Smr1 = 0, Spk = 0
    m2 = np.arccos(lower / amp) / np.pi
    a2 = (1 - m2) * lower + amp * np.sin(np.pi * m2) / np.pi  # integral of (lower - c) over [m2, 1]
    return {"Sk": -slope, "Smr1": 0.0, "Smr2": 100 * m2, "Svk": 2 * a2 / (1 - m2), "Spk": 0.0}


@pytest.mark.parametrize("sign", [1, -1])
def test_rk_construction_on_a_pure_sinusoid_closed_form_and_tie_rule(sign):
    amp, p = 0.01, 512  # whole periods, phase 0: z and -z have the same heights (an exact tie of the secants)
    x = np.arange(4096)[None, :] * np.ones((4, 1))
    z = sign * amp * np.sin(2 * np.pi * x / p)
    r = areal_parameters(z, pixel_size_mm=DX, families=["functional"])
    t = _sinusoid_rk_truth(amp)
    assert r["Sk"] == pytest.approx(t["Sk"], rel=1e-3)
    assert r["Svk"] == pytest.approx(t["Svk"], rel=0.01)
    assert r["Smr1"] == t["Smr1"] and r["Spk"] == t["Spk"]  # the first window of the tie: 0-40 %
    assert r["Smr2"] == pytest.approx(t["Smr2"], abs=0.4)  # heights repeat: the empirical curve steps by 2/p


def test_rk_window_is_located_to_0_01_percent():
    # Material ratio curve with one shallow 40 % stretch at 12.345-52.345 % between steep flanks: the least-
    # gradient window is exactly that stretch, so the least-squares line is the stretch itself, Sk = 2.5 (units
    # of 0.01 mm). Searched on a 0.1 % grid the window starts at 12.3 % and takes in 0.045 % of the steep flank:
    # Sk comes out 0.065 % high (worked by hand on the piecewise curve); on the 0.01 % grid 0.001 %.
    a, mr = 12.345, (np.arange(200_000) + 0.5) / 2000.0
    c = np.where(mr < a, 1 + (a - mr), np.where(mr < a + 40, 0.025 * (a + 40 - mr), -(mr - a - 40)))
    z = 0.01 * np.random.default_rng(4).permutation(c).reshape(400, 500)
    r = areal_parameters(z, pixel_size_mm=DX, families=["functional"], reference="none")
    assert r["Sk"] == pytest.approx(0.025, rel=2e-4)
    # the line 0.025 (a + 40 - mr) meets the peak flank 1 + a - mr and the valley flank a + 40 - mr
    upper, lower = 0.025 * (a + 40), 0.025 * (a - 60)
    assert r["Smr1"] == pytest.approx(a + 1 - upper, abs=0.01) and r["Smr2"] == pytest.approx(a + 40 - lower, abs=0.01)
