"""Wrinkle segmentation against analytic grooves, the renderer's wrinkle masks and a PS reconstruction."""

from __future__ import annotations

import numpy as np
import pytest
from grooves import groove

from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for
from napari_skinps.wrinkles.segmentation import (SEGMENTATION_METHODS, SegmentationError, SegmentationParams,
                                        segment_wrinkles, valley_depth, wrinkle_mask)
from napari_skinps.synthetic.skin_surface import SkinSurfaceParams
from napari_skinps.wrinkles.metrics import measure_wrinkles

DX = 0.05
METHODS = list(SEGMENTATION_METHODS)


def iou(a, b):
    return np.count_nonzero(a & b) / np.count_nonzero(a | b)


def dice(a, b):
    return 2 * np.count_nonzero(a & b) / (np.count_nonzero(a) + np.count_nonzero(b))


def two_grooves(dx=DX, n=None):
    """A deep groove (0.15 mm, at y = -4 mm, 20°) and a shallow one (0.06 mm, y = -12 mm, -10°), 16 mm patch."""
    n = n or int(round(16 / dx))
    a, ra = groove((n, n), dx, depth_mm=0.15, fwhm_mm=0.6, length_mm=9.0, angle_deg=20.0, centre_mm=(8.0, -4.0))
    b, rb = groove((n, n), dx, depth_mm=0.06, fwhm_mm=0.5, length_mm=9.0, angle_deg=-10.0,
                   centre_mm=(8.0, -12.0), tilt=(0.0, 0.0))
    return a + b, ra, rb


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("profile, angle", [("gaussian", 0.0), ("gaussian", 35.0), ("v", 70.0)])
def test_analytic_groove_is_recovered_as_its_fwhm_region(method, profile, angle):
    z, region = groove((300, 300), DX, depth_mm=0.1, fwhm_mm=0.6, length_mm=9.0, angle_deg=angle,
                       profile=profile, tilt=(0.02, -0.01))
    lab = segment_wrinkles(z, pixel_size_mm=DX, method=method)
    assert lab.dtype == np.int32 and lab.shape == z.shape
    assert lab.max() == 1
    assert iou(lab > 0, region) >= 0.8


@pytest.mark.parametrize("method", METHODS)
def test_two_grooves_give_two_labels_and_their_depths(method):
    z, ra, rb = two_grooves()
    lab = segment_wrinkles(z, pixel_size_mm=DX, method=method)
    assert lab.max() == 2
    assert iou(lab > 0, ra | rb) >= 0.8
    f = measure_wrinkles(z, lab, pixel_size_mm=DX)
    assert sorted(f["max_depth_mm"]) == pytest.approx([0.06, 0.15], rel=0.05)
    assert sorted(f["orientation_deg"]) == pytest.approx([-10.0, 20.0], abs=2.0)


def test_ridge_methods_reject_a_broad_basin_that_watershed_keeps():
    # a wrinkle plus an elongated shallow basin (Gaussian, σ 2 x 0.8 mm, 0.08 mm deep): not line-like at the
    # wrinkle scales, so the Hessian filters drop it; the depth-only thesis method labels it as well
    n = 320
    z, region = groove((n, n), DX, depth_mm=0.1, fwhm_mm=0.5, length_mm=9.0, centre_mm=(8.0, -4.0))
    r, c = np.mgrid[0:n, 0:n] * DX
    z = z - 0.08 * np.exp(-0.5 * (((c - 8.0) / 2.0) ** 2 + ((r - 11.0) / 0.8) ** 2))
    basin = np.abs(r - 11.0) < 2.0
    lab = segment_wrinkles(z, pixel_size_mm=DX, method="watershed")
    assert lab.max() == 2 and np.count_nonzero(lab[basin]) > 1000
    for method in ("sato", "frangi", "meijering"):
        lab = segment_wrinkles(z, pixel_size_mm=DX, method=method)
        assert lab.max() == 1 and not lab[basin].any(), method
        assert iou(lab > 0, region) >= 0.8


def test_seed_on_one_groove_yields_only_that_groove():
    z, ra, rb = two_grooves()
    # a seed 2 px off the shallow groove's centre line (row, col in pixels): label 1 is that groove
    seed = np.array([[12.0 / DX + 2, 8.0 / DX]])
    lab = segment_wrinkles(z, pixel_size_mm=DX, seeds=seed)
    assert lab.max() == 1
    assert iou(lab == 1, rb) >= 0.8
    assert not (lab[ra] > 0).any()
    # a seed order defines the labels; two seeds on the same groove share its label
    seeds = np.array([[12.0 / DX, 8.0 / DX], [4.0 / DX, 8.0 / DX], [12.0 / DX + 1, 9.0 / DX]])
    lab = segment_wrinkles(z, pixel_size_mm=DX, seeds=seeds)
    assert lab.max() == 2
    assert iou(lab == 1, rb) >= 0.8 and iou(lab == 2, ra) >= 0.8


