"""Light calibration from spheres: synthetic mirror and Lambertian spheres with known lights, and the UW
psmImages chrome and gray spheres (real data, ``../shared/data/uw_psmimages``)."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import ring_lights

from napari_skinps.io import native as io
from napari_skinps.calibration.errors import CalibrationError
from napari_skinps.calibration.intensities import light_intensities_from_matte_sphere
from napari_skinps.calibration.lights import LightCalibration, find_highlight, lights_from_chrome_sphere
from napari_skinps.calibration.sphere import fit_sphere_mask, sphere_normals
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.validation.metrics import angular_error_deg

SHAPE = (200, 240)
CENTRE_RC, RADIUS = (97.3, 121.6), 80.4


def _coverage_mask(shape=SHAPE, centre=CENTRE_RC, radius=RADIUS, ss=4) -> np.ndarray:
    """Fraction of each pixel inside the circle (ss × ss supersampling): an anti-aliased silhouette."""
    off = (np.arange(ss) + 0.5) / ss - 0.5
    rr, cc = np.indices(shape, dtype=np.float64)
    cov = np.zeros(shape)
    for dr in off:
        for dc in off:
            cov += (rr + dr - centre[0]) ** 2 + (cc + dc - centre[1]) ** 2 < radius**2
    return cov / ss**2


def _true_normals(shape=SHAPE, centre=CENTRE_RC, radius=RADIUS):
    rr, cc = np.indices(shape, dtype=np.float64)
    x, y = (cc - centre[1]) / radius, -(rr - centre[0]) / radius
    rho2 = x * x + y * y
    return np.stack([x, y, np.sqrt(np.clip(1 - rho2, 0, None))], -1), rho2 < 1


def _mirror_sphere(lights, *, sigma_deg=3.0, gain=1.0, background=0.03, ss=3) -> np.ndarray:
    """(K, H, W) images of a mirror sphere: the reflected view r = 2(n·v)n - v lights a pixel with a Gaussian of
    its angle to the light (a small round source), supersampled ss × ss, clipped at 1 (gain > 1: saturation)."""
    off = (np.arange(ss) + 0.5) / ss - 0.5
    out = np.zeros((len(lights),) + SHAPE)
    for dr in off:
        for dc in off:
            n, inside = _true_normals(centre=(CENTRE_RC[0] - dr, CENTRE_RC[1] - dc))
            r = 2 * n[..., 2:3] * n - np.array([0.0, 0.0, 1.0])
            ang = np.degrees(np.arccos(np.clip(np.einsum("hwc,kc->khw", r, lights), -1, 1)))
            out += inside * (background + gain * np.exp(-0.5 * (ang / sigma_deg) ** 2))
    return np.clip(out / ss**2, 0, 1)


def _angles_deg(a, b) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


LIGHTS = np.vstack([[0.0, 0.0, 1.0], ring_lights(6, 25.0, 10.0), ring_lights(6, 50.0, 40.0)])


# ------------------------------------------------------------------------------------------------ sphere fit
@pytest.mark.parametrize("kind, tol_px", [("coverage", 0.02), ("bool", 0.3)])
def test_sphere_fit_recovers_centre_and_radius(kind, tol_px):
    cov = _coverage_mask()
    mask = cov if kind == "coverage" else cov > 0  # bool like io's `mask > 0`: every touched pixel
    fit = fit_sphere_mask(mask)
    assert np.abs(fit.centre_rc - CENTRE_RC).max() < tol_px
    assert abs(fit.radius_px - RADIUS) < (tol_px if kind == "coverage" else 0.6)  # bool: +0.5 px (touched pixels)
    assert fit.rms_px < 0.3 and fit.n_points > 400


def test_sphere_normals_inside_radius():
    fit = fit_sphere_mask(_coverage_mask())
    n, inside = sphere_normals(fit, SHAPE, max_radius=0.95)
    true, _ = _true_normals()
    assert inside.sum() == pytest.approx(np.pi * (0.95 * RADIUS) ** 2, rel=0.01)
    assert np.nanmax(angular_error_deg(n, true, inside)) < 0.2
    assert np.allclose(np.linalg.norm(n, axis=-1), 1)


# ------------------------------------------------------------------------------------------- chrome: synthetic
@pytest.mark.parametrize("gain", [1.0, 3.0], ids=["unsaturated", "saturated"])
def test_synthetic_chrome_sphere_lights_within_half_degree(gain):
    images = _mirror_sphere(LIGHTS, gain=gain)
    cal = lights_from_chrome_sphere(images, _coverage_mask())
    assert isinstance(cal, LightCalibration) and cal.light_dirs.shape == (13, 3)
    err = _angles_deg(cal.light_dirs, LIGHTS)
    assert err.max() < 0.5, f"max error {err.max():.3f}°"  # measured: unsaturated 0.08°, saturated 0.09°
    assert np.allclose(np.linalg.norm(cal.light_dirs, axis=1), 1)
    assert abs(cal.radius_px - RADIUS) < 0.05 and np.abs(cal.centre_rc - CENTRE_RC).max() < 0.05
    assert (cal.n_plateau_px > 1).all() == (gain > 1)  # saturation plateaus are reported
    assert (cal.blob_area_px > 3).all() and cal.highlights_rc.shape == (13, 2)


def test_highlight_ignores_a_stray_bright_pixel():
    img = _mirror_sphere(LIGHTS[3:4])[0]
    mask = _coverage_mask() > 0.5
    ref = find_highlight(img, mask).position_rc
    img[60, 100] = img.max()  # a speck as bright as the highlight's peak
    h = find_highlight(img, mask)
    assert np.abs(h.position_rc - ref).max() < 1e-9 and h.area_px > 10


# ---------------------------------------------------------------------------------------------- chrome: real
@pytest.fixture(scope="module")
def uw_chrome(shared_data):
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "chrome.txt")
    return acq, lights_from_chrome_sphere(acq.normalised_stack("grey"), acq.mask)


def test_uw_chrome_sphere_against_lights_txt(uw_chrome):
    acq, cal = uw_chrome
    err = _angles_deg(cal.light_dirs, acq.light_dirs)
    # Measured: mean 3.04°, max 8.51° (lights 0 and 1: 5.9° and 8.5°; lights.txt implies highlights 6 and 9 px
    # left of the observed ones). lights.txt is itself an estimate: test_uw_gray_ps_* is the real test.
    assert err.mean() < 3.2 and err.max() < 9.0, f"mean {err.mean():.3f}°, max {err.max():.3f}°"
    assert cal.radius_px == pytest.approx(120.1, abs=0.2) and cal.sphere.rms_px < 0.4
    assert (cal.n_plateau_px > 40).all()  # every UW highlight saturates


@pytest.fixture(scope="module")
def uw_gray(shared_data):
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "gray.txt")
    return acq, acq.normalised_stack("grey")


#: Compared over gray-mask pixels within 0.95 R of the fitted centre (the anti-aliased rim excluded).
PS_MAX_RADIUS = 0.95


def test_uw_gray_ps_with_chrome_lights_at_least_as_accurate_as_lights_txt(uw_chrome, uw_gray):
    _, cal = uw_chrome
    acq, grey = uw_gray
    sphere = fit_sphere_mask(acq.mask)
    truth, inside = sphere_normals(sphere, acq.mask.shape, max_radius=PS_MAX_RADIUS)
    errors = {}
    for name, lights in (("chrome", cal.light_dirs), ("lights.txt", acq.light_dirs)):
        nm = photometric_stereo(grey, lights, mask=acq.mask, method="lsq", dark_fraction=0.05,
                                saturated=acq.saturated("grey"), channel="grey")
        errors[name] = float(np.nanmean(angular_error_deg(nm.normals, truth, inside & acq.mask & nm.mask)))
    # Measured (r < 0.95 R, 33 604 px): chrome lights 4.535°, lights.txt 4.699° (medians 4.06° / 4.19°; whole
    # mask: 5.35° vs 5.68°). With or without the saturation mask alike.
    assert errors["chrome"] <= errors["lights.txt"] + 0.05, errors
    assert errors["chrome"] < 4.6, errors


# ---------------------------------------------------------------------------------------------- intensities
@pytest.mark.parametrize("albedo", ["uniform", "varying"])
def test_intensities_from_synthetic_matte_sphere(albedo):
    rng = np.random.default_rng(6)
    lights = np.vstack([ring_lights(5, 30.0), ring_lights(5, 55.0, 36.0)])
    s_true = np.linspace(0.7, 1.3, 10)
    rng.shuffle(s_true)
    n, inside = _true_normals()
    mask = _coverage_mask()
    rho = np.full(SHAPE, 0.6)
    if albedo == "varying":  # smooth albedo variation over the sphere
        rr, cc = np.indices(SHAPE)
        rho = 0.6 * (1 + 0.3 * np.sin(rr / 17.0) * np.cos(cc / 23.0))
    shading = np.clip(np.einsum("hwc,kc->khw", n, lights), 0, None) * inside
    images = s_true[:, None, None] * rho * shading
    images = np.round((images + rng.normal(0, 0.005, images.shape)).clip(0, None) * 4000) / 4000  # 12-bit-ish
    res = light_intensities_from_matte_sphere(images, lights, mask)
    expected = s_true / s_true.mean()
    assert np.abs(res.intensities / expected - 1).max() < 0.01, res.intensities / expected
    assert res.intensities.mean() == pytest.approx(1.0) and (res.n_pixels > 5000).all()


def test_intensities_of_uw_gray_sphere(uw_gray):
    acq, grey = uw_gray
    res = light_intensities_from_matte_sphere(grey, acq.light_dirs, acq.mask, saturated=acq.saturated("grey"))
    # Measured with lights.txt: 0.972 0.994 0.991 1.007 1.013 1.020 0.992 0.998 0.998 1.006 0.995 1.016
    # (spread 1.3-9 %): the UW lights are equal within ±3 %.
    assert res.intensities.mean() == pytest.approx(1.0)
    assert np.abs(res.intensities - 1).max() < 0.05, res.intensities


# ------------------------------------------------------------------------------------------------ bad input
def test_error_no_highlight_names_the_image():
    images = _mirror_sphere(LIGHTS[:4])
    images[2] = 0.03 * (_coverage_mask() > 0)  # image 2: the environment only, no light
    with pytest.raises(CalibrationError, match=r"image 2: no highlight"):
        lights_from_chrome_sphere(images, _coverage_mask())


def test_error_empty_mask():
    with pytest.raises(CalibrationError, match="mask is empty"):
        fit_sphere_mask(np.zeros(SHAPE, bool))
    with pytest.raises(CalibrationError, match="mask is empty"):
        lights_from_chrome_sphere(_mirror_sphere(LIGHTS[:1]), np.zeros(SHAPE, bool))


@pytest.mark.parametrize("shape", ["square", "ring", "two discs", "clipped"])
def test_error_non_circular_mask(shape):
    rr, cc = np.indices(SHAPE)
    d2 = (rr - 100) ** 2 + (cc - 120) ** 2
    mask = {"square": (abs(rr - 100) < 60) & (abs(cc - 120) < 60),
            "ring": (d2 < 80**2) & (d2 > 40**2),
            "two discs": ((rr - 100) ** 2 + (cc - 60) ** 2 < 40**2) | ((rr - 100) ** 2 + (cc - 180) ** 2 < 40**2),
            "clipped": (rr - 20) ** 2 + (cc - 120) ** 2 < 70**2}[shape]
    with pytest.raises(CalibrationError, match="not circular"):
        fit_sphere_mask(mask)


def test_error_shapes():
    with pytest.raises(CalibrationError, match=r"images must be \(K lights, H, W\)"):
        lights_from_chrome_sphere(np.zeros((2,) + SHAPE + (3,)), _coverage_mask())
    with pytest.raises(CalibrationError, match="light_dirs must be"):
        light_intensities_from_matte_sphere(np.zeros((3,) + SHAPE), np.ones((2, 3)), _coverage_mask())
