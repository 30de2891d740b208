"""Tests for napari_skinps.reconstruction.integration: analytic surfaces with analytic gradients, frame/sign, masks, errors.

Frame: x = column index (right), y up (row index decreasing); p = dz/dx, q = dz/dy = -dz/drow.
Accuracy is the RMS height error after piston (mean) removal divided by the true height range over the mask.
Values measured when the tests were written are noted next to each threshold.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from napari_skinps.reconstruction.integration import INTEGRATORS, IntegrationError, integrate

METHODS = ("dct", "fft", "lsq")


def centred_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates x (right) and y (up) relative to the image centre, float64."""
    row, col = np.mgrid[:h, :w].astype(np.float64)
    return col - (w - 1) / 2, (h - 1) / 2 - row


def gaussian_bump(h=120, w=160, amp=6.0, sigma=14.0, x0=10.0, y0=-5.0, tilt=(0.0, 0.0)):
    """Height (px) of an off-centre Gaussian bump plus a plane, and its analytic gradients (p, q)."""
    x, y = centred_grid(h, w)
    g = amp * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * sigma**2))
    z = g + tilt[0] * x + tilt[1] * y
    return z, -(x - x0) / sigma**2 * g + tilt[0], -(y - y0) / sigma**2 * g + tilt[1]


def sphere_cap(h=120, w=160):
    """Cap of a sphere whose radius is 1.5x the half-diagonal (slopes up to ~0.7), and its gradients."""
    x, y = centred_grid(h, w)
    radius = 1.5 * np.hypot(h / 2, w / 2)
    t = np.sqrt(radius**2 - x**2 - y**2)
    return t, -x / t, -y / t


