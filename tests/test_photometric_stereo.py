"""Photometric stereo against analytic spheres and the DiLiGenT ball (loaded by hand: the estimator alone).

The real data through the project's importers, pipeline and CLI: ``test_real_data.py``; normals ↔ gradients:
``test_gradients.py``.
"""

from __future__ import annotations


import cv2
import numpy as np
import pytest
import scipy.io

from napari_skinps.acquisition import Acquisition
from napari_skinps.reconstruction.photometric_stereo import (
    PS_METHODS,
    NormalMap,
    PhotometricStereoError,
    photometric_stereo,
)
from napari_skinps.validation.metrics import angular_error_deg


# ---------------------------------------------------------------------------------------------- helpers
def sphere(shape=(96, 112), radius=40.0):
    """Unit normals (H, W, 3) of a sphere (x right, y up, z to camera) and its (H, W) mask."""
    rows, cols = np.indices(shape, dtype=np.float64)
    x = (cols - (shape[1] - 1) / 2) / radius
    y = -(rows - (shape[0] - 1) / 2) / radius
    mask = x * x + y * y < 0.97  # stop short of the silhouette (nz > 0.17)
    z = np.sqrt(np.clip(1 - x * x - y * y, 0, None))
    n = np.stack([x, y, z], -1)
    n[~mask] = (0, 0, 1)
    return n, mask


def ring(n, slant_deg, azimuth0_deg=0.0):
    """``n`` unit light directions at one slant from the view axis, evenly spaced in azimuth."""
    az = np.radians(azimuth0_deg + 360.0 * np.arange(n) / n)
    s = np.radians(slant_deg)
    return np.stack([np.sin(s) * np.cos(az), np.sin(s) * np.sin(az), np.full(n, np.cos(s))], -1)


SKIN_RIG = ring(4, 40.0)  # the skin rig: 4 lights at 40° slant, azimuths 0/90/180/270


def render(normals, mask, L, albedo=0.7):
    """Lambertian images (K, H, W) float32: albedo · max(0, n·l), 0 outside the mask."""
    shading = np.einsum("kc,hwc->khw", L, normals)
    return (albedo * np.clip(shading, 0, None) * mask).astype(np.float32), shading


def mean_error(nm: NormalMap, normals_gt, where):
    return float(np.nanmean(angular_error_deg(nm.normals, normals_gt, where)))


# --------------------------------------------------------------------------------------- analytic spheres
@pytest.mark.parametrize("L", [ring(3, 30.0), SKIN_RIG, np.vstack([ring(6, 25.0), ring(6, 50.0, 30.0)])],
                         ids=["3 lights", "4 lights (skin rig)", "12 lights"])
@pytest.mark.parametrize("method", ["lsq", "robust"])
def test_sphere_noise_free(L, method):
    n_gt, mask = sphere()
    images, shading = render(n_gt, mask, L)
    nm = photometric_stereo(images, L, mask=mask, method=method)
    assert nm.normals.dtype == np.float32 and nm.albedo.dtype == np.float32 and nm.n_lights.dtype == np.uint16
    # Observations darker than dark_fraction × the pixel's brightest are shadows (lsq: 0, i.e. exactly 0 here),
    # but shadow rejection keeps the 3 brightest observations above 0 where it would leave fewer.
    threshold = PS_METHODS[method].default_dark_fraction * shading.max(axis=0)
    lit, positive = (shading > threshold).sum(0), (shading > 0).sum(0)
    expected = np.where((lit < 3) & (positive >= 3), 3, lit)
    clear = mask & np.all(np.abs(shading - threshold) > 1e-6, axis=0)
    np.testing.assert_array_equal(nm.mask[clear], expected[clear] >= 3)
    if method == "lsq" or len(L) <= 6:
        np.testing.assert_array_equal(nm.n_lights[clear], expected[clear])
    else:  # robust also trims the darkest / brightest of the redundant observations, keeping at least 6
        used, want = nm.n_lights[clear & nm.mask], expected[clear & nm.mask]
        assert np.all(used <= want) and np.all(used >= np.minimum(want, 6))
    assert nm.mask[mask].mean() > 0.6
    assert mean_error(nm, n_gt, nm.mask) < 0.1
    np.testing.assert_allclose(nm.albedo[nm.mask], 0.7, atol=1e-4)
    # outside the input mask: the documented fill values
    assert not nm.mask[~mask].any() and np.all(nm.albedo[~mask] == 0) and np.all(nm.n_lights[~mask] == 0)
    np.testing.assert_array_equal(nm.normals[~mask], np.broadcast_to([0, 0, 1], (int((~mask).sum()), 3)))


