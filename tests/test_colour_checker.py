"""ColorChecker: reference values against X-Rite's published L*a*b*, patch geometry and sampling on rendered
charts under a known perspective, CCM recovery of a known camera distortion (crosstalk, channel gains,
vignetting, noise) with ΔE2000, detection by colour-checker-detection, and bad input."""

from __future__ import annotations

import colour
import numpy as np
import pytest

from napari_skinps.calibration import colour_checker as cc
from napari_skinps.calibration import colour_correction as cor
from napari_skinps.calibration.flatfield import correct_flat_field, flat_field
from napari_skinps.calibration.colour_checker import ChartError

SHAPE = (192, 256)
#: A chart under a clear perspective (corners row, col: top-left, top-right, bottom-right, bottom-left).
PERSPECTIVE = np.array([[40.0, 30.0], [30.0, 220.0], [165.0, 232.0], [172.0, 22.0]])

#: X-Rite's published CIE L*a*b* (D50) of the ColorChecker Classic made after November 2014 (dark skin,
#: light skin, blue sky, white 9.5, black 2): truth independent of our conversion to linear sRGB.
XRITE_LAB_D50 = {0: (37.54, 14.37, 14.92), 1: (64.66, 19.27, 17.50), 2: (49.32, -3.82, -22.54),
                 18: (95.19, -1.03, 2.93), 23: (20.64, 0.07, -0.46)}

#: The simulated camera: crosstalk between channels, then unequal channel gains (quantum efficiency).
CROSSTALK = np.array([[1.0, 0.12, 0.03], [0.08, 1.0, 0.10], [0.02, 0.15, 1.0]])
GAINS = np.array([0.55, 0.8, 0.35])
CAMERA = GAINS[:, None] * CROSSTALK


def rotated(theta_deg, centre=(96.0, 128.0), size=(110.0, 165.0)):
    """Corners of an upright chart rotated by theta (degrees, counter-clockwise on screen)."""
    a = np.radians(theta_deg)
    base = np.array([[-size[0] / 2, -size[1] / 2], [-size[0] / 2, size[1] / 2], [size[0] / 2, size[1] / 2],
                     [size[0] / 2, -size[1] / 2]])  # (row, col) offsets
    rot = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])  # rows point down
    return base @ rot.T + np.array(centre)


def vignetting(shape=SHAPE, strength=0.35):
    """cos⁴-like fall-off: 1 at the centre, 1 - strength in the corners."""
    rr, cc_ = np.indices(shape, dtype=np.float64)
    r2 = ((rr - shape[0] / 2) / (shape[0] / 2)) ** 2 + ((cc_ - shape[1] / 2) / (shape[1] / 2)) ** 2
    return 1 - strength * r2 / 2


def camera_view(scene, *, noise=0.005, seed=0, vignette=True):
    """Linear scene (H, W, 3) as the simulated camera records it (float, 1 = full well)."""
    rng = np.random.default_rng(seed)
    raw = np.einsum("hwc,jc->hwj", scene, CAMERA)
    if vignette:
        raw = raw * vignetting(scene.shape[:2])[..., None]
    return raw + rng.normal(0.0, noise, raw.shape)


@pytest.fixture(scope="module")
def reference():
    return cc.reference_srgb_linear()


# ------------------------------------------------------------------------------------------------ reference
def test_reference_values_match_xrite_lab(reference):
    assert reference.shape == (24, 3) and cc.CHART_EDITION == "ColorChecker24 - After November 2014"
    d50 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D50"]
    lab = colour.XYZ_to_Lab(colour.RGB_to_XYZ(reference, "sRGB", illuminant=d50,
                                              chromatic_adaptation_transform="Bradford"), d50)
    for i, expected in XRITE_LAB_D50.items():
        assert np.abs(lab[i] - expected).max() < 0.02, (cc.PATCH_NAMES[i], lab[i])
    neutral = reference[list(cc.NEUTRAL_PATCHES)]
    assert np.all(np.abs(neutral / neutral.mean(axis=1, keepdims=True) - 1) < 0.04)  # the neutral row is grey
    assert np.all(np.diff(neutral[:, 1]) < 0)  # white 9.5 down to black 2


