"""measure(): per-ROI numbers against analytic surfaces, renderer ground truth and hand-built wrinkle labels."""

import numpy as np
import pytest

from test_fractal import dimension_from_exponent, fbm_surface

from napari_skinps.roughness.measurement import MeasurementError, MeasurementSettings, measure
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.roi import ROI, RoiError, rectangle
from napari_skinps.roughness.areal import AREAL_PARAMETERS

DX = 0.01
PLAIN = MeasurementSettings(cutoff_mm=None, form="none", segmentation="none", fractal_methods=())


def sinusoid(shape=(200, 200), wavelength_mm=0.25, amplitude_mm=0.01):
    _, x = np.indices(shape) * DX
    return amplitude_mm * np.sin(2 * np.pi * x / wavelength_mm)


def test_sinusoid_in_an_roi_gives_the_analytic_height_parameters():
    a = 0.01
    z = sinusoid(amplitude_mm=a)
    roi = rectangle(0.2, 0.2, 1.69, 1.69, pixel_size_mm=DX, name="centre")  # 150 x 150 px = 6 whole periods
    r = measure(z, pixel_size_mm=DX, rois=[roi], settings=PLAIN).roi("centre")
    assert r["n_valid"] == 150 * 150 and r["area"] == pytest.approx(150 * 150 * DX ** 2)
    assert r["Sa"] == pytest.approx(2 * a / np.pi, rel=2e-3)
    assert r["Sq"] == pytest.approx(a / np.sqrt(2), rel=2e-3)
    assert abs(r["Ssk"]) < 1e-3 and r["Sku"] == pytest.approx(1.5, rel=2e-3)
    assert r["Sz"] == pytest.approx(2 * a, rel=2e-3)
    assert r.units["Sa"] == "mm" and r.groups["Sa"] == "height" and r.units["Sdr"] == "%"
    assert set(AREAL_PARAMETERS) - {"Smr", "Smc"} <= set(r.values)


def test_roi_mask_equals_cropping_the_map():
    rng = np.random.default_rng(1)
    z = sinusoid() + 0.002 * rng.standard_normal((200, 200))
    s = MeasurementSettings(form="plane", cutoff_mm=0.5, segmentation="none", fractal_methods=())
    a = measure(z, pixel_size_mm=DX, rois=[rectangle(30, 40, 129, 179, name="r")], settings=s).rois[0]
    b = measure(z[30:130, 40:180], pixel_size_mm=DX, settings=s).rois[0]
    for k in ("Sa", "Sq", "Ssk", "Sku", "Sp", "Sv", "Sdq", "Sdr", "Sal", "Str", "Sk", "Vmc", "Vvv"):
        assert a[k] == pytest.approx(b[k], rel=1e-9), k


def test_form_removal_plane_and_polynomial():
    a = 0.005
    y, x = np.indices((300, 300)) * DX
    rough = sinusoid((300, 300), wavelength_mm=0.2, amplitude_mm=a)
    z = rough + 0.05 * x - 0.02 * y + 0.01 * (y - 1.5) ** 2  # tilt + curvature
    raw = measure(z, pixel_size_mm=DX, settings=PLAIN).rois[0]
    assert raw["Sq"] > 10 * a / np.sqrt(2)
    base = dict(segmentation="none", fractal_methods=())
    plane = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, form="plane", **base)).rois[0]
    assert plane["Sq"] > 1.5 * a / np.sqrt(2)  # a plane cannot remove the curvature
    poly = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, form="polynomial", form_degree=2,
                                                                     **base)).rois[0]
    assert poly["Sq"] == pytest.approx(a / np.sqrt(2), rel=0.01)