def test_mask_gives_the_same_result_inside_and_defaults_outside():
    n_gt, mask = sphere()
    images, _ = render(n_gt, mask, SKIN_RIG)
    full = photometric_stereo(images, SKIN_RIG)
    masked = photometric_stereo(images, SKIN_RIG, mask=mask)
    np.testing.assert_allclose(masked.normals[mask], full.normals[mask], atol=1e-6)
    np.testing.assert_array_equal(masked.n_lights[mask], full.n_lights[mask])
    assert not full.mask[~mask].any()  # black background: no usable light


def test_attached_shadows_many_lights_are_rejected():
    rng = np.random.default_rng(1)
    L = np.vstack([ring(8, 20.0), ring(8, 50.0, 22.5), ring(8, 75.0)])  # includes grazing lights
    n_gt, mask = sphere()
    images, shading = render(n_gt, mask, L)
    noise_free = photometric_stereo(images, L, mask=mask)
    assert mean_error(noise_free, n_gt, noise_free.mask) < 0.1
    np.testing.assert_array_equal(noise_free.n_lights[mask], (shading > 0).sum(0)[mask])

    noisy = images + rng.normal(0.0, 0.002, images.shape).astype(np.float32) * mask
    nm = photometric_stereo(noisy, L, mask=mask, dark_fraction=0.05)
    # Pixels where every light is clearly lit (> 10 % of the brightest) or clearly in shadow (n·l < -0.02).
    rel = shading / shading.max(axis=0, keepdims=True)
    known = mask & np.all((rel > 0.1) | (shading < -0.02), axis=0)
    assert known.sum() > 1000
    np.testing.assert_array_equal(nm.n_lights[known], (shading > 0).sum(0)[known])
    assert nm.mask[mask].all()
    assert mean_error(nm, n_gt, mask) < 0.3
    # Only rejecting values <= 0 keeps half the shadowed (noise-only) observations: clearly worse.
    assert mean_error(photometric_stereo(noisy, L, mask=mask, dark_fraction=0.0), n_gt, mask) > 0.5


def test_saturated_observations_are_rejected():
    L = np.vstack([ring(4, 30.0), ring(4, 55.0, 45.0)])
    n_gt, mask = sphere()
    images, _ = render(n_gt, mask, L)
    level = np.float32(0.63)
    saturated = images >= level
    assert 0.05 < saturated.any(0)[mask].mean() < 0.9
    clipped = np.minimum(images, level)
    nm = photometric_stereo(clipped, L, mask=mask, saturated=saturated)
    assert mean_error(nm, n_gt, nm.mask) < 0.1
    assert nm.mask[mask].mean() > 0.9
    lit = (images > 0).sum(0)
    np.testing.assert_array_equal(nm.n_lights[nm.mask], (lit - saturated.sum(0))[nm.mask])
    assert mean_error(photometric_stereo(clipped, L, mask=mask), n_gt, nm.mask) > 0.5  # measured 0.81°