def test_delta_e_2000_against_sharma_pair():
    # Sharma et al. (2005) table 1, pair 1: L*a*b* (50, 2.6772, -79.7751) vs (50, 0, -82.7485): ΔE00 2.0425
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    rgb = [colour.XYZ_to_RGB(colour.Lab_to_XYZ(lab, d65), "sRGB", illuminant=d65)
           for lab in ((50, 2.6772, -79.7751), (50, 0, -82.7485))]
    assert cor.delta_e_2000(rgb[0], rgb[1]) == pytest.approx(2.0425, abs=1e-3)


# ------------------------------------------------------------------------------------------------ geometry
def test_patch_polygons_of_an_upright_chart():
    corners = np.array([[10.0, 20.0], [10.0, 140.0], [90.0, 140.0], [90.0, 20.0]])  # cells of 20 px
    poly = cc.patch_polygons(corners, margin=0.25)
    assert poly.shape == (24, 4, 2)
    assert np.allclose(poly[0], [[15, 25], [15, 35], [25, 35], [25, 25]], atol=1e-6)  # dark skin
    assert np.allclose(poly[23].mean(axis=0), [80, 130], atol=1e-6)  # black 2: last row, last column


@pytest.mark.parametrize("statistic", ["median", "trimmed_mean"])
def test_patch_statistics_of_a_rendered_chart_under_perspective(reference, statistic):
    img = cc.render_chart(SHAPE, PERSPECTIVE)
    stats = cc.patch_statistics(img, PERSPECTIVE, statistic=statistic)
    assert np.abs(stats.values - reference).max() < 1e-4  # measured 3e-8: exact inside the margins
    assert stats.n_pixels > 300 and not stats.saturated.any()
    assert np.abs(stats.spread).max() < 1e-4


def test_patch_statistics_robust_to_specks_and_reports_saturation(reference):
    img = cc.render_chart(SHAPE, PERSPECTIVE)
    rng = np.random.default_rng(3)
    specks = rng.random(SHAPE) < 0.03  # dust: 3 % of the pixels black or light grey
    img[specks] = rng.choice([0.0, 0.6], size=(int(specks.sum()), 1))
    u8 = np.round(np.clip(img * 1.2, 0, 1) * 255).astype(np.uint8)  # over-exposed 8-bit: white clips
    stats = cc.patch_statistics(u8, PERSPECTIVE, statistic="median")
    enc = np.clip(reference * 1.2, 0, 1) * 255
    ok = ~stats.saturated
    assert np.abs(stats.values[ok] - enc[ok]).max() < 1.5  # median ignores the 3 % specks
    assert stats.saturated[18] and stats.saturated_fraction[18] > 0.9  # white 9.5 × 1.2 > 1
    assert np.flatnonzero(stats.saturated).tolist() == [15, 18]  # yellow (red 0.84 × 1.2) and white


# ------------------------------------------------------------------------------------------------ CCM
@pytest.fixture(scope="module")
def distorted_chart():
    """Camera view of the chart under perspective with crosstalk, gains, vignetting, noise; and of a white
    target (flat field) under the same illumination."""
    chart = camera_view(cc.render_chart(SHAPE, PERSPECTIVE), seed=1)
    white = camera_view(np.full(SHAPE + (3,), 0.9), seed=2)
    return chart, white


def test_ccm_recovers_known_distortion_after_flat_field(distorted_chart, reference):
    chart, white = distorted_chart
    ff = flat_field(white[None], degree=2)
    flat = correct_flat_field(chart[None], ff)[0]
    fit = cor.fit_colour_correction(cc.patch_statistics(flat, PERSPECTIVE))
    s = fit.summary()
    # Measured (noise σ = 0.005 of full scale): ΔE2000 before 15.8 mean / 27.9 max, after 0.16 / 0.77.
    assert s["delta_e_after_mean"] < 0.5 and s["delta_e_after_max"] < 1.5, s
    assert s["delta_e_before_mean"] > 10.0, s
    # the CCM undoes the camera up to the flat field's level (one scalar)
    prod = fit.matrix @ CAMERA
    scale = np.trace(prod) / 3
    assert np.abs(prod / scale - np.eye(3)).max() < 0.01, prod / scale  # measured 0.001
    # apply to the whole image: the patches come out at the reference values
    corrected = cor.apply_colour_correction(flat, fit)
    assert corrected.shape == flat.shape
    again = cc.patch_statistics(corrected, PERSPECTIVE)
    assert np.mean(cor.delta_e_2000(again.values, reference)) < 1.0


