"""Tests of the synthetic renderer (napari_skinps.synthetic.rendering) and skin surfaces (napari_skinps.synthetic.skin_surface).

The light-transport effects (shadows, interreflection, subsurface) are tested in tests/test_light_transport.py.
"""

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition
from napari_skinps.synthetic.light_transport import InterreflectionParams
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import (NoiseParams, SkinSampleSettings, light_ring, normals_from_height,
                                     render_height_field, render_skin_sample)
from napari_skinps.synthetic.skin_surface import SkinSurfaceParams, skin_height_field
from napari_skinps.errors import SkinpsError
from napari_skinps.synthetic.errors import SyntheticError

OFF = dict(shadows=False, interreflection=False, subsurface=False, specular=False, noise=False, bit_depth=None)


@pytest.fixture(scope="module")
def skin():
    return skin_height_field((96, 96), pixel_size_mm=0.05, seed=1, n_wrinkles=1)


# ----------------------------------------------------------------------------------- geometry
def test_light_ring():
    L = light_ring(4, 40, 0)
    np.testing.assert_allclose(np.linalg.norm(L, axis=1), 1)
    np.testing.assert_allclose(np.rad2deg(np.arccos(L[:, 2])), 40)
    np.testing.assert_allclose(np.rad2deg(np.arctan2(L[:, 1], L[:, 0])) % 360, [0, 90, 180, 270], atol=1e-9)


def test_normals_frame():
    """z = 0.1·x (rising to the right) and z = 0.2·y (rising upward = toward row 0)."""
    ps = 0.5
    rows, cols = np.mgrid[0:10, 0:12]
    n = normals_from_height(0.1 * cols * ps + 0.2 * (-rows) * ps, ps)
    np.testing.assert_allclose(n[5, 5], np.array([-0.1, -0.2, 1]) / np.sqrt(1.05), rtol=1e-6)


# ----------------------------------------------------------------------------------- Lambert exact
def test_effects_off_is_exact_lambert(skin):
    L = light_ring(4, 40, 30)
    amap = np.linspace(0.2, 0.7, skin.height_mm.size, dtype=np.float32).reshape(skin.shape)
    acq = render_height_field(skin.height_mm, pixel_size_mm=0.05, light_dirs=L,
                              albedo={"red": 0.55, "green": amap}, channels=("red", "green", "white"), **OFF)
    assert isinstance(acq, Acquisition) and acq.images.dtype == np.float32
    assert acq.pixel_size_mm == 0.05 and acq.channels == ("red", "green", "white")
    n = acq.ground_truth.normals.astype(np.float64)
    np.testing.assert_array_equal(acq.ground_truth.height_mm, skin.height_mm)
    np.testing.assert_allclose(n, normals_from_height(skin.height_mm, 0.05))
    shade = np.maximum(np.einsum("kc,hwc->khw", acq.light_dirs, n), 0)
    np.testing.assert_allclose(acq.images[..., 0], 0.55 * shade, atol=2e-6)
    np.testing.assert_allclose(acq.images[..., 1], amap * shade, atol=2e-6)
    np.testing.assert_allclose(acq.images[..., 2], (0.55 + amap) / 2 * shade, atol=2e-6)


# ----------------------------------------------------------------------------------- specular
def test_specular_peak_at_mirror_direction_on_sphere():
    ps, radius = 0.02, 60                              # sphere radius in px
    rows, cols = np.mgrid[0:161, 0:161]
    r2 = (cols - 80.0) ** 2 + (rows - 80.0) ** 2
    h = np.sqrt(np.maximum(radius ** 2 - r2, 0)) * ps
    slant, azim = np.deg2rad(40), np.deg2rad(30)
    light = [[np.sin(slant) * np.cos(azim), np.sin(slant) * np.sin(azim), np.cos(slant)]]
    acq = render_height_field(h, pixel_size_mm=ps, light_dirs=light, albedo={"red": 0.0, "blue": 0.0},
                              **{**OFF, "specular": TorranceSparrowParams(rho_s=0.15, m=0.1)})
    img = acq.images[0]
    np.testing.assert_array_equal(img[..., 0], img[..., 1])   # specular is the same in every channel
    r, c = np.unravel_index(np.argmax(img[..., 0]), img.shape[:2])
    # mirror direction: normal = half vector, slant 20° toward the light's azimuth (y up = −row)
    x_exp = radius * np.sin(np.deg2rad(20)) * np.cos(azim)
    y_exp = radius * np.sin(np.deg2rad(20)) * np.sin(azim)
    assert abs((c - 80) - x_exp) <= 1.5 and abs((80 - r) - y_exp) <= 1.5


# ----------------------------------------------------------------------------------- noise, bits
def _flat(shape=(128, 128)):
    return np.zeros(shape, np.float32)