def test_robust_beats_lsq_with_specular_outliers():
    rng = np.random.default_rng(7)
    k = 40
    slant = np.radians(rng.uniform(10, 60, k))
    az = rng.uniform(0, 2 * np.pi, k)
    L = np.stack([np.sin(slant) * np.cos(az), np.sin(slant) * np.sin(az), np.cos(slant)], -1)
    n_gt, mask = sphere()
    images, _ = render(n_gt, mask, L)
    half = L + np.array([0, 0, 1.0])
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    specular = 1.5 * np.clip(np.einsum("kc,hwc->khw", half, n_gt), 0, None) ** 400  # sharp Blinn–Phong highlights
    noisy = (images + (specular * mask).astype(np.float32)
             + rng.normal(0, 0.003, images.shape).astype(np.float32) * mask)
    err_lsq = mean_error(photometric_stereo(noisy, L, mask=mask), n_gt, mask)
    rob = photometric_stereo(noisy, L, mask=mask, method="robust")
    err_rob = mean_error(rob, n_gt, mask)
    assert err_lsq > 2.0  # the highlights really hurt least squares
    assert err_rob < 0.5 and err_rob < 0.2 * err_lsq
    assert rob.mask[mask].all() and 6 <= rob.n_lights[mask].min() and rob.n_lights[mask].max() < k


@pytest.mark.parametrize("L", [ring(3, 35.0), SKIN_RIG], ids=["3 lights", "4 lights"])
def test_robust_degrades_to_lsq_with_rejection_for_few_lights(L):
    rng = np.random.default_rng(3)
    n_gt, mask = sphere()
    images, _ = render(n_gt, mask, L)
    images += rng.normal(0, 0.003, images.shape).astype(np.float32) * mask
    rob = photometric_stereo(images, L, mask=mask, method="robust")
    dark = PS_METHODS["robust"].default_dark_fraction
    lsq = photometric_stereo(images, L, mask=mask, method="lsq", dark_fraction=dark)
    np.testing.assert_array_equal(rob.normals, lsq.normals)
    np.testing.assert_array_equal(rob.n_lights, lsq.n_lights)


def test_non_unit_lights_are_normalised_and_inputs_converted():
    n_gt, mask = sphere()
    images, _ = render(n_gt, mask, SKIN_RIG)
    ref = photometric_stereo(images, SKIN_RIG, mask=mask)
    scaled = photometric_stereo(images.astype(np.float64), SKIN_RIG * np.array([[2.0], [0.5], [3.0], [1.0]]),
                                mask=mask.astype(np.uint8), channel="red")
    np.testing.assert_allclose(scaled.normals, ref.normals, atol=1e-6)
    assert scaled.channel == "red"


def test_registry_names_and_unknown_method():
    assert {"lsq", "robust", "Woodham1980", "trimmed_irls_Tukey"} <= set(PS_METHODS)
    assert PS_METHODS["lsq"].func is PS_METHODS["Woodham1980"].func
    n_gt, mask = sphere((8, 8), 3.0)
    images, _ = render(n_gt, mask, SKIN_RIG)
    with pytest.raises(PhotometricStereoError, match=r"method='magic'.*valid methods are.*'lsq'.*'robust'"):
        photometric_stereo(images, SKIN_RIG, method="magic")


def _ok_images(k=4):
    return np.full((k, 6, 7), 0.5, np.float32)


@pytest.mark.parametrize("images, lights, kwargs, match", [
    (_ok_images(2), ring(2, 30.0), {}, r"at least 3 lights, got 2"),
    (_ok_images(4), ring(4, 90.0), {}, r"light_dirs are coplanar.*condition number"),
    (_ok_images(3), np.array([[1.0, 0, 0], [0, 1, 0], [1, 1, 0]]), {}, r"coplanar"),
    (_ok_images(4), ring(5, 30.0), {}, r"light_dirs has 5 rows but images hold 4 lights"),
    (_ok_images(4), ring(4, 30.0)[:, :2], {}, r"light_dirs must be \(K, 3\), got shape \(4, 2\)"),
    (_ok_images(4)[0], ring(4, 30.0), {}, r"images must be \(K lights, H, W\).*\(6, 7\)"),
    (_ok_images(4), ring(4, 30.0), {"mask": np.ones((7, 6), bool)}, r"mask must be \(6, 7\).*\(7, 6\)"),
    (_ok_images(4), ring(4, 30.0), {"mask": np.zeros((6, 7), bool)}, r"mask selects no pixel"),
    (_ok_images(4), ring(4, 30.0), {"saturated": np.zeros((4, 6, 6), bool)}, r"saturated must be \(4, 6, 7\)"),
    (np.where(np.arange(4)[:, None, None] == 1, np.nan, _ok_images(4)), ring(4, 30.0), {}, r"NaN or inf"),
    (_ok_images(4), np.where(np.arange(4)[:, None] == 2, np.inf, ring(4, 30.0)), {}, r"light_dirs contain NaN"),
    (_ok_images(4), np.vstack([ring(3, 30.0), [0, 0, 0]]), {}, r"light_dirs rows \[3\] are zero vectors"),
    (_ok_images(4), ring(4, 30.0), {"min_lights": 2}, r"min_lights must be an integer >= 3 and <= the 4 lights, got 2"),
    (_ok_images(4), ring(4, 30.0), {"min_lights": 5}, r"min_lights must be an integer >= 3 and <= the 4 lights, got 5"),
    (_ok_images(4), ring(4, 30.0), {"dark_fraction": 1.5}, r"dark_fraction must be in \[0, 1\), got 1.5"),
], ids=["2 lights", "coplanar ring", "coplanar 3", "count mismatch", "lights not 3D", "images 2D", "mask shape",
        "empty mask", "saturated shape", "NaN image", "inf light", "zero light", "min_lights 2", "min_lights > K",
        "dark_fraction"])