def rel_rms(height: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    m = np.ones(truth.shape, bool) if mask is None else mask
    d = height[m].astype(np.float64) - (truth[m] - truth[m].mean())
    d -= d.mean()
    return float(np.sqrt(np.mean(d**2)) / np.ptp(truth[m]))


# --------------------------------------------------------------------------------------------------------------
# Accuracy on analytic surfaces
# --------------------------------------------------------------------------------------------------------------
def sinusoid(h=96, w=128, amp=3.0, wavelength=32.0):
    row, col = np.mgrid[:h, :w].astype(np.float64)
    k = 2 * np.pi / wavelength
    x, y = col, -row
    z = amp * np.sin(k * x) * np.sin(k * y)
    return z, amp * k * np.cos(k * x) * np.sin(k * y), amp * k * np.sin(k * x) * np.cos(k * y)


def test_sinusoid_periodic_fft_is_near_exact():
    z, p, q = sinusoid()  # whole number of periods in both directions
    assert rel_rms(integrate(p, q, method="fft", boundary="periodic"), z) < 1e-5  # measured 3.5e-8


@pytest.mark.parametrize(("method", "limit"), [("fft", 5e-3), ("dct", 2e-3), ("lsq", 2e-3)])
def test_sinusoid_default_boundaries(method, limit):
    z, p, q = sinusoid()  # measured: fft (mirror) 1.9e-3, dct 8.0e-4, lsq 8.0e-4
    assert rel_rms(integrate(p, q, method=method), z) < limit


@pytest.mark.parametrize(("method", "limit"), [("fft", 1e-4), ("dct", 1e-3), ("lsq", 1e-3)])
def test_gaussian_bump_on_rectangle(method, limit):
    z, p, q = gaussian_bump()  # measured: fft 6.7e-7, dct 8.3e-5, lsq 8.3e-5
    assert rel_rms(integrate(p, q, method=method), z) < limit


@pytest.mark.parametrize(("method", "limit"), [("fft", 3e-3), ("dct", 1e-4), ("lsq", 1e-4)])
def test_sphere_cap_on_rectangle(method, limit):
    z, p, q = sphere_cap()  # measured: fft 3.8e-4 (non-periodic slopes at the border), dct 3.4e-6, lsq 3.4e-6
    assert rel_rms(integrate(p, q, method=method), z) < limit


def test_circular_mask_lsq_accurate_and_ignores_outside():
    z, p, q = gaussian_bump(tilt=(0.2, -0.1))
    x, y = centred_grid(*z.shape)
    disk = x**2 + y**2 < 50**2
    p_bad, q_bad = np.where(disk, p, np.nan), np.where(disk, q, 1e3)  # garbage outside must not matter
    h = integrate(p_bad, q_bad, method="lsq", mask=disk)
    err_lsq = rel_rms(h, z, disk)
    assert err_lsq < 1e-3  # measured 3.5e-5
    assert np.isnan(h[~disk]).all() and np.isfinite(h[disk]).all()
    # dct/fft see zeroed gradients outside (a flat surround) and are biased near the border: measured 5.9e-2
    err_dct = rel_rms(integrate(p, q, method="dct", mask=disk), z, disk)
    assert err_dct > 10 * err_lsq


def test_lsq_on_full_rectangle_solves_the_dct_problem_on_noisy_field():
    rng = np.random.default_rng(7)
    z, p, q = gaussian_bump(h=60, w=80, sigma=9.0, x0=3.0, y0=2.0)
    p = p + rng.normal(0, 0.05, p.shape)  # non-integrable field: both solve the same least-squares problem
    q = q + rng.normal(0, 0.05, q.shape)
    h_dct = integrate(p, q, method="dct")
    h_direct = integrate(p, q, method="lsq", solver="direct")  # builds the sparse system on the full grid
    assert np.abs(h_dct - h_direct).max() < 1e-4 * np.ptp(h_dct)
    np.testing.assert_array_equal(integrate(p, q, method="lsq"), h_dct)  # cg on a full mask delegates to dct
    almost = np.ones(p.shape, bool)
    almost[0, 0] = False  # one pixel less: the multigrid-CG path; only the corner's neighbourhood changes
    h_cg = integrate(p, q, method="lsq", mask=almost, rtol=1e-9)
    assert np.nanmax(np.abs(h_cg - h_dct)) < 5e-3 * np.ptp(h_dct)  # measured 5.3e-4 (dct vs direct: 1.6e-7)


def test_lsq_cg_matches_direct_on_cut_mask():
    z, p, q = gaussian_bump(h=150, w=180, sigma=20.0, x0=0.0, y0=0.0, tilt=(0.1, 0.2))
    x, y = centred_grid(150, 180)
    mask = (x**2 + y**2 < 70**2) & ~((np.abs(y) < 1.5) & (x > -20))  # a disk with a slit ...
    mask &= ~((np.abs(x - y - 10) < 1.0) & (y > 15) & (y < 50))  # ... a diagonal "hair" ...
    for cx, cy in [(-30, 30), (25, -40), (-45, -10)]:
        mask &= (x - cx) ** 2 + (y - cy) ** 2 > 5**2  # ... and specular holes
    assert mask.sum() > 4000  # large enough for the multigrid path
    h_cg = integrate(p, q, method="lsq", mask=mask, rtol=1e-9)
    h_direct = integrate(p, q, method="lsq", mask=mask, solver="direct")
    assert np.nanmax(np.abs(h_cg - h_direct)) < 1e-5 * np.nanmax(np.abs(h_direct))  # measured 5.7e-8
    assert rel_rms(h_cg, z, mask) < 1e-3  # one component (slit and hair do not cut it through): measured 1.2e-5


# --------------------------------------------------------------------------------------------------------------
# Frame, sign and units
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("masked", [False, True])
def test_plane_tilted_up_right_and_up_top_has_right_sign(method, masked):
    h, w = 60, 80
    row, col = np.mgrid[:h, :w].astype(np.float64)
    truth = 0.3 * col - 0.2 * row  # z grows with column index, falls with row index (rises toward the top)
    p, q = np.full((h, w), 0.3), np.full((h, w), 0.2)  # p = dz/dx, q = dz/dy with y up
    mask = np.ones((h, w), bool)
    if masked:
        mask[:, :5] = mask[-7:, :] = False
    z = integrate(p, q, method=method, mask=mask if masked else None)
    assert np.nanmean(z[:, -1]) > np.nanmean(z[:, 10]) + 10  # right higher than left
    assert np.nanmean(z[0]) > np.nanmean(z[-10]) + 5  # top higher than bottom
    tol = 0.1 if method == "lsq" or not masked else 5.0  # dct/fft with a mask: flat surround bends the plane
    assert np.nanmax(np.abs(z[mask] - (truth[mask] - truth[mask].mean()))) < tol  # measured <= 0.06 unmasked


@pytest.mark.parametrize("method", METHODS)
def test_bump_points_toward_camera(method):
    z, p, q = gaussian_bump(x0=0.0, y0=0.0)
    h = integrate(p, q, method=method)
    assert h[60, 80] > h[5, 5] + 5  # the centre (top of the bump) is higher than the corner


def test_fft_periodic_loses_the_mean_slope_mirror_keeps_it():
    p, q = np.full((40, 50), 0.5), np.zeros((40, 50))
    assert np.abs(integrate(p, q, method="fft", boundary="periodic")).max() < 1e-4
    assert np.ptp(integrate(p, q, method="fft")) > 0.5 * 49 * 0.9


@pytest.mark.parametrize("method", METHODS)
def test_pixel_size_scales_height_exactly(method):
    z, p, q = gaussian_bump()
    x, y = centred_grid(*z.shape)
    mask = x**2 + y**2 < 55**2
    h_px = integrate(p, q, method=method, mask=mask)
    h_mm = integrate(p, q, method=method, mask=mask, pixel_size_mm=0.025)
    np.testing.assert_array_equal(h_mm, h_px * np.float32(0.025))


@pytest.mark.parametrize("method", METHODS)
def test_physical_units_slopes_to_mm(method):
    pixel = 0.02  # mm
    x_px, y_px = centred_grid(100, 120)
    x, y = x_px * pixel, y_px * pixel  # mm
    sigma, amp = 0.3, 0.05  # mm
    z = amp * np.exp(-(x**2 + y**2) / (2 * sigma**2))  # mm
    p, q = -x / sigma**2 * z, -y / sigma**2 * z  # dimensionless slopes
    h = integrate(p, q, method=method, pixel_size_mm=pixel)
    assert rel_rms(h, z) < 1e-3
    assert abs(np.ptp(h) - np.ptp(z)) < 0.01 * np.ptp(z)


# --------------------------------------------------------------------------------------------------------------
# Output conventions, masks and components
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_output_dtype_nan_outside_zero_mean_inside(method):
    z, p, q = sphere_cap(80, 100)
    x, y = centred_grid(80, 100)
    mask = (x**2 + y**2 < 35**2) | (np.abs(x) < 5)
    p_in, q_in = p.astype(np.float32), q.astype(np.float32)
    p_copy = p_in.copy()
    h = integrate(p_in, q_in, method=method, mask=mask)
    assert h.dtype == np.float32 and h.shape == (80, 100)
    assert np.isnan(h[~mask]).all() and np.isfinite(h[mask]).all()
    assert abs(float(h[mask].mean(dtype=np.float64))) < 1e-5 * np.ptp(h[mask])
    np.testing.assert_array_equal(p_in, p_copy)  # inputs untouched
    full = integrate(p, q, method=method)
    assert np.isfinite(full).all() and abs(full.mean(dtype=np.float64)) < 1e-5 * np.ptp(full)
    np.testing.assert_array_equal(integrate(p, q, method=method, mask=np.ones((80, 100), bool)), full)


def test_lsq_disconnected_components_each_zero_mean_and_accurate():
    z, p, q = gaussian_bump(tilt=(0.1, 0.05))
    x, y = centred_grid(*z.shape)
    left = (x + 40) ** 2 + y**2 < 25**2
    right = (x - 35) ** 2 + (y - 10) ** 2 < 30**2
    mask = left | right
    mask[3, 3] = True  # an isolated pixel: no equation, height 0
    h = integrate(p, q, method="lsq", mask=mask)
    assert abs(h[3, 3]) < 1e-6
    for part in (left, right):
        assert abs(float(h[part].mean(dtype=np.float64))) < 1e-5 * np.ptp(z[part])
        assert rel_rms(h, z, part) < 1e-3  # measured ~2e-5 per component
    assert ndimage.label(mask)[1] == 3


@pytest.mark.parametrize("method", ["dct", "fft"])
def test_dct_fft_disconnected_mask_conventions(method):
    z, p, q = gaussian_bump()
    x, _ = centred_grid(*z.shape)
    mask = np.abs(np.abs(x) - 50) < 15  # two vertical bands
    h = integrate(p, q, method=method, mask=mask)
    assert np.isnan(h[~mask]).all() and np.isfinite(h[mask]).all()
    assert abs(float(h[mask].mean(dtype=np.float64))) < 1e-5 * np.ptp(h[mask])


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [(1, 40), (40, 1), (2, 2)])
def test_degenerate_shapes(method, shape):
    p, q = np.full(shape, 1.0), np.full(shape, -1.0)
    h = integrate(p, q, method=method)
    assert h.shape == shape and np.isfinite(h).all()
    if shape[0] == 1:  # a single row: z = column index (+ const); fft rings (Gibbs) near the ends
        np.testing.assert_allclose(np.diff(h[0]), 1.0, atol=0.25 if method == "fft" else 1e-3)