def test_l_and_s_filters_transmit_as_iso_16610_61():
    a, w = 0.005, 0.004
    y, _ = np.indices((400, 400)) * DX
    z = sinusoid((400, 400), wavelength_mm=0.2, amplitude_mm=a) + w * np.sin(2 * np.pi * y / 2.0)
    base = dict(form="none", segmentation="none", fractal_methods=())
    raw = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, **base)).rois[0]
    assert raw["Sq"] == pytest.approx(np.hypot(a, w) / np.sqrt(2), rel=0.01)
    # λc = 0.8 mm: the 2 mm waviness keeps 1 - exp(-π (α λc / λ)²) = 10.5 %, the 0.2 mm roughness ~100 %
    hp = measure(z, pixel_size_mm=DX, rois=[rectangle(50, 50, 349, 349)],
                 settings=MeasurementSettings(cutoff_mm=0.8, **base)).rois[0]
    assert hp["Sq"] == pytest.approx(np.hypot(a, 0.105 * w) / np.sqrt(2), rel=0.03)
    # λs = λ of the roughness: 50 % transmission at the cut-off
    bp = measure(z, pixel_size_mm=DX, rois=[rectangle(50, 50, 349, 349)],
                 settings=MeasurementSettings(short_cutoff_mm=0.2, cutoff_mm=0.8, **base)).rois[0]
    assert bp["Sq"] == pytest.approx(np.hypot(0.5 * a, 0.105 * w) / np.sqrt(2), rel=0.03)


def test_fractal_dimension_of_fbm_with_fit_range_and_quality():
    D = dimension_from_exponent(3.0)  # 2.5
    # Sq 0.2 mm on 0.01 mm pixels: relief enough for cube counting to mean something (tests/test_fractal.py)
    z = fbm_surface(512, 3.0, seed=0, sq_mm=0.2)
    rep = measure(z, pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, form="none",
                                                                    segmentation="none"))
    r = rep.rois[0]
    assert not [w for w in rep.warnings if "not reported" in w]
    # the PSD estimate does not depend on the amplitude: at 512² (seeds 0-99) estimate - D has mean +0.005 and
    # SD 0.013 (tests/test_fractal.py); issue 14's ±0.05 = |mean| + 3.5 SD
    assert r["D_power_spectrum"] == pytest.approx(D, abs=0.05)
    assert r["D_power_spectrum_r_squared"] > 0.9
    assert 0 < r["D_power_spectrum_scale_min"] < r["D_power_spectrum_scale_max"] <= 512 * DX
    # cube counting is biased low against the truth, and a surface's D is at least 2 (tests/test_fractal.py)
    assert 2.0 <= r["D_cube_counting"] < D
    assert r.units["D_cube_counting_scale_min"] == "mm"
    # too small an ROI for cube counting: NaN and a warning, the rest is still measured
    small = measure(z, pixel_size_mm=DX, rois=[rectangle(0, 0, 39, 39, name="small")],
                    settings=MeasurementSettings(cutoff_mm=None, form="none", segmentation="none")).rois[0]
    assert np.isnan(small["D_cube_counting"]) and any("cube_counting" in w for w in small.warnings)
    assert np.isfinite(small["Sa"])


def _two_grooves(shape=(120, 200)):
    """Hand-built labels: wrinkle 1 wholly in the left half; wrinkle 2 straddles the halves 70 / 30."""
    labels = np.zeros(shape, np.int32)
    labels[30:34, 10:90] = 1  # 80 px long, left half (cols < 100)
    labels[80:84, 30:130] = 2  # 100 px long: 70 px left, 30 px right; centroid col 79.5 (left)
    z = np.zeros(shape)
    z[labels > 0] = -0.05
    return z, labels


@pytest.mark.parametrize("rule, left, right", [("centroid", (1, 2), ()), ("overlap", (1, 2), ())])
def test_wrinkle_membership_count_density_fraction_and_totals(rule, left, right):
    z, labels = _two_grooves()
    rois = [rectangle(0, 0, 119, 99, name="left"), rectangle(0, 100, 119, 199, name="right")]
    s = MeasurementSettings(cutoff_mm=None, form="none", segmentation="none", fractal_methods=(), membership=rule,
                            wrinkle_reference_cutoff_mm=0.5)
    rep = measure(z, pixel_size_mm=DX, rois=rois, labels=labels, settings=s)
    lft, rgt = rep.roi("left"), rep.roi("right")
    assert lft.wrinkle_labels == left and rgt.wrinkle_labels == right
    assert lft["wrinkle_count"] == 2 and rgt["wrinkle_count"] == 0
    area_cm2 = 120 * 100 * DX ** 2 / 100.0
    assert lft["wrinkle_density"] == pytest.approx(2 / area_cm2) and lft.units["wrinkle_density"] == "1/cm2"
    # area fraction counts wrinkle pixels, whoever owns them: left 4*80 + 4*70, right 4*30 of 12000 px
    assert lft["wrinkle_area_fraction"] == pytest.approx(100 * (320 + 280) / 12000)
    assert rgt["wrinkle_area_fraction"] == pytest.approx(100 * 120 / 12000)
    t = rep.wrinkles
    assert list(t["label"]) == [1, 2] and list(t["rois"]) == ["left", "left"]
    assert lft["wrinkle_total_length"] == pytest.approx(t["length_mm"].sum())
    assert lft["wrinkle_total_length"] == pytest.approx((80 + 100) * DX, rel=0.06)  # skeleton ≈ groove length
    assert lft["wrinkle_total_volume"] == pytest.approx(t["volume_mm3"].sum()) and lft["wrinkle_total_volume"] > 0
    assert rgt["wrinkle_total_length"] == 0.0


