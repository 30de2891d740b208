"""What pigmentation maps are referred to (issue 20): with a ColorChecker calibration the albedo is a reflectance,
the layered model's per-channel gain is known and nothing is pinned, so the means of two acquisitions that differ
in true melanin differ; without one the image's median is pinned at the reference skin, the means read "no
change", and :attr:`PigmentationResult.comparable_statistics` says they do not compare.

Independent truths: the calibration is the project's chain on a ColorChecker 24 (its published reference
patches, ``reference_srgb_linear``) rendered flat through the same rig, reconstructed by photometric stereo and
fitted by ``calibrate_chart``; the skins are renders of the Beer–Lambert albedo of synthetic/chromophores.py (not
the layered Kubelka–Munk model that inverts them) with known melanin and blood maps. 64² px.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.calibration.colour_checker import render_chart
from napari_skinps.calibration.colour_correction import ColourCorrection, calibrate_chart
from napari_skinps.calibration.file import Calibration, apply_calibration
from napari_skinps.pigmentation import PigmentationSettings, run_pigmentation, write_pigmentation
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.chromophores import chromophore_maps, render_pigmented_skin
from napari_skinps.synthetic.rendering import light_ring, render_height_field
from napari_skinps.synthetic.skin_surface import skin_height_field

N, PS, RGB = 64, 0.065, ("red", "green", "blue")
LIGHTS = light_ring(4, 40, 45)
#: The two visits' true mean melanosome fraction (the blood maps are the same).
MELANIN = (0.03, 0.06)


@pytest.fixture(scope="module")
def calibration():
    """The rig's ColorChecker calibration: the chart's PS albedo (16-bit counts) → reference reflectance."""
    corners = ((8.0, 8.0), (8.0, 88.0), (60.0, 88.0), (60.0, 8.0))
    chart = np.clip(render_chart((68, 96), corners), 0, 1)  # "cyan" has a slightly negative reference red
    acq = render_height_field(np.zeros((68, 96)), pixel_size_mm=PS, light_dirs=LIGHTS, channels=RGB, seed=1,
                              albedo={c: chart[..., i] for i, c in enumerate(RGB)}, bit_depth=16, shadows=False,
                              specular=False, subsurface=False)
    rec = reconstruct(acq, channels=RGB)
    fit = calibrate_chart(np.stack([rec[c].albedo for c in RGB], -1), corners=corners)
    assert fit.colour_correction.summary()["delta_e_after_mean"] < 1.0
    return Calibration(colour_correction=fit.colour_correction)


@pytest.fixture(scope="module")
def visits():
    """Per visit: (skin render, its reconstruction); one relief, melanin doubled at the second visit."""
    surf = skin_height_field((N, N), pixel_size_mm=PS, seed=3, n_wrinkles=2)
    out = []
    for mean in MELANIN:
        maps = chromophore_maps((N, N), pixel_size_mm=PS, seed=3, melanin_mean=mean)
        sk = render_pigmented_skin(surf.height_mm, pixel_size_mm=PS, light_dirs=LIGHTS, maps=maps, seed=5,
                                   subsurface=False, bit_depth=16)
        out.append((sk, reconstruct(sk.acquisition, channels=RGB)))
    return out


def _means(results, visits, chrom):
    m = results[0].mask & results[1].mask
    return (np.array([float(np.mean(r.map(chrom)[m])) for r in results]),
            np.array([float(np.mean(getattr(sk.maps, chrom)[m])) for sk, _ in visits]))


def test_the_reference_follows_the_calibration(visits, calibration):
    sk, rec = visits[0]
    pinned = run_pigmentation(rec)
    attached = run_pigmentation(rec, calibration=calibration)
    # the pipeline's other route: the calibration's "colour_correction" step applied to the images
    in_images = run_pigmentation(reconstruct(apply_calibration(sk.acquisition, calibration,
                                                               steps=("colour_correction",)), channels=RGB))
    assert (pinned.reference, pinned.colour_corrected) == ("image median", False)
    for res in (attached, in_images):
        assert (res.reference, res.colour_corrected, res.notes) == ("calibrated", True, [])
        assert res.corrections["layered"]["density_offset_od"] == [0.0, 0.0, 0.0]
    # the two routes agree (measured 0.0426 / 0.0428: a CCM on the images or on the albedo, one linear map)
    m = attached.mask & in_images.mask
    assert abs(attached.melanin[m].mean() - in_images.melanin[m].mean()) < 0.02 * attached.melanin[m].mean()


def test_calibrated_means_differ_between_visits_and_pinned_ones_do_not(visits, calibration):
    calibrated = [run_pigmentation(rec, calibration=calibration) for _, rec in visits]
    pinned = [run_pigmentation(rec) for _, rec in visits]
    mel, truth = _means(calibrated, visits, "melanin")
    # measured 0.0426, 0.0806 against the truths 0.0420, 0.0836 (a Beer–Lambert skin read by the KM model)
    assert np.all(np.abs(mel / truth - 1) < 0.15), (mel, truth)
    assert abs((mel[1] / mel[0]) / (truth[1] / truth[0]) - 1) < 0.15
    hb, hb_truth = _means(calibrated, visits, "haemoglobin")
    assert abs(hb_truth[1] / hb_truth[0] - 1) < 0.01 and abs(hb[1] / hb[0] - 1) < 0.15   # measured −7 %
    # pinned, melanin doubling reads as a small change (measured +13 %): the median is the reference skin
    pin, _ = _means(pinned, visits, "melanin")
    assert pin[1] / pin[0] - 1 < 0.25 * (truth[1] / truth[0] - 1)
    assert all("mean" not in r.comparable_statistics["melanin"] for r in pinned)
    assert all("mean" in r.comparable_statistics["melanin"] for r in calibrated)
    # what pinning keeps, the spread: the visits' SD ratio (truth 2.00; measured pinned 1.84, calibrated 2.31)
    sd_truth = [float(np.std(sk.maps.melanin[calibrated[0].mask])) for sk, _ in visits]
    for rs in (pinned, calibrated):
        sd = [float(np.std(r.melanin[r.mask])) for r in rs]
        assert abs((sd[1] / sd[0]) / (sd_truth[1] / sd_truth[0]) - 1) < 0.2, (sd, sd_truth)


def test_comparable_statistics_per_reference(visits, calibration, tmp_path):
    rec = visits[0][1]
    both = ("mean", "sd", "relative_variation", "area_above_threshold", "threshold")
    res = run_pigmentation(rec, calibration=calibration)
    assert res.comparable_statistics == {"melanin": both, "haemoglobin": both}
    out = write_pigmentation(res, tmp_path / "cal")
    record = json.loads((out / "pigmentation.json").read_text())
    assert record["reference"] == "calibrated" and record["comparable_statistics"]["melanin"] == list(both)
    pinned = run_pigmentation(rec, PigmentationSettings(thresholds={"melanin": 0.05}))
    assert pinned.comparable_statistics["melanin"] == ("sd", "area_above_threshold")  # relative to the median
    # linear methods: a fixed threshold on uncalibrated OD moves with a per-channel gain; ICA's unit is the
    # image's own direction, so even calibrated its means do not compare
    linear = run_pigmentation(rec, PigmentationSettings(method="fixed", thresholds={"melanin": 0.3}))
    assert linear.reference == "uncalibrated"
    assert linear.comparable_statistics == {"melanin": ("sd",), "haemoglobin": ("sd", "area_above_threshold")}
    assert "mean" in run_pigmentation(rec, PigmentationSettings(method="fixed"),
                                      calibration=calibration).comparable_statistics["haemoglobin"]
    ica = run_pigmentation(rec, PigmentationSettings(method="ica"), calibration=calibration)
    assert ica.reference == "calibrated" and "mean" not in ica.comparable_statistics["melanin"]


def test_a_colour_matrix_that_does_not_give_a_reflectance_is_pinned(visits):
    # an identity CCM leaves the albedo in 16-bit counts: not a reflectance, so the gain is not known
    cal = Calibration(colour_correction=ColourCorrection(np.eye(3), "Cheung 2004", {"terms": 3}))
    res = run_pigmentation(visits[0][1], calibration=cal)
    assert res.colour_corrected and res.reference == "image median"
    assert any("not a reflectance" in n for n in res.notes)
    assert "mean" not in res.comparable_statistics["melanin"]