def test_lsq_warns_when_cg_does_not_converge():
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(120, 120)), rng.normal(size=(120, 120))
    mask = np.ones(p.shape, bool)
    mask[40:50, 30:90] = False
    with pytest.warns(RuntimeWarning, match="did not reach"):
        integrate(p, q, method="lsq", mask=mask, rtol=1e-14, maxiter=1)


# --------------------------------------------------------------------------------------------------------------
# Registry and validation
# --------------------------------------------------------------------------------------------------------------
def test_registry_contents():
    assert set(INTEGRATORS) == {"dct", "fft", "lsq"}
    assert all(callable(f) for f in INTEGRATORS.values())
    assert issubclass(IntegrationError, ValueError)


def test_unknown_method_lists_valid_names():
    with pytest.raises(IntegrationError, match=r"unknown integration method 'poisson'.*'dct', 'fft', 'lsq'"):
        integrate(np.zeros((4, 4)), np.zeros((4, 4)), method="poisson")


@pytest.mark.parametrize(
    ("p", "q", "kwargs", "match"),
    [
        (np.zeros((3, 4, 5)), np.zeros((3, 4, 5)), {}, r"p must be a non-empty 2-D"),
        (np.zeros((0, 4)), np.zeros((0, 4)), {}, r"p must be a non-empty 2-D"),
        (np.zeros((4, 4)), np.zeros(4), {}, r"q must be a non-empty 2-D"),
        (np.zeros((4, 4)), np.zeros((4, 5)), {}, r"same shape"),
        (np.zeros((4, 4), complex), np.zeros((4, 4)), {}, r"p must be a real numeric array"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"mask": np.ones((4, 5), bool)}, r"mask must have .* shape"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"mask": np.zeros((4, 4), bool)}, r"mask is empty"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": 0.0}, r"pixel_size_mm must be finite and > 0"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": -0.01}, r"pixel_size_mm must be finite and > 0"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": float("nan")}, r"pixel_size_mm must be finite"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": float("inf")}, r"pixel_size_mm must be finite"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": "0.02"}, r"must be a positive number"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"pixel_size_mm": True}, r"pixel_size_mm must be a positive number"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"method": "fft", "boundary": "zero"}, r"boundary must be"),
        (np.zeros((4, 4)), np.zeros((4, 4)), {"method": "lsq", "solver": "amg"}, r"solver must be"),
    ],
)
def test_invalid_inputs(p, q, kwargs, match):
    with pytest.raises(IntegrationError, match=match):
        integrate(p, q, **kwargs)


@pytest.mark.parametrize("method", METHODS)
def test_non_finite_inside_mask_is_reported_with_count(method):
    p, q = np.zeros((10, 12)), np.zeros((10, 12))
    p[2, 3] = np.nan
    p[4, 4] = np.inf
    with pytest.raises(IntegrationError, match=r"^p has 2 non-finite value\(s\) \(NaN/inf\) inside the mask"):
        integrate(p, q, method=method)
    q2 = q.copy()
    q2[0, 0] = -np.inf
    mask = np.ones((10, 12), bool)
    mask[2, 3] = mask[4, 4] = False  # the NaN/inf of p are now outside the mask: fine
    with pytest.raises(IntegrationError, match=r"^q has 1 non-finite"):
        integrate(p, q2, method=method, mask=mask)
    h = integrate(p, q, method=method, mask=mask)
    assert np.isnan(h[2, 3]) and np.isfinite(h[mask]).all()