def test_seed_grows_a_wrinkle_below_the_automatic_threshold():
    z, region = groove((240, 240), DX, depth_mm=0.02, fwhm_mm=0.5, length_mm=8.0)
    assert segment_wrinkles(z, pixel_size_mm=DX).max() == 0           # 0.02 mm < depth_threshold_mm
    lab = segment_wrinkles(z, pixel_size_mm=DX, seeds=[[120.4, 120.4]])
    assert lab.max() == 1 and iou(lab > 0, region) >= 0.8
    # a seed on flat skin (above the reference) marks nothing
    assert segment_wrinkles(z, pixel_size_mm=DX, seeds=[[20.0, 20.0]]).max() == 0


def test_mask_restricts_detection():
    z, ra, rb = two_grooves()
    mask = np.zeros(z.shape, bool)
    mask[: z.shape[0] // 2] = True                     # upper half: the deep groove only
    lab = segment_wrinkles(z, pixel_size_mm=DX, mask=mask)
    assert lab.max() == 1
    assert not (lab[~mask] > 0).any()
    assert iou(lab > 0, ra) >= 0.8


def test_nan_heights_are_invalid_pixels():
    z, ra, rb = two_grooves()
    z[:, :40] = np.nan
    lab = segment_wrinkles(z, pixel_size_mm=DX)
    assert lab.max() == 2
    assert not (lab[:, :40] > 0).any()
    assert iou(lab > 0, (ra | rb) & np.isfinite(z)) >= 0.8


def test_segmentation_does_not_depend_on_the_pixel_size():
    areas = {}
    for dx in (0.04, 0.065):
        z, ra, rb = two_grooves(dx=dx)
        lab = segment_wrinkles(z, pixel_size_mm=dx)
        assert lab.max() == 2
        f = measure_wrinkles(z, lab, pixel_size_mm=dx)
        areas[dx] = np.sort(f["area_mm2"]), np.sort(f["length_mm"])
    np.testing.assert_allclose(areas[0.04][0], areas[0.065][0], rtol=0.08)
    np.testing.assert_allclose(areas[0.04][1], areas[0.065][1], rtol=0.03)


def test_valley_depth_is_zero_on_a_form_and_the_groove_depth_when_bridged():
    z, region = groove((240, 240), DX, depth_mm=0.1, fwhm_mm=0.6, length_mm=8.0, tilt=(0.03, 0.02))
    r, c = np.mgrid[0:240, 0:240] * DX
    z = z - ((r - 6) ** 2 + (c - 6) ** 2) / (2 * 300.0)              # skin-like curvature, R = 300 mm
    d = valley_depth(z, pixel_size_mm=DX, cutoff_mm=5.0, exclude=region, exclusion_mm=0.6)
    assert np.nanmax(d) == pytest.approx(0.1, rel=0.02)
    far = ~np.isin(np.arange(240), range(100, 145))[:, None] & np.ones((1, 240), bool)
    assert np.abs(d[far]).max() < 0.003


def _surface(seed):
    return skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=0.065, seed=seed,
                                               surface=SkinSurfaceParams(n_wrinkles=3)))


# Mean IoU against the renderer's FWHM wrinkle mask over seeds 0-4 measured 0.803 on the true height and
# 0.773 on the red-channel PS reconstruction (the same for all four methods; docs/segmentation.md); minus 0.05.
MIN_IOU_TRUE = 0.75
MIN_IOU_RECON = 0.72


@pytest.fixture(scope="module")
def renders():
    out = {}
    for seed in range(5):
        st = SkinSampleSettings(shape=(256, 256), pixel_size_mm=0.065, seed=seed,
                                surface=SkinSurfaceParams(n_wrinkles=3), channels=("red",))
        rec = reconstruct(render_skin_sample(st), channels="red")
        out[seed] = skin_surface_for(st), rec.results["red"].height
    return out


@pytest.mark.parametrize("method", METHODS)
def test_renderer_wrinkle_masks_recovered(renders, method):
    scores_true, scores_rec, count_ok = [], [], 0
    for seed, (s, h_rec) in renders.items():
        lab = segment_wrinkles(s.height_mm, pixel_size_mm=s.pixel_size_mm, method=method)
        assert abs(int(lab.max()) - s.n_wrinkles) <= 1
        count_ok += int(lab.max()) == s.n_wrinkles
        scores_true.append((iou(lab > 0, s.wrinkle_mask), dice(lab > 0, s.wrinkle_mask)))
        lab_rec = segment_wrinkles(h_rec, pixel_size_mm=s.pixel_size_mm, method=method)
        scores_rec.append((iou(lab_rec > 0, s.wrinkle_mask), dice(lab_rec > 0, s.wrinkle_mask)))
    t, r = np.mean(scores_true, axis=0), np.mean(scores_rec, axis=0)
    print(f"{method}: ground truth IoU {t[0]:.3f} Dice {t[1]:.3f}; reconstructed IoU {r[0]:.3f} Dice {r[1]:.3f}")
    assert count_ok >= 4                                   # the wrinkle count is exact on at least 4 of 5 seeds
    assert t[0] >= MIN_IOU_TRUE and r[0] >= MIN_IOU_RECON
    assert min(x for x, _ in scores_true) >= MIN_IOU_TRUE - 0.05


