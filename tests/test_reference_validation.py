"""Metrics against a reference on known cases, the study table, and the validation of one subject."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from napari_skinps.validation.reference import (ValidationTable, compare_heights, simulate_reference,
                                                 validate_against_reference)
from napari_skinps.validation.reference_io import read_manifest, read_markers, read_reference
from napari_skinps.validation.registration import RegistrationError
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for
from napari_skinps.validation.metrics import ValidationError

PX = 0.02  # reference grid, mm
N, PERIOD = 128, 32  # 4 full periods across the field


def cosine(amplitude_mm: float, shape=(96, N)) -> np.ndarray:
    """``A·cos(2π(col − c0)/P)``, symmetric about the centre column: zero mean and no plane over the grid."""
    c = np.arange(shape[1]) - (shape[1] - 1) / 2
    return np.broadcast_to(amplitude_mm * np.cos(2 * np.pi * c / PERIOD), shape).copy()


@pytest.fixture
def reference():
    rng = np.random.default_rng(0)
    from scipy import ndimage

    return ndimage.gaussian_filter(rng.normal(0, 0.05, (96, N)), 3)


def test_identical_heights_have_zero_error(reference):
    c = compare_heights(reference, reference, pixel_size_mm=PX)
    assert c.rms_height_mm == pytest.approx(0, abs=1e-12)
    assert c.l2_normal_error == pytest.approx(0, abs=1e-7) and c.mean_angle_deg == pytest.approx(0, abs=1e-3)
    assert c.n_pixels == reference.size


def test_added_cosine_gives_its_rms_and_piston_tilt_are_removed(reference):
    A = 0.01
    rr, cc = np.indices(reference.shape)
    tilted = reference + cosine(A) + 0.7 + 0.003 * cc - 0.002 * rr  # piston and tilt must not count
    c = compare_heights(tilted, reference, pixel_size_mm=PX)
    assert c.rms_height_mm == pytest.approx(A / np.sqrt(2), rel=1e-6)
    # the samples sit half a pixel off the crests (even width, centred): max |e| = A·cos(π/P)
    np.testing.assert_allclose(np.nanmax(np.abs(c.height_error_mm)), A * np.cos(np.pi / PERIOD), rtol=1e-4)


def test_normal_error_of_a_cosine_on_flat(reference):
    A = 0.02
    flat = np.zeros((96, N))
    c = compare_heights(cosine(A), flat, pixel_size_mm=PX)
    w = 2 * np.pi / (PERIOD * PX)  # rad/mm

    def mean_over_period(f):
        return integrate.quad(lambda x: f(A * w * np.sin(w * x)), 0, 2 * np.pi / w)[0] / (2 * np.pi / w)

    # ‖n − ẑ‖ = sqrt(2 − 2/sqrt(1 + p²)), angle = atan|p|, p = −A·w·sin(w·x) (continuous truth)
    l2 = mean_over_period(lambda p: np.sqrt(2 - 2 / np.sqrt(1 + p * p)))
    ang = np.degrees(mean_over_period(lambda p: np.arctan(abs(p))))
    assert c.l2_normal_error == pytest.approx(l2, rel=0.01)  # central differences: 0.6 % low at 32 px/period
    assert c.mean_angle_deg == pytest.approx(ang, rel=0.01)


def test_compare_rejects_shape_mismatch(reference):
    with pytest.raises(ValidationError, match=r"reference's shape \(96, 128\)"):
        compare_heights(reference[:10], reference, pixel_size_mm=PX)
    with pytest.raises(ValueError, match="pixel_size_mm is missing"):
        compare_heights(reference, reference, pixel_size_mm=None)


def test_study_table_means_and_sds(reference):
    amplitudes = {"Caucasian": [0.004, 0.010, 0.007], "Asian": [0.002, 0.012]}
    rows = []
    for group, amps in amplitudes.items():
        for i, A in enumerate(amps):
            for method, channel, k in (("ps", "red", 1.0), ("ps", "blue", 2.0), ("spread", "corrected", 0.5)):
                c = compare_heights(reference + cosine(k * A), reference, pixel_size_mm=PX)
                rows.append({"subject_id": f"{group}-{i}", "group": group, "method": method, "channel": channel,
                             **c.metrics(), "icp_rms_mm": 0.0})
    table = ValidationTable(tuple(rows))
    summ = {(s["group"], s["method"], s["channel"]): s for s in table.summary()}
    for group, amps in amplitudes.items():
        a = np.array(amps) / np.sqrt(2)
        s = summ[(group, "ps", "blue")]
        assert s["rms_height_mm_mean"] == pytest.approx(2 * a.mean(), rel=1e-5)
        assert s["rms_height_mm_sd"] == pytest.approx(2 * a.std(ddof=1), rel=1e-5)
        assert s["n_subjects"] == len(amps)
    md = table.to_markdown()
    # thesis layout: a Mean row and an SD row per group, PS channels first then the method; µm
    assert "| Group | | red | blue | spread |" in md
    cauc_mean = np.mean(amplitudes["Caucasian"]) / np.sqrt(2) * 1000
    assert f"| Caucasian | Mean | {cauc_mean:.2f} | {2 * cauc_mean:.2f} | {cauc_mean / 2:.2f} |" in md
    assert "|  | SD |" in md and "Subjects per group: Caucasian 3, Asian 2" in md
    csv_text = table.to_csv_text(summary=True)
    assert csv_text.splitlines()[0].startswith("group,method,channel,n_subjects,rms_height_mm_mean")
    one = ValidationTable(tuple(rows[:1])).to_markdown()
    assert "| SD | – |" in one  # a single subject has no SD


@pytest.fixture(scope="module")
def subject():
    ps, rps = 0.05, 0.035
    h = skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=ps, seed=8)).height_mm
    ref, M = simulate_reference(h, pixel_size_mm=ps, reference_pixel_size_mm=rps, shape=(150, 150),
                                rotation_deg=-17.0, origin_mm=(3.0, -4.0), tilt=(0.02, 0.0), noise_mm=0.002)
    return h, ref, ps, rps


def test_validate_against_reference_per_channel(subject):
    h, ref, ps, rps = subject
    heights = {"ps": {"red": h, "green": 1.2 * h, "blue": 1.4 * h}}
    res = validate_against_reference(heights, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps,
                                     subject_id="S1", group="G")
    assert res.registration.converged and abs(res.registration.rotation_deg + 17.0) < 0.2
    red, green, blue = (res.comparisons[("ps", c)] for c in ("red", "green", "blue"))
    # red is the truth: only the reference's 2 µm noise remains
    assert 0.0015 < red.rms_height_mm < 0.0030
    # k·h against h: the error is (k − 1)·(h − plane) on the field, in quadrature with the noise
    rr, cc = np.nonzero(np.isfinite(ref))
    hv = ref[rr, cc].astype(np.float64) - 0.02 * cc * rps  # the reference minus its known tilt ≈ h there
    A = np.column_stack([np.ones(rr.size), cc, rr])
    relief_rms = np.sqrt(np.mean((hv - A @ np.linalg.lstsq(A, hv, rcond=None)[0]) ** 2))
    for k, cmp in ((1.2, green), (1.4, blue)):
        expected = np.hypot((k - 1) * relief_rms, 0.002)
        assert cmp.rms_height_mm == pytest.approx(expected, rel=0.1)
    assert red.l2_normal_error < green.l2_normal_error < blue.l2_normal_error
    rows = res.rows()
    assert {(r["channel"], r["subject_id"], r["group"]) for r in rows} == {("red", "S1", "G"), ("green", "S1", "G"),
                                                                         ("blue", "S1", "G")}


def test_no_table_on_a_failed_registration(subject):
    h, ref, ps, rps = subject
    with pytest.raises(RegistrationError, match="S9 did not converge"):
        validate_against_reference({"ps": {"red": h}}, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps,
                                   subject_id="S9", max_iterations=1)
    with pytest.raises(ValidationError, match="same shape"):
        validate_against_reference({"ps": {"red": h, "green": h[:100]}}, ref, pixel_size_mm=ps,
                                   reference_pixel_size_mm=rps)


def test_reference_files(tmp_path, subject):
    from napari_skinps.io.x3p import write_x3p
    from napari_skinps.io.native import write_height_tiff

    _, ref, _, rps = subject
    write_height_tiff(tmp_path / "ref.tif", ref, pixel_size_mm=rps)
    h, px = read_reference(tmp_path / "ref.tif")
    assert px == pytest.approx(rps) and np.array_equal(h, ref, equal_nan=True)
    write_x3p(tmp_path / "ref.x3p", np.nan_to_num(ref), pixel_size_mm=rps)
    assert read_reference(tmp_path / "ref.x3p")[1] == pytest.approx(rps)
    write_height_tiff(tmp_path / "nopx.tif", ref, pixel_size_mm=None)
    with pytest.raises(ValidationError, match="has no pixel size"):
        read_reference(tmp_path / "nopx.tif")
    np.save(tmp_path / "ref.npy", ref)
    assert read_reference(tmp_path / "ref.npy", pixel_size_mm=0.03)[1] == 0.03
    (tmp_path / "m.csv").write_text("ref_row_mm,ref_col_mm,our_row_mm,our_col_mm\n1,2,3,4\n5,6,7,8\n")
    r, o = read_markers(tmp_path / "m.csv")
    np.testing.assert_array_equal(r, [[1, 2], [5, 6]]) and np.testing.assert_array_equal(o, [[3, 4], [7, 8]])
    (tmp_path / "study.csv").write_text("subject_id,group,recon_dir\nS1,A,r1\n")
    with pytest.raises(ValidationError, match="missing: reference"):
        read_manifest(tmp_path / "study.csv")
    (tmp_path / "study.csv").write_text("subject_id,group,recon_dir,reference,corrected:spread\nS1,A,r1,ref.tif,c.tif\n"
                                        "S1,B,r2,ref.tif,\n")
    with pytest.raises(ValidationError, match="line 3: subject_id 'S1' is empty or repeated"):
        read_manifest(tmp_path / "study.csv")
