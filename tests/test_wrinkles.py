"""Per-wrinkle measurements against analytic grooves and the renderer's wrinkle ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from grooves import fwhm_volume, groove

from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.wrinkles.segmentation import SegmentationError
from napari_skinps.synthetic.skin_surface import SkinSurfaceParams
from napari_skinps.wrinkles.metrics import WRINKLE_COLUMNS, measure_wrinkles, wrinkle_depth

DX = 0.05
DEPTH, FWHM, LENGTH = 0.1, 0.6, 10.0


def _measure(profile, angle, dx=DX, shape=None, **kw):
    shape = shape or (int(round(16 / dx)),) * 2
    z, region = groove(shape, dx, depth_mm=DEPTH, fwhm_mm=FWHM, length_mm=LENGTH, angle_deg=angle,
                       profile=profile, **kw)
    return measure_wrinkles(z, region.astype(np.int32), pixel_size_mm=dx)


@pytest.mark.parametrize("profile", ["gaussian", "v"])
@pytest.mark.parametrize("angle", [0.0, 17.0, 30.0, 45.0, 72.0, -60.0])
def test_groove_measurements_match_the_analytic_values(profile, angle):
    f = _measure(profile, angle, tilt=(0.02, -0.01))
    assert list(f) == list(WRINKLE_COLUMNS)
    assert f["label"].tolist() == [1]
    volume, cross = fwhm_volume(DEPTH, FWHM, LENGTH, profile)
    tip_to_tip = LENGTH + FWHM
    assert f["max_depth_mm"][0] == pytest.approx(DEPTH, rel=0.05)
    assert f["mean_depth_mm"][0] == pytest.approx(DEPTH, rel=0.05)
    assert f["length_mm"][0] == pytest.approx(tip_to_tip, rel=0.03)
    assert f["mean_width_mm"][0] == pytest.approx(FWHM, rel=0.10)
    assert f["max_width_mm"][0] == pytest.approx(FWHM, rel=0.10)
    assert f["volume_mm3"][0] == pytest.approx(volume, rel=0.05)
    # volume / tip-to-tip length: the round tips make it (C L + tips) / (L + w), within 5 % of C here
    assert f["cross_section_mm2"][0] == pytest.approx(cross, rel=0.05)
    assert f["orientation_deg"][0] == pytest.approx(angle, abs=2.0)
    area = LENGTH * FWHM + np.pi * FWHM**2 / 4
    assert f["area_mm2"][0] == pytest.approx(area, rel=0.03)
    assert f["centroid_col_mm"][0] == pytest.approx((160 + 0.37) * DX, abs=DX)
    assert f["centroid_row_mm"][0] == pytest.approx((160 + 0.41) * DX, abs=DX)


def test_orientation_convention_is_counter_clockwise_with_y_up():
    # a groove rising to the right (towards smaller rows) has a positive angle; vertical is 90
    assert _measure("gaussian", 30.0)["orientation_deg"][0] == pytest.approx(30.0, abs=1.0)
    assert _measure("gaussian", -30.0)["orientation_deg"][0] == pytest.approx(-30.0, abs=1.0)
    assert abs(_measure("gaussian", 90.0)["orientation_deg"][0]) == pytest.approx(90.0, abs=1.0)


def test_results_do_not_depend_on_the_pixel_size():
    coarse = _measure("gaussian", 25.0, dx=0.065, shape=(246, 246))
    fine = _measure("gaussian", 25.0, dx=0.04, shape=(400, 400))
    for col, rel in [("length_mm", 0.03), ("mean_width_mm", 0.08), ("mean_depth_mm", 0.03),
                     ("max_depth_mm", 0.03), ("volume_mm3", 0.03), ("area_mm2", 0.03)]:
        assert coarse[col][0] == pytest.approx(fine[col][0], rel=rel), col
    assert coarse["orientation_deg"][0] == pytest.approx(fine["orientation_deg"][0], abs=1.0)


def test_depth_is_bridged_over_the_wrinkle_and_ignores_nan_and_mask():
    z, region = groove((240, 240), DX, depth_mm=DEPTH, fwhm_mm=FWHM, length_mm=LENGTH, angle_deg=10.0)
    lab = region.astype(np.int32)
    d = wrinkle_depth(z, lab, pixel_size_mm=DX)
    assert np.nanmax(d[region]) == pytest.approx(DEPTH, rel=0.02)
    assert np.nanmedian(np.abs(d[~region])) < 0.01 * DEPTH   # the reference follows the tilted plane
    # NaN holes and masked-out pixels are invalid: the wrinkle keeps its depth, the holes are NaN
    z2 = z.copy()
    z2[:, :20] = np.nan
    mask = np.ones(z.shape, bool)
    mask[-20:] = False
    f = measure_wrinkles(z2, lab, pixel_size_mm=DX, mask=mask)
    assert f["max_depth_mm"][0] == pytest.approx(DEPTH, rel=0.05)
    d2 = wrinkle_depth(z2, lab, pixel_size_mm=DX, mask=mask)
    assert np.isnan(d2[:, :20]).all() and np.isnan(d2[-20:]).all()


def test_one_row_per_label_in_label_order_and_masked_labels_dropped():
    a, ra = groove((240, 240), DX, length_mm=4.0, centre_mm=(3.0, -3.0), depth_mm=0.05)
    b, rb = groove((240, 240), DX, length_mm=4.0, centre_mm=(8.0, -9.0), depth_mm=0.15, tilt=(0, 0))
    z = a + b
    lab = np.zeros(z.shape, np.int32)
    lab[ra], lab[rb] = 7, 3
    f = measure_wrinkles(z, lab, pixel_size_mm=DX)
    assert f["label"].tolist() == [3, 7]
    assert f["max_depth_mm"] == pytest.approx([0.15, 0.05], rel=0.05)
    mask = np.ones(z.shape, bool)
    mask[rb] = False
    assert measure_wrinkles(z, lab, pixel_size_mm=DX, mask=mask)["label"].tolist() == [7]
    empty = measure_wrinkles(z, np.zeros_like(lab), pixel_size_mm=DX)
    assert set(empty) == set(WRINKLE_COLUMNS) and all(v.size == 0 for v in empty.values())


def _surface(seed, **params):
    return skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=0.065, seed=seed,
                                               surface=SkinSurfaceParams(n_wrinkles=3, **params)))


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_renderer_wrinkles_measured_on_their_true_labels(seed):
    s = _surface(seed)
    # wrinkles + form only (no microrelief): depth and width must match the renderer's parameters
    f = measure_wrinkles(s.wrinkles_mm + s.form_mm, s.wrinkle_labels, pixel_size_mm=s.pixel_size_mm)
    k = f["label"] - 1
    np.testing.assert_allclose(f["max_depth_mm"], s.wrinkle_depth_mm[k], rtol=0.05)
    np.testing.assert_allclose(f["mean_width_mm"], s.wrinkle_width_mm[k], rtol=0.10)
    # full skin: microrelief lines crossing a wrinkle deepen it locally by at most their depth (<= 0.06 mm)
    g = measure_wrinkles(s.height_mm, s.wrinkle_labels, pixel_size_mm=s.pixel_size_mm)
    excess = g["max_depth_mm"] - s.wrinkle_depth_mm[k]
    assert (excess > -0.01).all() and (excess < 0.06).all(), excess
    np.testing.assert_allclose(g["mean_width_mm"], s.wrinkle_width_mm[k], rtol=0.12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(pixel_size_mm=0.0), "pixel_size_mm"),
    (dict(pixel_size_mm=None), "pixel_size_mm"),
    (dict(pixel_size_mm=DX, labels=np.zeros((10, 10), np.int32)), "labels must have the shape"),
    (dict(pixel_size_mm=DX, labels=np.zeros((64, 64), np.float32)), "labels must be an integer"),
    (dict(pixel_size_mm=DX, labels=-np.ones((64, 64), np.int32)), "labels must be >= 0"),
    (dict(pixel_size_mm=DX, mask=np.zeros((64, 64), bool)), "0 valid sample"),
    (dict(pixel_size_mm=DX, mask=np.ones((8, 8), bool)), "mask must have height_mm's shape"),
    (dict(pixel_size_mm=DX, height=np.full((64, 64), np.nan)), "0 valid sample"),
    (dict(pixel_size_mm=DX, height=np.zeros(64)), "height_mm must be a non-empty 2-D"),
])
def test_bad_input_raises_naming_the_argument(kwargs, match):
    height = kwargs.pop("height", np.zeros((64, 64)))
    labels = kwargs.pop("labels", np.zeros((64, 64), np.int32))
    with pytest.raises(SegmentationError, match=match):
        measure_wrinkles(height, labels, **kwargs)
