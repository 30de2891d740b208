"""ISO 4287 / ISO 4288 profile parameters against closed forms of analytic profiles."""

import numpy as np
import pytest

from napari_skinps.roughness.filters import profile_filter
from napari_skinps.roughness.result import RoughnessError
from napari_skinps.roughness.profile import (ISO4288_RA_TABLE, PROFILE_PARAMETERS, iso4288_cutoff,
                                             profile_parameters, select_cutoff_iso4288)

A, LAM, DX, LR = 0.02, 0.1, 0.0005, 0.8  # mm; 200 samples per period, 8 periods per sampling length


def sinusoid(n_lengths=5.5, phase=0.3):
    x = np.arange(int(round(n_lengths * LR / DX))) * DX
    return A * np.sin(2 * np.pi * x / LAM + phase)


def test_sinusoid_closed_forms():
    r = profile_parameters(sinusoid(), pixel_size_mm=DX, sampling_length_mm=LR)
    assert r["Ra"] == pytest.approx(2 * A / np.pi, rel=1e-4)
    assert r["Rq"] == pytest.approx(A / np.sqrt(2), rel=1e-4)
    assert r["Rsk"] == pytest.approx(0.0, abs=1e-6)
    assert r["Rku"] == pytest.approx(1.5, rel=1e-4)
    for name in ("Rp", "Rv"):
        assert r[name] == pytest.approx(A, rel=1e-3)
    assert r["Rz"] == pytest.approx(2 * A, rel=1e-3) and r["Rt"] == pytest.approx(2 * A, rel=1e-3)
    assert r["Rdq"] == pytest.approx(2 * np.pi * A / LAM / np.sqrt(2), rel=1e-4)
    assert dict(r.units) == PROFILE_PARAMETERS
    assert r.settings["samples_per_sampling_length"] == 1600 and r.settings["n_sampling"] == 5


def test_rz_is_mean_over_sampling_lengths_rt_over_evaluation_length():
    z = np.zeros(5 * 1600)
    z[800] = 1.0  # one peak in sampling length 0
    z[2 * 1600 + 5] = -0.5  # one valley in sampling length 2
    r = profile_parameters(z, pixel_size_mm=DX, sampling_length_mm=LR, reference="none")
    assert r["Rp"] == pytest.approx(1.0 / 5)
    assert r["Rv"] == pytest.approx(0.5 / 5)
    assert r["Rz"] == pytest.approx(1.5 / 5)
    assert r["Rt"] == pytest.approx(1.5)


def test_n_sampling_and_central_evaluation():
    z = sinusoid(n_lengths=3.2)
    r = profile_parameters(z, pixel_size_mm=DX, sampling_length_mm=LR, n_sampling=3)
    assert r["Ra"] == pytest.approx(2 * A / np.pi, rel=1e-4)
    assert r.settings["evaluation_start_index"] == (z.size - 3 * 1600) // 2


def test_nan_and_mask_are_excluded():
    z = sinusoid()
    rng = np.random.default_rng(1)
    bad = rng.random(z.size) < 0.02
    z_nan = np.where(bad, np.nan, z)
    z_garbage = np.where(bad, 10.0, z)
    a = profile_parameters(z_nan, pixel_size_mm=DX, sampling_length_mm=LR)
    b = profile_parameters(z_garbage, pixel_size_mm=DX, sampling_length_mm=LR, mask=~bad)
    assert a.values == b.values
    assert a["Ra"] == pytest.approx(2 * A / np.pi, rel=0.01)
    assert a["Rq"] == pytest.approx(A / np.sqrt(2), rel=0.01)


def test_filtered_sinusoid_inside_the_passband():
    # roughness profile of a short-wave sinusoid on a long-wave form: the form goes, the sinusoid stays
    x = np.arange(12000) * DX
    z = A * np.sin(2 * np.pi * x / LAM) + 0.5 * np.sin(2 * np.pi * x / 20.0)
    rough = profile_filter(z, cutoff_mm=LR, pixel_size_mm=DX)
    r = profile_parameters(rough, pixel_size_mm=DX, sampling_length_mm=LR)
    assert r["Ra"] == pytest.approx(2 * A / np.pi, rel=0.01)  # transmission at λc/8: 2^-64 ~ 0


@pytest.mark.parametrize("kw, expected", [
    ({"Ra_mm": 0.5e-3}, 0.8), ({"Ra_mm": 5e-3}, 2.5), ({"Ra_mm": 20e-3}, 8.0), ({"Ra_mm": 0.01e-3}, 0.08),
    ({"Ra_mm": 0.1e-3}, 0.25), ({"Ra_mm": 0.05e-3}, 0.25),
    ({"Rz_mm": 0.3e-3}, 0.25), ({"Rz_mm": 10e-3}, 0.8), ({"Rz_mm": 30e-3}, 2.5), ({"Rz_mm": 100e-3}, 8.0),
])
def test_iso4288_table(kw, expected):
    assert iso4288_cutoff(**kw) == expected


def test_iso4288_table_rows_are_contiguous():
    for (_, hi, _), (lo, _, _) in zip(ISO4288_RA_TABLE, ISO4288_RA_TABLE[1:]):
        assert hi == lo