def test_roi_across_a_longer_wrinkle_clips_length_and_volume_like_the_area_fraction():
    """A 25 mm ROI across a 48 mm groove of Gaussian cross-section: "in ROI" numbers are clipped, whole are not."""
    dx, depth, sigma = 0.1, 0.1, 0.3  # mm
    r, c = np.indices((200, 700))
    along = (c * dx >= 10) & (c * dx <= 58)  # 48 mm long, along the columns at row 100
    z = np.where(along, -depth * np.exp(-((r - 100) * dx) ** 2 / (2 * sigma ** 2)), 0.0)
    half = sigma * np.sqrt(2 * np.log(2))  # the labels are the groove's FWHM band
    labels = ((np.abs(r - 100) * dx <= half) & along).astype(np.int32)
    roi = rectangle(5, 20, 15, 44.9, pixel_size_mm=dx, name="mid")  # 250 pixel centres = 25 mm along the groove
    s = MeasurementSettings(cutoff_mm=None, form="none", segmentation="none", fractal_methods=())
    rep = measure(z, pixel_size_mm=dx, rois=[roi], labels=labels, settings=s)
    m = rep.roi("mid")
    # analytic cross-section of the FWHM band: depth σ √(2π) erf(√ln2) (mm²)
    from scipy.special import erf
    cross = depth * sigma * np.sqrt(2 * np.pi) * erf(np.sqrt(np.log(2)))
    assert m["wrinkle_length_in_roi"] == pytest.approx(25.0, abs=2 * dx)
    assert m["wrinkle_volume_in_roi"] == pytest.approx(25.0 * cross, rel=0.04)
    assert m["wrinkle_total_length"] == pytest.approx(48.0, abs=3 * dx)  # the whole member wrinkle
    assert m["wrinkle_total_volume"] == pytest.approx(48.0 * cross, rel=0.04)
    n_roi = np.count_nonzero(roi_pixels := (np.abs(r - 100) <= 50) & (c >= 200) & (c < 450))
    assert m["n_valid"] == n_roi
    assert m["wrinkle_area_fraction"] == pytest.approx(100 * np.count_nonzero(labels[roi_pixels]) / n_roi)
    # ... and each "in ROI" number is the whole one scaled by the share of the groove inside the ROI
    assert m["wrinkle_length_in_roi"] / m["wrinkle_total_length"] == pytest.approx(25 / 48, rel=0.01)


def test_default_cutoff_is_the_iso_4288_choice_for_skin():
    """λc default = what the ISO 4288 clause 7 iteration (Ra, Table 1) selects on the sample's true forehead."""
    from napari_skinps.roughness.filters import remove_form
    from napari_skinps.roughness.profile import select_cutoff_iso4288

    st = SkinSampleSettings()
    z = remove_form(skin_surface_for(st).height_mm.astype(np.float64), method="plane")
    chosen = [select_cutoff_iso4288(z[row], pixel_size_mm=st.pixel_size_mm, parameter="Ra")[0]
              for row in range(50, z.shape[0] - 50, 60)]
    assert MeasurementSettings().cutoff_mm == max(set(chosen), key=chosen.count) == 8.0
    assert chosen.count(8.0) >= 0.8 * len(chosen)