def test_errors(images, lights, kwargs, match):
    with pytest.raises(PhotometricStereoError, match=match):
        photometric_stereo(images, lights, **kwargs)
    assert issubclass(PhotometricStereoError, ValueError)


def test_pixels_with_too_few_lights_are_invalid_not_an_error():
    images = _ok_images(4)
    images[1:, 2, 3] = 0.0  # pixel (2, 3) is lit by one light only
    nm = photometric_stereo(images, SKIN_RIG, min_lights=3)
    assert not nm.mask[2, 3] and nm.n_lights[2, 3] == 1 and nm.albedo[2, 3] == 0
    assert nm.mask.sum() == images[0].size - 1
    strict = photometric_stereo(np.where(np.arange(4)[:, None, None] == 0, 0, images), SKIN_RIG, min_lights=4)
    assert not strict.mask.any() and np.all(strict.n_lights[strict.n_lights > 0] == 3)


def _dark_in_two_of_four():
    """(4, 1, 1) Lambertian images of a normal tilted 58° toward azimuth 45° under the skin rig: lights 2 and 3
    see it at a grazing angle (0.026 × the brightest, below the 0.05 shadow threshold but above 0)."""
    theta, az = np.radians(58.0), np.radians(45.0)
    n = np.array([np.sin(theta) * np.cos(az), np.sin(theta) * np.sin(az), np.cos(theta)])
    images = (0.7 * (SKIN_RIG @ n)).astype(np.float32).reshape(4, 1, 1)
    return images, n


@pytest.mark.parametrize("method", ["lsq", "robust"])
def test_shadow_rejection_keeps_min_lights_brightest(method):
    images, n = _dark_in_two_of_four()
    rel = images[:, 0, 0] / images.max()
    assert np.all(rel[2:] > 0) and np.all(rel[2:] < 0.05) and np.all(rel[:2] > 0.5)  # dark in 2 of 4 lights
    nm = photometric_stereo(images, SKIN_RIG, method=method, dark_fraction=0.05)
    # Rejecting both would leave 2 lights: the 3 brightest are kept instead, and the pixel is valid.
    assert nm.mask[0, 0] and nm.n_lights[0, 0] == 3
    assert angular_error_deg(nm.normals, n[None, None], nm.mask)[0, 0] < 1e-3
    np.testing.assert_allclose(nm.albedo[0, 0], 0.7, rtol=1e-5)
    # Only the affected pixels change: in a larger image the others keep their own (4 usable) lights.
    big = np.concatenate([np.repeat(images, 3, axis=2), _ok_images(4)[:, :1, :3]], axis=1)  # (4, 2, 3)
    nm = photometric_stereo(big, SKIN_RIG, method=method, dark_fraction=0.05)
    assert nm.mask.all() and nm.n_lights.tolist() == [[3, 3, 3], [4, 4, 4]]


