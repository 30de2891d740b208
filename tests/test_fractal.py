"""Fractal dimension on fBm surfaces synthesised spectrally (seeded) with known D."""

import numpy as np
import pytest

from napari_skinps.roughness.fractal import FRACTAL_METHODS, FractalResult, fractal_dimension
from napari_skinps.roughness.result import RoughnessError

DX = 0.01  # mm


def fbm_surface(n, D, seed, sq_mm=0.05):
    """Spectral synthesis (Peitgen & Saupe 1988): amplitude ~ f^-(H+1), H = 3 - D, random phases, periodic."""
    rng = np.random.default_rng(seed)
    beta = 2 * (3 - D) + 2
    f = np.hypot(np.fft.fftfreq(n)[:, None], np.fft.rfftfreq(n)[None, :])
    f[0, 0] = 1.0
    amp = f ** (-beta / 2)
    amp[0, 0] = 0.0
    z = np.fft.irfft2(amp * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape)), (n, n))
    return z / z.std() * sq_mm


@pytest.mark.parametrize("D", [2.2, 2.5, 2.8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_power_spectrum_recovers_D(D, seed):
    # measured over seeds 0-9 and D = 2.2, 2.5, 2.8: D - 0.013 <= estimate <= D + 0.035; ±0.045 leaves 0.01
    r = fractal_dimension(fbm_surface(512, D, seed), pixel_size_mm=DX)
    assert isinstance(r, FractalResult) and r.method == "power_spectrum"
    assert r.D == pytest.approx(D, abs=0.045)
    assert r.r_squared > 0.95
    assert r.scale_range_mm == pytest.approx((4 * DX, 512 * DX / 4))
    assert len(r.log_x) == len(r.log_y) >= 3


#: Cube counting's bias against the true D on fbm_surface(512, D, Sq 0.05 mm), bound = measured worst of seeds 0-9
#: plus 0.04: D = 2.2 -> -0.06..-0.11, 2.5 -> -0.24..-0.31, 2.8 -> -0.38..-0.47 (fractal.py's docstring).
CUBE_COUNTING_BIAS_BOUND = {2.2: 0.15, 2.5: 0.35, 2.8: 0.51}


@pytest.mark.parametrize("D", sorted(CUBE_COUNTING_BIAS_BOUND))
def test_cube_counting_is_biased_low_within_the_documented_bound(D):
    # Cube counting (the thesis' method) underestimates D on these surfaces, more so the rougher they are: every
    # estimate lies in [D - bound, D], never above the truth, never below a surface's D = 2.
    est = [fractal_dimension(fbm_surface(512, D, s), pixel_size_mm=DX, method="cube_counting").D for s in range(3)]
    assert all(max(2.0, D - CUBE_COUNTING_BIAS_BOUND[D]) <= d < D for d in est), est


def test_cube_counting_ranks_surfaces_and_gives_2_for_a_plane():
    d = {D: np.mean([fractal_dimension(fbm_surface(512, D, s), pixel_size_mm=DX, method="cube_counting").D
                     for s in range(2)]) for D in (2.2, 2.5, 2.8)}
    assert 2.0 <= d[2.2] < d[2.5] < d[2.8] <= 3.0
    flat = fractal_dimension(np.zeros((129, 129)), pixel_size_mm=DX, method="cube_counting")
    assert flat.D == pytest.approx(2.0) and flat.r_squared == pytest.approx(1.0)
    assert flat.scale_range_mm == pytest.approx((2 * DX, 16 * DX))


def test_mask_nan_and_options():
    z = fbm_surface(256, 2.5, 0)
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