def test_overlap_rule_moves_a_wrinkle_that_is_mostly_elsewhere():
    z, labels = _two_grooves()
    labels[labels == 2] = 0
    labels[80:84, 60:160] = 2  # 40 px left, 60 px right; centroid col 109.5 -> right by both rules
    labels[10:14, 60:100] = 3  # left
    labels[14:60, 96:100] = 3  # an L: 160 + 184 px in the left half, centroid in the left half
    labels[56:60, 100:118] = 3  # 72 px in the right half
    rois = [rectangle(0, 0, 119, 99, name="left"), rectangle(0, 100, 119, 199, name="right")]
    base = dict(form="none", segmentation="none", fractal_methods=(), wrinkle_reference_cutoff_mm=0.5)
    c = measure(z, pixel_size_mm=DX, rois=rois, labels=labels, settings=MeasurementSettings(cutoff_mm=None, **base))
    o = measure(z, pixel_size_mm=DX, rois=rois, labels=labels,
                settings=MeasurementSettings(cutoff_mm=None, **base, membership="overlap"))
    assert c.roi("left").wrinkle_labels == (1, 3) and c.roi("right").wrinkle_labels == (2,)
    assert o.roi("left").wrinkle_labels == (1, 3) and o.roi("right").wrinkle_labels == (2,)
    # a wrinkle split 50/50 belongs to both ROIs by overlap, to one by centroid
    labels2 = np.zeros_like(labels)
    labels2[50:54, 50:150] = 1
    o2 = measure(z, pixel_size_mm=DX, rois=rois, labels=labels2,
                 settings=MeasurementSettings(cutoff_mm=None, **base, membership="overlap"))
    c2 = measure(z, pixel_size_mm=DX, rois=rois, labels=labels2, settings=MeasurementSettings(cutoff_mm=None, **base))
    assert o2.roi("left").wrinkle_labels == (1,) == o2.roi("right").wrinkle_labels
    assert sum(len(r.wrinkle_labels) for r in c2.rois) == 1


def test_rendered_skin_ground_truth_labels_and_automatic_segmentation():
    settings = SkinSampleSettings(shape=(400, 400), pixel_size_mm=0.065, seed=0)
    s = skin_surface_for(settings)
    n_true = int(s.wrinkle_labels.max())
    truth = measure(s.height_mm, pixel_size_mm=0.065, labels=s.wrinkle_labels,
                    settings=MeasurementSettings(cutoff_mm=2.5, fractal_methods=())).rois[0]
    assert truth["wrinkle_count"] == n_true
    assert truth["wrinkle_area_fraction"] == pytest.approx(100 * s.wrinkle_mask.mean(), rel=1e-9)
    auto = measure(s.height_mm, pixel_size_mm=0.065,
                   settings=MeasurementSettings(cutoff_mm=2.5, fractal_methods=()))
    r = auto.rois[0]
    assert r["wrinkle_count"] == n_true
    # watershed vs the renderer's FWHM mask: measured 2.946 % vs 2.921 % (+0.9 %); ±10 %
    assert r["wrinkle_area_fraction"] == pytest.approx(100 * s.wrinkle_mask.mean(), rel=0.10)
    # the renderer's wrinkles run within ±4° (+ a gentle sag) of the rows, so each one's true length is its
    # column extent: 21.06 + 18.33 mm here; the skeleton of the watershed labels measures 40.21 mm (+2.1 %); ±10 %
    true_length = sum(np.ptp(np.nonzero(s.wrinkle_labels == i)[1]) + 1 for i in range(1, n_true + 1)) * 0.065
    assert r["wrinkle_total_length"] == pytest.approx(true_length, rel=0.10)
    assert truth["wrinkle_total_length"] == pytest.approx(true_length, rel=0.05)  # measured 39.82 mm (+1.1 %)
    assert auto.labels.shape == s.height_mm.shape and auto.labels_source == "watershed"