def test_saturated_and_black_observations_are_never_kept_to_reach_min_lights():
    images, _ = _dark_in_two_of_four()
    images = np.repeat(images, 4, axis=2)  # (4, 1, 4): four copies of the pixel
    saturated = np.zeros(images.shape, bool)
    saturated[0, 0, 1] = True  # saturated in 1, dark in 2 of 4: the 3 non-saturated lights are kept
    saturated[:2, 0, 2] = True  # saturated in 2 of 4: only 2 non-saturated lights, invalid
    images[2:, 0, 3] = 0.0  # at the black level in 2 of 4 (no measurement of n·l): invalid
    for dark, n_used in ((0.05, [[3, 3, 2, 2]]), (0.0, [[4, 3, 2, 2]])):  # 0: the grazing values are usable
        nm = photometric_stereo(images, SKIN_RIG, saturated=saturated, dark_fraction=dark)
        assert nm.mask.tolist() == [[True, True, False, False]]
        assert nm.n_lights.tolist() == n_used
    nm = photometric_stereo(images, SKIN_RIG, saturated=saturated, dark_fraction=0.05)
    assert nm.albedo[0, 2] == 0 and nm.albedo[0, 3] == 0
    np.testing.assert_array_equal(nm.normals[0, 2:], [[0, 0, 1], [0, 0, 1]])


def test_normal_map_checks_shapes():
    with pytest.raises(PhotometricStereoError, match=r"albedo must be \(2, 2\)"):
        NormalMap(np.zeros((2, 2, 3)), np.zeros((3, 3)), np.zeros((2, 2), bool), np.zeros((2, 2)))


# ------------------------------------------------------------------------------------- DiLiGenT "ball"
@pytest.fixture(scope="module")
def ball(shared_data):
    """DiLiGenT ball as an Acquisition (cropped to the object's bounding box), its mask and true normals."""
    d = shared_data / "diligent_ball"
    names = (d / "filenames.txt").read_text().split()
    assert len(names) == 96
    mask = cv2.imread(str(d / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    crop = (slice(rows[0] - 2, rows[-1] + 3), slice(cols[0] - 2, cols[-1] + 3))
    raw = np.stack([cv2.imread(str(d / n), cv2.IMREAD_UNCHANGED)[..., ::-1][crop] for n in names])  # BGR→RGB
    assert raw.dtype == np.uint16
    acq = Acquisition(images=raw, channels=("red", "green", "blue"),
                      light_dirs=np.loadtxt(d / "light_directions.txt"),
                      light_intensities=np.loadtxt(d / "light_intensities.txt"), mask=mask[crop])
    gt = scipy.io.loadmat(d / "Normal_gt.mat")["Normal_gt"][crop]
    return acq, mask[crop], gt


# Published least squares over all 96 images: R 4.07°, G 4.15°, B 4.88°; grey (benchmark baseline) 4.10°.
# Measured here (dark_fraction=0: rejects only observations <= 0): R 3.99°, G 4.09°, B 4.81°, BT.709 grey 4.155°.
# dark_fraction is passed explicitly so that this textbook baseline does not depend on any default.
@pytest.mark.parametrize("channel, published", [("red", 4.07), ("green", 4.15), ("blue", 4.88), ("grey", 4.10)])
def test_diligent_ball_lsq_matches_published_baseline(ball, channel, published):
    acq, mask, gt = ball
    nm = photometric_stereo(acq.normalised_stack(channel), acq.light_dirs, mask=mask, method="lsq",
                            dark_fraction=0.0)
    assert nm.mask[mask].all()
    assert abs(mean_error(nm, gt, mask) - published) < 0.15


# Measured ("robust", saturation mask from the acquisition): R 1.80°, G 1.92°, B 1.74°, grey 1.83°.
@pytest.mark.parametrize("channel", ["red", "green", "blue", "grey"])
def test_diligent_ball_robust(ball, channel):
    acq, mask, gt = ball
    nm = photometric_stereo(acq.normalised_stack(channel), acq.light_dirs, mask=mask, method="robust",
                            saturated=acq.saturated(channel))
    assert nm.mask[mask].all()
    assert mean_error(nm, gt, mask) <= 2.0