@pytest.mark.parametrize("kw, match", [
    ({}, "exactly one of Ra_mm and Rz_mm"),
    ({"Ra_mm": 1e-3, "Rz_mm": 1e-2}, "exactly one"),
    ({"Ra_mm": 0.1}, "outside the ISO 4288 table"),
    ({"Rz_mm": -1.0}, "Rz_mm must be a positive"),
])
def test_iso4288_errors(kw, match):
    with pytest.raises(RoughnessError, match=match):
        iso4288_cutoff(**kw)


@pytest.mark.parametrize("kw, match", [
    ({"sampling_length_mm": 2.5}, "evaluation length is 5 x 2.5 mm"),
    ({"pixel_size_mm": 0.0}, "pixel_size_mm must be a positive"),
    ({"n_sampling": 0}, "n_sampling must be a positive integer"),
    ({"reference": "median"}, "reference must be"),
    ({"mask": np.ones(3, bool)}, "mask must have profile_mm's shape"),
])
def test_errors_name_the_argument(kw, match):
    args = {"pixel_size_mm": DX, "sampling_length_mm": LR, **kw}
    with pytest.raises(RoughnessError, match=match):
        profile_parameters(sinusoid(), **args)


def test_masked_sampling_length_is_an_error():
    z = sinusoid(n_lengths=5)
    mask = np.ones(z.size, bool)
    mask[1600:3200] = False
    with pytest.raises(RoughnessError, match=r"sampling length\(s\) \[1\] have < 2 valid samples"):
        profile_parameters(z, pixel_size_mm=DX, sampling_length_mm=LR, mask=mask)


@pytest.mark.parametrize("ra_um, expected", [(0.05, 0.25), (0.5, 0.8), (5.0, 2.5)])
def test_select_cutoff_iso4288_converges_to_the_table_row(ra_um, expected):
    # band-limited random profile whose Ra (after filtering) falls well inside one table row
    dx = 0.0005 if expected < 1 else 0.002
    rng = np.random.default_rng(0)
    n = int(5.5 * expected / dx)
    f = np.fft.rfftfreq(n, dx)
    spec = np.where((f > 4 / expected) & (f < 40 / expected), 1.0, 0.0) * np.exp(2j * np.pi * rng.random(f.size))
    z = np.fft.irfft(spec, n)
    z *= ra_um * 1e-3 / np.mean(np.abs(z))
    lc, res = select_cutoff_iso4288(z, pixel_size_mm=dx, start_cutoff_mm=0.8)
    assert lc == expected
    assert iso4288_cutoff(Ra_mm=res["Ra"]) == expected
    assert res.settings["sampling_length_mm"] == expected


# --- Rsm (ISO 4287 mean width of profile elements, §3.1.1 discrimination) -----------------------------------
@pytest.mark.parametrize("period_mm", [0.05, 0.1, 0.137])
def test_rsm_of_a_sinusoid_is_its_period(period_mm):
    x = np.arange(int(5.5 * LR / DX)) * DX
    r = profile_parameters(A * np.sin(2 * np.pi * x / period_mm + 0.3), pixel_size_mm=DX, sampling_length_mm=LR)
    assert r["Rsm"] == pytest.approx(period_mm, rel=2e-3) and r.units["Rsm"] == "mm"


def _cycles(*cycles, repeat):
    """Whole sine cycles ``(period_mm, amplitude_mm)`` one after the other, ``repeat`` times."""
    parts = [amp * np.sin(2 * np.pi * np.arange(n) / n) for _ in range(repeat)
             for period, amp in cycles if (n := int(round(period / DX)))]
    return np.concatenate(parts)


def test_rsm_of_a_two_period_profile_is_the_mean_width():
    # elements of 0.06 and 0.10 mm, alternating; 15 pairs per 2.4 mm sampling length (whose 1 % is below the
    # narrower half-wave), so the element cut by its ends shifts the mean by < 1 %
    z = _cycles((0.06, A), (0.10, A), repeat=80)
    r = profile_parameters(z, pixel_size_mm=DX, sampling_length_mm=2.4)
    assert r["Rsm"] == pytest.approx(0.08, rel=0.01)


def test_rsm_height_discrimination_at_ten_percent_of_rz():
    # Rz = 2A; a cycle of amplitude 4 % of Rz is no element of its own (it widens its neighbour), 16 % is one
    shallow = profile_parameters(_cycles((0.1, A), (0.1, 0.04 * 2 * A), repeat=30), pixel_size_mm=DX,
                                 sampling_length_mm=LR)
    assert shallow["Rsm"] == pytest.approx(0.2, rel=0.02)
    deep = profile_parameters(_cycles((0.1, A), (0.1, 0.16 * 2 * A), repeat=30), pixel_size_mm=DX,
                              sampling_length_mm=LR)
    assert deep["Rsm"] == pytest.approx(0.1, rel=0.02)


def test_rsm_spacing_discrimination_at_one_percent_of_the_sampling_length():
    # a ripple of 40 % Rz crosses the mean line near the big sinusoid's crossings; its elements are 0.005 mm
    # wide, under 1 % of lr = 0.008 mm, so they are merged and Rsm stays the sinusoid's period
    x = np.arange(int(5.5 * LR / DX)) * DX
    z = A * np.sin(2 * np.pi * x / LAM) + 0.4 * A * np.sin(2 * np.pi * x / 0.005)
    assert profile_parameters(z, pixel_size_mm=DX, sampling_length_mm=LR)["Rsm"] == pytest.approx(LAM, rel=0.02)