def test_vignetting_without_flat_field_costs_accuracy(distorted_chart):
    chart, white = distorted_chart
    without = cor.fit_colour_correction(cc.patch_statistics(chart, PERSPECTIVE)).summary()
    ff = flat_field(white[None], degree=2)
    with_ff = cor.fit_colour_correction(cc.patch_statistics(correct_flat_field(chart[None], ff)[0],
                                                           PERSPECTIVE)).summary()
    # Measured: 1.18 without vs 0.16 with the flat field (ΔE2000 mean; max 2.79 vs 0.77).
    assert without["delta_e_after_mean"] > 4 * with_ff["delta_e_after_mean"]
    assert without["delta_e_after_max"] > 2.0


def test_white_preservation_maps_the_neutral_exactly(distorted_chart, reference):
    chart, white = distorted_chart
    flat = correct_flat_field(chart[None], flat_field(white[None], degree=2))[0]
    stats = cc.patch_statistics(flat, PERSPECTIVE)
    fit = cor.fit_colour_correction(stats, white_preservation=True)
    out = fit.apply(stats.values[18])  # white 9.5: the brightest unsaturated neutral
    assert np.abs(out - reference[18]).max() < 1e-9
    assert fit.delta_e_after[18] < 1e-6 and fit.white_preserved
    assert fit.summary()["delta_e_after_mean"] < 1.0


@pytest.mark.parametrize("method, options", [("Finlayson 2015", {"degree": 2}), ("Cheung 2004", {"terms": 7}),
                                             ("Vandermonde", {"degree": 1})])
def test_other_ccm_methods(distorted_chart, method, options):
    chart, white = distorted_chart
    flat = correct_flat_field(chart[None], flat_field(white[None], degree=2))[0]
    fit = cor.fit_colour_correction(cc.patch_statistics(flat, PERSPECTIVE), method=method, **options)
    assert fit.summary()["delta_e_after_mean"] < 1.0 and fit.method == method


def test_ccm_excludes_saturated_patches_when_asked(reference):
    measured = reference @ CAMERA.T
    sat = np.zeros(24, bool)
    sat[[15, 18]] = True  # yellow and white clip
    measured[sat] = 0.5
    with pytest.raises(ChartError, match=r"patches \[15, 18\] \['yellow', 'white 9.5 \(.05 D\)'\] are saturated"):
        cor.fit_colour_correction(measured, saturated=sat)
    fit = cor.fit_colour_correction(measured, saturated=sat, exclude_saturated=True)
    assert 18 not in fit.used_patches and len(fit.used_patches) == 22
    assert fit.summary()["delta_e_after_max"] < 0.01  # noiseless: exact


# ------------------------------------------------------------------------------------------------ detection
@pytest.mark.parametrize("case, tol_px", [("rotated", 1.0), ("upside-down", 2.5), ("perspective", 1.0)])
def test_detector_finds_the_chart(reference, case, tol_px):
    corners = {"rotated": rotated(8.0), "upside-down": rotated(180.0), "perspective": PERSPECTIVE}[case]
    img = cc.render_chart(SHAPE, corners)
    found = cc.detect_chart(img)
    # Measured corner error: 0.53 px rotated, 1.83 px upside-down (oriented right), 0.33 px under perspective;
    # the detector's own rectangle (refine=False) is off by 3.4, 3.2 and 17.4 px.
    assert np.abs(found - corners).max() < tol_px, found - corners
    stats = cc.patch_statistics(img, found)
    assert cor.delta_e_2000(stats.values, reference).max() < 0.1
    if case == "perspective":
        rough = cc.detect_chart(img, refine=False)
        assert np.abs(rough - corners).max() > 10  # why the refinement exists