@pytest.mark.parametrize("albedo,read", [(0.5, 20.0), (0.005, 2.0)])   # normal-approx and exact branches
def test_noise_variance_is_shot_plus_read(albedo, read):
    fw, exposure = 10000.0, 0.5
    acq = render_height_field(_flat(), pixel_size_mm=0.05, light_dirs=light_ring(4, 0.0), albedo={"red": albedo},
                              **{**OFF, "noise": NoiseParams(full_well_e=fw, read_noise_e=read)},
                              exposure=exposure, seed=3)
    e = acq.images[..., 0].astype(np.float64) * exposure * fw       # back to electrons
    mean_e = albedo * exposure * fw
    assert e.mean() == pytest.approx(mean_e, rel=0.01, abs=0.1)
    assert e.var() == pytest.approx(mean_e + read ** 2, rel=0.03)


def test_noise_in_16_bit_counts():
    fw, read = 20000.0, 10.0
    acq = render_height_field(_flat(), pixel_size_mm=0.05, light_dirs=light_ring(4, 0.0), albedo={"red": 0.5},
                              **{**OFF, "noise": NoiseParams(full_well_e=fw, read_noise_e=read), "bit_depth": 16})
    assert acq.images.dtype == np.uint16 and acq.saturation_level == 65535
    gain = 65535 / fw                                                # DN per electron
    dn = acq.images.astype(np.float64)
    assert dn.mean() == pytest.approx(0.5 * 65535, rel=0.005)
    assert dn.var() == pytest.approx((0.5 * fw + read ** 2) * gain ** 2 + 1 / 12, rel=0.03)


def test_determinism_and_seed(skin):
    kw = dict(pixel_size_mm=0.05, light_dirs=light_ring(), channels=("red", "green"))
    a = render_height_field(skin.height_mm, seed=5, **kw)
    b = render_height_field(skin.height_mm, seed=5, **kw)
    c = render_height_field(skin.height_mm, seed=6, **kw)
    np.testing.assert_array_equal(a.images, b.images)
    assert not np.array_equal(a.images, c.images)
    assert a.images.dtype == np.uint8 and a.saturation_level == 255


def test_bit_depths_and_saturation(skin):
    kw = dict(pixel_size_mm=0.05, light_dirs=light_ring(), channels=("red",), noise=False)
    for bits, dtype in ((8, np.uint8), (16, np.uint16), (None, np.float32)):
        assert render_height_field(skin.height_mm, bit_depth=bits, **kw).images.dtype == dtype
    ref = render_height_field(skin.height_mm, bit_depth=None, **kw).images
    hot = render_height_field(skin.height_mm, bit_depth=8, exposure=2.2, **kw)
    expect_sat = ref * 2.2 * 255 >= 254.5
    assert 0.05 < expect_sat.mean() < 0.95
    assert hot.images.max() == 255
    clear = np.abs(ref * 2.2 * 255 - 254.5) > 1e-3                 # away from the rounding threshold
    np.testing.assert_array_equal((hot.images == 255)[clear], expect_sat[clear])   # clipped where over full scale
    assert np.array_equal(hot.saturated("red"), hot.raw_stack("red") >= 0.98 * 255)
    low = render_height_field(skin.height_mm, bit_depth=8, exposure=1.0, **kw)
    np.testing.assert_array_equal(low.images, np.clip(np.rint(ref * 255), 0, 255).astype(np.uint8))


def test_light_intensities_recorded_and_normalised(skin):
    kw = dict(pixel_size_mm=0.05, light_dirs=light_ring(), channels=("red", "blue"), **OFF)
    li = np.array([1.0, 0.8, 1.2, 0.9])
    a = render_height_field(skin.height_mm, light_intensities=li, **kw)
    b = render_height_field(skin.height_mm, **kw)
    np.testing.assert_allclose(a.light_intensities, np.repeat(li[:, None], 2, 1))
    np.testing.assert_allclose(a.normalised_stack("red"), b.normalised_stack("red"), rtol=1e-6)


# ----------------------------------------------------------------------------------- skin surface
def test_wrinkle_depths_and_widths():
    ps = 0.05
    s = skin_height_field((500, 500), pixel_size_mm=ps, seed=2, n_wrinkles=3)
    assert s.n_wrinkles == 3 and s.height_mm.dtype == np.float32
    assert np.all((s.wrinkle_depth_mm >= 0.02) & (s.wrinkle_depth_mm <= 0.3))
    assert np.all((s.wrinkle_width_mm >= 0.2) & (s.wrinkle_width_mm <= 1.0))
    np.testing.assert_allclose(s.form_mm + s.microrelief_mm + s.wrinkles_mm, s.height_mm, atol=1e-6)
    for i, (depth, width) in enumerate(zip(s.wrinkle_depth_mm, s.wrinkle_width_mm)):
        lab = s.wrinkle_labels == i + 1
        assert lab.any()
        assert -s.wrinkles_mm[lab].min() == pytest.approx(depth, rel=0.03)
        col = np.argmin(np.where(lab, s.wrinkles_mm, 0).min(axis=0))   # deepest column of this wrinkle
        centre = int(np.flatnonzero(lab[:, col]).mean())
        win = slice(max(0, centre - 40), centre + 40)                   # ±2 mm: this wrinkle only
        prof = s.wrinkles_mm[win, col]
        assert -prof.min() == pytest.approx(depth, rel=0.03)
        fwhm = np.count_nonzero(prof < prof.min() / 2) * ps           # vertical FWHM ≥ true FWHM
        assert width - 1.5 * ps <= fwhm <= width * 1.1 + 1.5 * ps
    assert s.wrinkle_mask.mean() < 0.2


