"""Fractal dimension against independent truths: surfaces whose cube count is computed by hand (a plane: D = 2; a
checkerboard: D = 3), and fBm synthesised with a known spectral exponent β, whose D follows from β."""

import numpy as np
import pytest

from napari_skinps.roughness.fractal import (FRACTAL_METHODS, MIN_RELIEF_RATIO, FractalResult,
                                             fractal_dimension)
from napari_skinps.roughness.result import RoughnessError

DX = 0.01  # mm


def dimension_from_exponent(beta):
    """D of a self-affine surface whose isotropic 2D PSD falls as ``f^-β``.

    ``β = 2 (H + 1)`` for Hurst exponent H and ``D = 3 - H`` (B. N. J. Persson et al., J. Phys.: Condens. Matter
    17, R1, 2005: ``C(q) ∝ q^-2(H+1)``; Peitgen & Saupe, *The Science of Fractal Images*, 1988, ch. 2: spectral
    synthesis of a surface with amplitudes ``∝ f^-(H+1)``), so ``D = (8 - β) / 2``.
    """
    return (8.0 - beta) / 2.0


def fbm_surface(n, beta, seed, sq_mm=0.05):
    """Spectral synthesis (Peitgen & Saupe 1988): E|Z(f)|² ∝ f^-β with random Gaussian coefficients, periodic."""
    rng = np.random.default_rng(seed)
    f = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.rfftfreq(n)[None, :])
    f[0, 0] = 1.0
    amp = f ** (-beta / 2)
    amp[0, 0] = 0.0
    z = np.fft.irfft2(amp * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape)), (n, n))
    return z / z.std() * sq_mm


#: β of fBm with D = 2.2, 2.5, 2.8 (D = (8 - β) / 2)
BETAS = (3.6, 3.0, 2.4)


