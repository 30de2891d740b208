"""surfalize (test-only oracle) against our ISO 25178-2 parameters and X3P writer, on seeded random surfaces.

surfalize works in µm (heights and steps); we work in mm, so heights/steps are multiplied by 1000 and lengths /
volumes compared after the same conversion. Where the definitions agree the values must agree to the stated
tolerances; where they differ (docs/measurement.md, "Differences from surfalize") the difference itself is
checked against its analytic value.
"""

import warnings

import numpy as np
import pytest
from scipy import ndimage

# surfalize is a test dependency (pyproject extra "testing"): a missing oracle is an error, never a skip
from surfalize import Surface

from napari_skinps.io.x3p import write_x3p
from napari_skinps.roughness.areal import areal_parameters

DX = 0.01  # mm
UM = 1000.0  # mm -> µm


def _filtered_noise(seed, n=200, sigma=(4.0, 4.0)):
    z = ndimage.gaussian_filter(np.random.default_rng(seed).standard_normal((n, n)), sigma)
    return 0.01 * z / z.std()


def _sinusoid_sum(seed, n=200):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:n, :n] * DX
    z = np.zeros((n, n))
    for _ in range(4):
        lam, th, a, ph = rng.uniform(0.2, 0.8), rng.uniform(0, np.pi), rng.uniform(0.002, 0.01), rng.uniform(0, 6.3)
        z += a * np.sin(2 * np.pi * (x * np.cos(th) + y * np.sin(th)) / lam + ph)
    return z


def _skewed(seed):
    return 0.001 * np.exp(100 * _filtered_noise(seed))  # strongly positive skew (Ssk ~ 5), long peak tail


SURFACES = {
    "noise_iso_s0": lambda: _filtered_noise(0),
    "noise_iso_s1": lambda: _filtered_noise(1, sigma=(6.0, 6.0)),
    "noise_aniso_s2": lambda: _filtered_noise(2, sigma=(3.0, 9.0)),
    "sines_s3": lambda: _sinusoid_sum(3),
    "sines_s4": lambda: _sinusoid_sum(4),
    "skewed_s5": lambda: _skewed(5),
}


def _both(z):
    ours = areal_parameters(z, pixel_size_mm=DX)
    return ours, Surface(z * UM, DX * UM, DX * UM)