def test_microrelief_lines():
    s = skin_height_field((300, 300), pixel_size_mm=0.02, seed=4, n_wrinkles=0)
    assert s.n_wrinkles == 0 and not s.wrinkle_mask.any()
    m = s.microrelief_mm
    assert -0.0601 <= m.min() <= -0.03                # primary lines 35–60 µm deep
    assert m.max() <= 0
    assert 0.1 < (m > -0.005).mean() < 0.5            # plateaus between the lines
    assert 0.05 < (m < -0.03).mean() < 0.5            # a connected network of deep (primary) lines
    assert 0.3 < (m < -0.01).mean() < 0.9             # plus the secondary lines


def test_skin_surface_physical_scale_invariance_and_determinism():
    a = skin_height_field((100, 100), pixel_size_mm=0.06, seed=3)
    b = skin_height_field((300, 300), pixel_size_mm=0.02, seed=3)   # same 6 mm patch; nested centres
    np.testing.assert_allclose(b.height_mm[1::3, 1::3], a.height_mm, atol=1e-6)
    np.testing.assert_array_equal(b.wrinkle_depth_mm, a.wrinkle_depth_mm)
    np.testing.assert_array_equal(skin_height_field((100, 100), pixel_size_mm=0.06, seed=3).height_mm,
                                  a.height_mm)
    assert not np.array_equal(skin_height_field((100, 100), pixel_size_mm=0.06, seed=4).height_mm, a.height_mm)
    # the microrelief is defined over the whole plane: a sub-window of a larger patch is identical
    big = skin_height_field((150, 150), pixel_size_mm=0.06, seed=3)
    np.testing.assert_allclose(big.microrelief_mm[:100, :100], a.microrelief_mm, atol=1e-7)


def test_surface_params_validation():
    with pytest.raises(ValueError, match="wrinkle_depth_mm"):
        SkinSurfaceParams(wrinkle_depth_mm=(0.01, 0.1))
    with pytest.raises(ValueError, match="wrinkle_width_mm"):
        SkinSurfaceParams(wrinkle_width_mm=(0.3, 1.5))
    with pytest.raises(SyntheticError, match="at least"):  # a SkinpsError and a ValueError
        skin_height_field((1, 10), pixel_size_mm=0.1)


def test_render_errors_are_skinps_errors():
    h = np.zeros((8, 8))
    with pytest.raises(SkinpsError, match="pixel_size_mm"):
        render_height_field(h, pixel_size_mm=0.0, light_dirs=light_ring(4))
    with pytest.raises(TypeError, match="expected bool or NoiseParams") as err:  # keeps TypeError semantics
        render_height_field(h, pixel_size_mm=0.1, light_dirs=light_ring(4), noise="yes")
    assert isinstance(err.value, SyntheticError)


# ----------------------------------------------------------------------------------- skin sample
def test_render_skin_sample_small():
    st = SkinSampleSettings(shape=(64, 64), interreflection=InterreflectionParams(bounces=1))
    acq = render_skin_sample(st)
    assert acq.images.shape == (4, 64, 64, 4) and acq.images.dtype == np.uint8
    assert acq.channels == ("red", "green", "blue", "white")
    assert acq.pixel_size_mm == 0.065
    np.testing.assert_allclose(np.rad2deg(np.arccos(acq.light_dirs[:, 2])), 40)
    md = acq.metadata
    assert md.subject_id == "SYNTH-0001" and md.body_site == "forehead (synthetic)"
    assert md.device.startswith("napari-skinps renderer v")
    assert '"interreflection"' in md.source and '"bit_depth":8' in md.source
    assert acq.ground_truth.normals.shape == (64, 64, 3) and acq.ground_truth.height_mm.shape == (64, 64)
    means = acq.images.reshape(-1, 4).mean(axis=0)
    assert means[0] > means[1] > means[2]              # red > green > blue albedo
    assert means[2] < means[3] < means[0]              # white in between
    acq16 = render_skin_sample(SkinSampleSettings(shape=(32, 32), bit_depth=16, interreflection=False))
    assert acq16.images.dtype == np.uint16