@pytest.mark.parametrize("beta", BETAS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_power_spectrum_recovers_D_from_the_spectral_exponent(beta, seed):
    # Estimator statistics on 512² (seeds 0-99 at β = 3, 0-39 at each β): estimate - D has mean +0.005 and
    # SD 0.013 (range -0.026..+0.035), the same at every β (the error is the seed's, not β's); ±0.05 (issue 14's
    # accuracy) = |mean| + 3.5 SD, so a correct estimator fails a seed with probability ~5e-4.
    D = dimension_from_exponent(beta)
    r = fractal_dimension(fbm_surface(512, beta, seed), pixel_size_mm=DX)
    assert isinstance(r, FractalResult) and r.method == "power_spectrum"
    assert r.D == pytest.approx(D, abs=0.05) and r.warning == ""
    assert r.r_squared > 0.95
    assert r.scale_range_mm == pytest.approx((4 * DX, 512 * DX / 4))
    assert len(r.log_x) == len(r.log_y) >= 3


def _cube_count(n_cells, sizes, per_box):
    """N(ε) by hand: (n_cells / s)² boxes of s cells per side, each spanning ``per_box(s)`` cubes."""
    return np.array([(n_cells // s) ** 2 * per_box(s) for s in sizes], dtype=float)


def test_cube_counting_of_a_tilted_plane_is_2():
    # z = 3x + 2y (x, y in mm): over a box of side ε the plane rises 5ε from its lowest corner, which lies on a
    # cube boundary (heights exact in binary at Δx = 0.25 mm), so every box spans 5 + 1 cubes: N = 6 (128/s)²
    dx = 0.25
    r, c = np.mgrid[0:129, 0:129] * dx
    res = fractal_dimension(3 * c + 2 * r, pixel_size_mm=dx, method="cube_counting")
    sizes = (2, 4, 8, 16)  # default: powers of two up to 1/8 of the 128 cells
    np.testing.assert_allclose(np.exp(res.log_y), _cube_count(128, sizes, lambda s: 6), rtol=1e-12)
    assert res.D == pytest.approx(2.0, abs=1e-12) and res.r_squared == pytest.approx(1.0)
    assert res.scale_range_mm == pytest.approx((2 * dx, 16 * dx))
    flat = fractal_dimension(np.zeros((129, 129)), pixel_size_mm=DX, method="cube_counting")
    assert flat.D == pytest.approx(2.0, abs=1e-12)


def test_cube_counting_of_a_checkerboard_is_3():
    # heights alternate 0 / A pixel to pixel, so every box holds both: it spans floor(A/ε) + 1 cubes. With
    # A = 31 Δx that is 32/s for s = 2, 4, 8, 16 (15+1, 7+1, 3+1, 1+1): N = (128/s)² 32/s ∝ ε^-3, a volume-filling
    # surface, D = 3 exactly.
    r, c = np.mgrid[0:129, 0:129]
    board = ((r + c) % 2).astype(float)
    res = fractal_dimension(31 * DX * board, pixel_size_mm=DX, method="cube_counting")
    np.testing.assert_allclose(np.exp(res.log_y), _cube_count(128, (2, 4, 8, 16), lambda s: 32 // s), rtol=1e-9)
    assert res.D == pytest.approx(3.0, abs=1e-9) and res.r_squared == pytest.approx(1.0)
    # a low board (A = 5 Δx: 3, 2, 1, 1 cubes per box) lies between: D = -slope of the least-squares line through
    # the hand counts
    sizes = np.array([2, 4, 8, 16])
    counts = _cube_count(128, sizes, lambda s: 5 // s + 1)
    expected = -np.polyfit(np.log(sizes * DX), np.log(counts), 1)[0]
    low = fractal_dimension(5 * DX * board, pixel_size_mm=DX, method="cube_counting")
    np.testing.assert_allclose(np.exp(low.log_y), counts, rtol=1e-9)
    assert low.D == pytest.approx(expected, abs=1e-9) and 2.0 < expected < 3.0


def test_cube_counting_is_biased_low_and_ordered_on_fbm():
    # Cube counting (the thesis' method) underestimates D on fBm (Dubuc et al. 1989), so the truth bounds it from
    # above and a surface's D = 2 from below; it still ranks the surfaces: a rougher spectrum, a larger estimate.
    for seed in range(3):
        est = [fractal_dimension(fbm_surface(512, beta, seed), pixel_size_mm=DX, method="cube_counting").D
               for beta in BETAS]
        truth = [dimension_from_exponent(beta) for beta in BETAS]
        assert all(2.0 <= d < D for d, D in zip(est, truth)), (seed, est)
        assert est[0] < est[1] < est[2], (seed, est)


def test_mask_nan_and_options():
    z = fbm_surface(256, 3.0, 0)
    z[:10] = np.nan
    r = fractal_dimension(z, pixel_size_mm=DX, method="cube_counting", box_sizes_px=(2, 4, 8))
    assert np.isfinite(r.D) and r.scale_range_mm == pytest.approx((0.02, 0.08))
    r = fractal_dimension(z, pixel_size_mm=DX, wavelength_range_mm=(0.05, 0.5))
    assert np.isfinite(r.D) and r.scale_range_mm == (0.05, 0.5)


@pytest.mark.parametrize("kw, match", [
    ({"method": "variogram"}, "unknown fractal method 'variogram'; valid methods: power_spectrum, cube_counting"),
    ({"pixel_size_mm": -1}, "pixel_size_mm must be a positive"),
    ({"wavelength_range_mm": (0.5, 0.05)}, r"wavelength_range_mm must be \(shortest, longest\)"),
    ({"method": "cube_counting", "box_sizes_px": (2, 4)}, "box_sizes_px needs >= 3 sizes"),
])
def test_errors(kw, match):
    args = {"pixel_size_mm": DX, **kw}
    with pytest.raises(RoughnessError, match=match):
        fractal_dimension(np.random.default_rng(0).standard_normal((64, 64)), **args)
    assert set(FRACTAL_METHODS) == {"power_spectrum", "cube_counting"}


@pytest.mark.parametrize("beta", BETAS)
def test_at_skin_scale_power_spectrum_holds_D_and_cube_counting_is_flagged_with_the_reason(beta):
    """Sq 10 µm on 65 µm pixels (skin on this rig): cube counting returns ~2.04 whatever D, so it says why and
    measure() reports NaN and the reason; the power spectrum still recovers D within ±0.05."""
    from napari_skinps.roughness.measurement import MeasurementSettings, measure

    D, px = dimension_from_exponent(beta), 0.065
    z = fbm_surface(512, beta, 0, sq_mm=0.010)
    cube = fractal_dimension(z, pixel_size_mm=px, method="cube_counting")
    assert cube.relief_ratio < MIN_RELIEF_RATIO and "count boxes" in cube.warning
    psd = fractal_dimension(z, pixel_size_mm=px)
    assert psd.D == pytest.approx(D, abs=0.05) and psd.warning == ""
    rep = measure(z, pixel_size_mm=px, settings=MeasurementSettings(cutoff_mm=None, form="none",
                                                                    segmentation="none"))
    r = rep.roi("map")
    assert np.isnan(r["D_cube_counting"]) and r["D_power_spectrum"] == pytest.approx(D, abs=0.05)
    assert any("D_cube_counting not reported" in w and "box sides" in w for w in rep.warnings)


def test_cube_counting_with_relief_is_reported():
    # the same surfaces with heights spanning several box sides per box: no warning (still biased low, above)
    z = fbm_surface(256, 3.0, 1, sq_mm=0.2)
    r = fractal_dimension(z, pixel_size_mm=DX, method="cube_counting")
    assert r.relief_ratio > MIN_RELIEF_RATIO and r.warning == ""


def test_a_spectrum_that_is_no_power_law_is_flagged():
    # one sinusoid: all power at one wavelength, the log-log fit over 4 px .. 1/4 of the side is no line
    _, x = np.indices((256, 256)) * DX
    r = fractal_dimension(0.01 * np.sin(2 * np.pi * x / 0.3), pixel_size_mm=DX)
    assert not 2 <= r.D <= 3 and "no power law" in r.warning