def _sf(surface, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # surfalize warns when Str is undefined
        return float(getattr(surface, name)())


def _scale(unit):
    return UM if unit in ("mm", "mm3/mm2") else 1.0


@pytest.mark.parametrize("surface", SURFACES)
def test_height_parameters_identical(surface):
    ours, sf = _both(SURFACES[surface]())
    for name in ("Sa", "Sq", "Ssk", "Sku", "Sp", "Sv", "Sz"):
        assert ours[name] * _scale(ours.units[name]) == pytest.approx(_sf(sf, name), rel=1e-9, abs=1e-12), name


# (relative tolerance, absolute tolerance in surfalize units). Material-ratio parameters: surfalize samples the
# curve at 10 000 quantiles and integrates with the trapezoid rule to the nearest sample; we sample it at 0.01 %
# steps (10 001 points) for the line and take exact means of the heights for the areas. Largest differences
# measured on the six surfaces (docs/measurement.md): Sk 0.013 %, Spk 0.24 %, Svk 1.2 %, Smr1/Smr2 0.008 pp,
# Vmp 0.5 %, Vmc/Vvc/Vvv 0.05 %; on the pure sinusoid below Svk 2.6 % and Smr1 0.30 pp (surfalize's sampling).
FUNCTIONAL_TOL = {"Sk": (0.001, 0), "Spk": (0.005, 0), "Svk": (0.03, 0), "Smr1": (0, 0.3), "Smr2": (0, 0.05),
                  "Vmp": (0.01, 0), "Vmc": (0.002, 0), "Vvc": (0.002, 0), "Vvv": (0.002, 0)}


@pytest.mark.parametrize("surface", SURFACES)
def test_functional_and_volume_parameters_match(surface):
    ours, sf = _both(SURFACES[surface]())
    for name, (rel, abs_) in FUNCTIONAL_TOL.items():
        ref = _sf(sf, name)
        assert ours[name] * _scale(ours.units[name]) == pytest.approx(ref, rel=rel, abs=abs_), name


def test_functional_tolerances_are_tight_enough_to_see_the_secant_line():
    # The ISO 13565-2 equivalent line is the least-squares line over the central 40 % (surfalize, and ours); the
    # least-gradient secant alone, which only locates that region, gives Smr1 off by > 0.5 % on these surfaces:
    # the Smr1 tolerance above (0.3 percentage points) would catch a regression to the secant.
    z = _filtered_noise(0)
    hs = np.sort((z - z.mean()).ravel())
    mr = np.linspace(0, 100, 1001)
    c = np.quantile(hs, 1 - mr / 100)
    slopes = (c[400:] - c[:-400]) / 40.0
    j = int(np.argmin(np.abs(slopes)))
    secant_upper = c[j] - slopes[j] * mr[j]
    smr1_secant = 100.0 * np.mean(hs >= secant_upper)
    assert abs(smr1_secant - _sf(_both(z)[1], "Smr1")) > 0.5


def test_rk_of_a_pure_sinusoid_matches_surfalize_and_keeps_the_first_of_tied_windows():
    # The material ratio curve A cos(π mr) is steepest at 50 %: the least-gradient 40 % windows 0-40 % and
    # 60-100 % tie. surfalize compares the secants exactly, so for -z rounding may send it to the mirrored window
    # (Spk and Svk swap); ours treats rounding-level differences as a tie and takes the first (ISO 13565-2).
    x = np.arange(2048)[None, :] * np.ones((64, 1))
    z = 0.01 * np.sin(2 * np.pi * x / 256)
    ours, sf = _both(z)
    # Smr1: the line starts above the maximum (closed form 0); surfalize reads its 10 000-sample curve -> 0.3003
    tol = {**FUNCTIONAL_TOL, "Smr1": (0, 0.31)}
    for name, (rel, abs_) in tol.items():
        assert ours[name] * _scale(ours.units[name]) == pytest.approx(_sf(sf, name), rel=rel, abs=abs_), name
    assert ours["Smr1"] == 0.0 and ours["Spk"] == 0.0
    flipped = areal_parameters(-z, pixel_size_mm=DX)
    for name in FUNCTIONAL_TOL:
        assert flipped[name] == pytest.approx(ours[name], rel=1e-9, abs=1e-15), name


@pytest.mark.parametrize("surface", ["noise_iso_s0", "noise_iso_s1", "noise_aniso_s2", "skewed_s5"])
def test_sal_str_match_where_the_acf_decays_in_every_direction(surface):
    ours, sf = _both(SURFACES[surface]())
    assert not ours.settings["Str_upper_bound"]
    assert ours["Sal"] * UM == pytest.approx(_sf(sf, "Sal"), rel=0.01)
    assert ours["Str"] == pytest.approx(_sf(sf, "Str"), rel=0.02)


def test_str_of_a_groove_texture_is_an_upper_bound_where_surfalize_gives_nan():
    # grooves along x: the ACF does not decay along x inside the field
    y, x = np.mgrid[:200, :200] * DX
    z = 0.01 * np.sin(2 * np.pi * y / 0.3) + 0.0005 * _filtered_noise(6, sigma=(1.0, 1.0))
    ours, sf = _both(z)
    assert ours.settings["Str_upper_bound"] and ours["Str"] < 0.1
    assert np.isnan(_sf(sf, "Str"))
    assert ours["Sal"] * UM == pytest.approx(_sf(sf, "Sal"), rel=0.01)  # the fastest decay is defined in both


@pytest.mark.parametrize("period_px", [8, 10, 20])
@pytest.mark.parametrize("axis", [0, 1])
def test_sdq_differs_by_the_difference_scheme(period_px, axis):
    # Ours: 7-point (6th-order) central differences; surfalize: forward differences. For z = A sin(2π x / λ)
    # the forward difference scales the slope by sin(πk)/(πk) (k = Δx/λ: -2.6 % at 8 px per period); ours is
    # within 1 % of the continuous Sdq = A ω / √2 down to 8 px per period (array borders included).
    n = 240
    idx = np.indices((n, n))[axis]
    z = 0.005 * np.sin(2 * np.pi * idx / period_px)
    ours, sf = _both(z)
    k = 1.0 / period_px
    exact = 2 * np.pi * 0.005 / (period_px * DX) / np.sqrt(2)  # continuous Sdq = A ω / √2
    assert ours["Sdq"] == pytest.approx(exact, rel=0.01)
    assert _sf(sf, "Sdq") == pytest.approx(exact * np.sin(np.pi * k) / (np.pi * k), rel=0.01)


@pytest.mark.parametrize("surface", ["noise_iso_s1", "sines_s3"])
def test_sdq_sdr_agree_on_smooth_surfaces(surface):
    # correlation lengths >= ~8 px: the schemes agree within 1 % (Sdq) and 2 % (Sdr)
    z = SURFACES[surface]()
    ours, sf = _both(z)
    assert ours["Sdq"] == pytest.approx(_sf(sf, "Sdq"), rel=0.01)
    assert ours["Sdr"] == pytest.approx(_sf(sf, "Sdr"), rel=0.02)


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 75.0, 120.0])
def test_std_is_the_lay_and_its_spectral_peak_matches_surfalize(theta_deg):
    # grooves whose *normal* points at theta (y up): spectrum peaks at theta, the lay is theta + 90
    n = 256
    rows, cols = np.mgrid[:n, :n]
    x, y = cols * DX, -rows * DX
    t = np.deg2rad(theta_deg)
    z = 0.01 * np.sin(2 * np.pi * (x * np.cos(t) + y * np.sin(t)) / 0.16) + 0.001 * _filtered_noise(7, n=n)
    ours, sf = _both(z)
    peak = ours.settings["Std_spectrum_peak_deg"]
    assert 0.0 <= peak < 180.0
    d = (peak - _sf(sf, "Std") + 90.0) % 180.0 - 90.0
    assert abs(d) <= 1.0
    lay = theta_deg + 90.0
    assert abs((ours["Std"] - lay + 90.0) % 180.0 - 90.0) <= 1.0  # circular difference in [0, 180)