#: Clean 640 × 480 charts under a moderate perspective (corners moved by ~6 % of the chart height) that
#: colour-checker-detection's own aspect-ratio filter (1.35–1.65) rejected: "no ColorChecker found".
OBLIQUE = [np.array(c) for c in ([[224.7, 107.5], [215.5, 443.8], [417.5, 438.7], [444.1, 63.4]],
                                 [[124.7, 268.4], [132.7, 533.1], [336.3, 540.3], [321.1, 272.8]],
                                 [[208.3, 274.3], [220.7, 571.5], [401.4, 594.3], [383.0, 291.8]])]


@pytest.mark.parametrize("corners", OBLIQUE, ids=["a", "b", "c"])
def test_detector_finds_charts_under_moderate_perspective(reference, corners):
    img = cc.render_chart((480, 640), corners)
    found = cc.detect_chart(img)
    assert np.abs(found - corners).max() < 2.5, found - corners  # measured 0.3-1.5 px (hull + refinement)
    assert cor.delta_e_2000(cc.patch_statistics(img, found).values, reference).max() < 0.1


#: Oblique 640 × 480 charts (corners moved by ~8 % of the chart height) on which the widened aspect range made
#: the detector place the grid one cell or more off (corner errors 35-129 px): they must be refused, not used.
MISPLACED = [np.array(c) for c in ([[70.1, 301.0], [122.0, 541.7], [297.5, 550.5], [278.3, 289.1]],
                                   [[185.3, 145.8], [140.5, 422.7], [374.3, 470.3], [404.5, 127.7]],
                                   [[143.5, 115.7], [126.1, 425.4], [305.2, 416.3], [330.8, 78.2]],
                                   [[187.8, 170.2], [162.3, 476.5], [375.2, 463.2], [347.7, 142.6]],
                                   [[118.8, 260.9], [141.6, 574.5], [318.4, 542.2], [363.0, 247.6]])]


@pytest.mark.parametrize("corners", MISPLACED, ids=list("abcde"))
def test_detector_refuses_a_misplaced_grid(corners):
    img = cc.render_chart((480, 640), corners)
    try:
        found = cc.detect_chart(img)
    except ChartError as exc:
        assert "click its four corners" in str(exc)
    else:  # a placement it keeps must be the right one
        assert np.abs(found - corners).max() < 6, found - corners


def test_detector_reports_no_chart():
    rng = np.random.default_rng(0)
    with pytest.raises(ChartError, match="no ColorChecker found .* click its four corners"):
        cc.detect_chart(0.4 + 0.02 * rng.standard_normal(SHAPE + (3,)))


# ------------------------------------------------------------------------------------------------ bad input
def test_bad_input(reference):
    with pytest.raises(ChartError, match=r"must hold 24 patches × 3 channels .* got shape \(23, 3\)"):
        cor.fit_colour_correction(reference[:23])
    with pytest.raises(ChartError, match="rank-deficient .* singular"):
        cor.fit_colour_correction(np.repeat(reference[:, 1:2], 3, axis=1))
    with pytest.raises(ChartError, match=r"CCM method 'Bayer' is unknown; choose one of \['Cheung 2004'"):
        cor.fit_colour_correction(reference, method="Bayer")
    with pytest.raises(ChartError, match="white_preservation needs the linear"):
        cor.fit_colour_correction(reference, method="Finlayson 2015", degree=2, white_preservation=True)
    with pytest.raises(ChartError, match="do not form a convex quadrilateral"):
        cc.patch_statistics(np.zeros(SHAPE + (3,)), PERSPECTIVE[[0, 2, 1, 3]])
    with pytest.raises(ChartError, match="lie outside the 192×256 image"):
        cc.patch_statistics(np.zeros(SHAPE + (3,)), PERSPECTIVE + 100)
    with pytest.raises(ChartError, match="statistic 'mean' is unknown"):
        cc.patch_statistics(np.zeros(SHAPE + (3,)), PERSPECTIVE, statistic="mean")
    with pytest.raises(ChartError, match="margin must be in"):
        cc.patch_polygons(PERSPECTIVE, margin=0.6)