def test_nan_heights_are_invalid_pixels():
    z = sinusoid()
    zn = z.copy()
    zn[50:70, :] = np.nan
    keep = np.isfinite(zn)
    a = measure(zn, pixel_size_mm=DX, settings=PLAIN).rois[0]
    b = measure(z, pixel_size_mm=DX, mask=keep, settings=PLAIN).rois[0]
    assert a["n_valid"] == keep.sum() and a["valid_fraction"] == pytest.approx(100 * keep.mean())
    for k in ("Sa", "Sq", "Sku", "Sdq", "Sk"):
        assert a[k] == pytest.approx(b[k], rel=1e-12) and np.isfinite(a[k])
    with pytest.raises(MeasurementError, match=r"ROI 'gap' has 0 valid pixel\(s\) of 200"):
        measure(zn, pixel_size_mm=DX, rois=[rectangle(55, 0, 64, 19, name="gap")], settings=PLAIN)


def test_bad_input_raises_clear_errors():
    z = sinusoid()
    with pytest.raises(MeasurementError, match="pixel_size_mm is missing"):
        measure(z, pixel_size_mm=None)
    with pytest.raises(MeasurementError, match=r"labels shape \(10, 10\) does not match height_mm shape \(200, 200\)"):
        measure(z, pixel_size_mm=DX, labels=np.zeros((10, 10), int), settings=PLAIN)
    with pytest.raises(MeasurementError, match="non-negative integers"):
        measure(z, pixel_size_mm=DX, labels=np.full(z.shape, 0.5), settings=PLAIN)
    with pytest.raises(MeasurementError, match=r"cutoff_mm \(λc\) = 2.5 mm is larger than ROI 'tiny' \(0.5 × 1 mm"):
        measure(z, pixel_size_mm=DX, rois=[rectangle(0, 0, 49, 99, name="tiny")],
                settings=MeasurementSettings(cutoff_mm=2.5, segmentation="none"))
    with pytest.raises(RoiError, match="entirely outside"):
        measure(z, pixel_size_mm=DX, rois=[rectangle(300, 300, 400, 400)], settings=PLAIN)
    with pytest.raises(RoiError, match="empty"):
        measure(z, pixel_size_mm=DX, rois=[ROI([[0, 0], [10, 10], [20, 20]])], settings=PLAIN)
    with pytest.raises(MeasurementError, match="unique"):
        measure(z, pixel_size_mm=DX, rois=[rectangle(0, 0, 9, 9), rectangle(0, 0, 19, 19)], settings=PLAIN)
    with pytest.raises(MeasurementError, match=r"mask shape \(3, 3\)"):
        measure(z, pixel_size_mm=DX, mask=np.ones((3, 3), bool), settings=PLAIN)
    with pytest.raises(MeasurementError, match="height_mm must be a real"):
        measure(z[0], pixel_size_mm=DX)


def test_settings_validation_lists_the_choices():
    with pytest.raises(MeasurementError, match="segmentation must be one of watershed, sato, frangi, meijering, none"):
        MeasurementSettings(segmentation="otsu")
    with pytest.raises(MeasurementError, match="form must be one of none, plane, polynomial"):
        MeasurementSettings(form="sphere")
    with pytest.raises(MeasurementError, match=r"short_cutoff_mm \(λs\) = 3 mm must be smaller than cutoff_mm \(λc\) = 2.5 mm"):
        MeasurementSettings(short_cutoff_mm=3.0, cutoff_mm=2.5)
    with pytest.raises(MeasurementError, match="choose from height, hybrid, spatial, functional"):
        MeasurementSettings(families=("height", "bogus"))
    with pytest.raises(MeasurementError, match="membership must be one of centroid, overlap"):
        MeasurementSettings(membership="nearest")
    with pytest.raises(MeasurementError, match="cutoff_mm"):
        MeasurementSettings(cutoff_mm=-1)
    d = MeasurementSettings(short_cutoff_mm=0.08, cutoff_mm=2.5).to_dict()
    assert d["surface"].startswith("S-L") and d["L_filter_cutoff_mm"] == 2.5 and d["S_filter_short_cutoff_mm"] == 0.08


def test_families_subset_limits_the_parameters():
    r = measure(sinusoid(), pixel_size_mm=DX, settings=MeasurementSettings(cutoff_mm=None, 
        form="none", segmentation="none", fractal_methods=(), families=("height",))).rois[0]
    assert "Sa" in r.values and "Sdq" not in r.values and "Sal" not in r.values