@pytest.mark.parametrize("data_type", ["D", "F"])
def test_x3p_reads_back_in_surfalize_with_same_step_and_heights(tmp_path, data_type):
    z = _filtered_noise(8, n=150)[:120]  # not square: catches a row/column swap
    z[5, 7] = np.nan
    path = write_x3p(tmp_path / "s.x3p", z, pixel_size_mm=0.0125, data_type=data_type)
    s = Surface.load(path)
    assert s.step_x == pytest.approx(12.5, rel=1e-12) and s.step_y == pytest.approx(12.5, rel=1e-12)
    assert s.data.shape == z.shape  # rows = Y, columns = X, no flip
    assert np.array_equal(np.isnan(s.data), np.isnan(z))
    tol = 1e-12 if data_type == "D" else 1e-7
    np.testing.assert_allclose(s.data[~np.isnan(z)], z[~np.isnan(z)] * UM, rtol=tol, atol=0)
    # and the parameters of the loaded surface are ours (after filling the one invalid point)
    zf = np.where(np.isnan(z), np.nanmean(z), z)
    s2 = Surface.load(write_x3p(tmp_path / "f.x3p", zf, pixel_size_mm=0.0125))
    assert areal_parameters(zf, pixel_size_mm=0.0125)["Sq"] * UM == pytest.approx(s2.Sq(), rel=1e-9)