def test_renderer_detected_wrinkles_have_the_true_depth_width_and_length(renders):
    width_err, length_err = [], []
    for seed, (s, _) in renders.items():
        lab = segment_wrinkles(s.height_mm, pixel_size_mm=s.pixel_size_mm)
        f = measure_wrinkles(s.height_mm, lab, pixel_size_mm=s.pixel_size_mm)
        true = measure_wrinkles(s.height_mm, s.wrinkle_labels, pixel_size_mm=s.pixel_size_mm)
        for k in range(1, s.n_wrinkles + 1):                  # match by overlap with the true label
            overlap = np.bincount(lab[s.wrinkle_labels == k], minlength=lab.max() + 1)
            overlap[0] = 0
            row = list(f["label"]).index(int(np.argmax(overlap)))
            depth, width = s.wrinkle_depth_mm[k - 1], s.wrinkle_width_mm[k - 1]
            excess = f["max_depth_mm"][row] - depth
            assert -0.01 < excess < 0.06        # a crossing microrelief line (<= 0.06 mm) deepens it locally
            rel_w = f["mean_width_mm"][row] / width - 1
            # wrinkles as shallow as the microrelief (< 0.1 mm) lose their flanks in it
            assert abs(rel_w) <= (0.25 if depth >= 0.1 else 0.35), (seed, k, rel_w)
            rel_l = f["length_mm"][row] / true["length_mm"][list(true["label"]).index(k)] - 1
            assert abs(rel_l) <= 0.2, (seed, k, rel_l)
            width_err.append(abs(rel_w))
            length_err.append(abs(rel_l))
    assert np.mean(width_err) <= 0.16 and np.mean(length_err) <= 0.10


def test_skin_without_wrinkles_gives_no_detection():
    for seed in (0, 1):
        s = skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=0.065, seed=seed,
                                                surface=SkinSurfaceParams(n_wrinkles=0)))
        for method in ("watershed", "sato"):
            assert segment_wrinkles(s.height_mm, pixel_size_mm=s.pixel_size_mm, method=method).max() == 0


def test_wrinkle_mask():
    lab = np.array([[0, 1], [2, 0]], np.int32)
    np.testing.assert_array_equal(wrinkle_mask(lab), [[False, True], [True, False]])
    with pytest.raises(SegmentationError, match="labels must be a 2-D integer"):
        wrinkle_mask(lab.astype(float))


@pytest.mark.parametrize("kwargs, match", [
    (dict(pixel_size_mm=0.0), "pixel_size_mm"),
    (dict(pixel_size_mm=-1.0), "pixel_size_mm"),
    (dict(pixel_size_mm=None), "pixel_size_mm"),
    (dict(pixel_size_mm=DX, method="otsu"), "unknown segmentation method 'otsu'; valid methods: 'watershed'"),
    (dict(pixel_size_mm=DX, mask=np.zeros((64, 64), bool)), "0 valid sample"),
    (dict(pixel_size_mm=DX, mask=np.ones((64, 32), bool)), "mask must have height_mm's shape"),
    (dict(pixel_size_mm=DX, mask=np.ones((64, 64), np.uint8)), "mask must be a boolean"),
    (dict(pixel_size_mm=DX, seeds=np.zeros((2, 3))), "seeds must be an"),
    (dict(pixel_size_mm=DX, seeds=[[70.0, 3.0]]), "outside the height map"),
    (dict(pixel_size_mm=DX, params={"cutoff_mm": 2.0}), "params must be a SegmentationParams"),
    (dict(pixel_size_mm=DX, height=np.full((64, 64), np.nan)), "0 valid sample"),
    (dict(pixel_size_mm=DX, height=np.zeros((64, 64, 3))), "height_mm must be a non-empty 2-D"),
])
def test_bad_input_raises_naming_the_argument(kwargs, match):
    height = kwargs.pop("height", np.zeros((64, 64)))
    with pytest.raises(SegmentationError, match=match):
        segment_wrinkles(height, **kwargs)


@pytest.mark.parametrize("field, value", [("cutoff_mm", 0.0), ("depth_threshold_mm", -0.1),
                                          ("extent_fraction", 1.5), ("sigmas_mm", ()),
                                          ("smoothing_mm", 6.0), ("min_length_mm", float("nan"))])
def test_bad_params_raise_naming_the_field(field, value):
    with pytest.raises(SegmentationError, match=field):
        SegmentationParams(**{field: value})
