"""Paired statistics of a study against hand-derived values (closed forms and tabulated quantiles, not scipy)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from napari_skinps.study.statistics import STATISTICS_COLUMNS, statistics_table

#: Student t 0.975 quantile with 4 degrees of freedom (Fisher & Yates, Statistical Tables, Table III).
T975_DF4 = 2.776445


def _rows(group, changes, *, visit="V1", parameter="Sa", baseline=10.0):
    return [dict(subject_id=f"{group[0]}{i}", zone="forehead", visit=visit, group=group, roi="map", channel="blue",
                 parameter=parameter, unit="mm", baseline=baseline, value=baseline + d, change=d,
                 change_percent=100.0 * d / baseline) for i, d in enumerate(changes)]


def _row(table, group, visit="V1"):
    (i,) = table.index[(table.group == group) & (table.visit == visit)]
    return table.loc[i]


def test_paired_statistics_of_a_hand_table():
    """Changes 1..5: mean 3, SD √2.5, t = 3/(√2.5/√5) = 3√2, 95 % CI 3 ± t₀.₉₇₅,₄·√0.5, d_z = 3/√2.5; the
    signed-rank test of five positive differences has the exact two-sided p 2/2⁵."""
    table = statistics_table(pd.DataFrame(_rows("treated", [1, 2, 3, 4, 5])))
    assert list(table.columns) == list(STATISTICS_COLUMNS)
    r = _row(table, "treated")
    assert r.n == 5 and r.change_mean == pytest.approx(3.0) and r.change_sd == pytest.approx(math.sqrt(2.5))
    assert r.t_statistic == pytest.approx(3 * math.sqrt(2))
    half = T975_DF4 * math.sqrt(0.5)
    assert (r.change_ci_low, r.change_ci_high) == pytest.approx((3 - half, 3 + half), rel=1e-6)
    assert (r.change_percent_mean, r.change_percent_ci_high) == pytest.approx((30.0, 10 * (3 + half)), rel=1e-6)
    assert r.effect_size_dz == pytest.approx(3 / math.sqrt(2.5))
    assert r.wilcoxon_statistic == 0 and r.wilcoxon_p_value == pytest.approx(2 / 32)
    assert r.p_value == r.t_p_value and 0.01 < r.p_value < 0.02  # t = 4.24 on 4 df: between the 0.02 and 0.01 points
    assert r.reference_group == "" and r.reason == ""


def test_between_groups_welch_and_mann_whitney():
    """Treated changes 1..5 against placebo (0.5, −0.5, 0): Welch t = 3 / √(2.5/5 + 0.25/3); every treated change
    exceeds every placebo one, so U = 15 and the exact two-sided p is 2 / C(8, 3)."""
    table = statistics_table(pd.DataFrame(_rows("treated", [1, 2, 3, 4, 5]) + _rows("placebo", [0.5, -0.5, 0.0])))
    r = _row(table, "treated")
    assert r.reference_group == "placebo"  # the control-like name, though "placebo" < "treated" either way
    assert r.between_mean_difference == pytest.approx(3.0)
    assert r.welch_t_statistic == pytest.approx(3 / math.sqrt(2.5 / 5 + 0.25 / 3))
    assert r.mannwhitney_statistic == 15 and r.mannwhitney_p_value == pytest.approx(2 / 56)
    p = _row(table, "placebo")
    assert p.reference_group == "" and math.isnan(p.welch_p_value)
    assert p.change_mean == pytest.approx(0.0) and p.t_statistic == pytest.approx(0.0)


def test_control_name_is_the_reference_and_it_can_be_chosen():
    rows = _rows("A", [1, 2, 3]) + _rows("control", [0.1, 0.2, 0.0])
    assert _row(statistics_table(pd.DataFrame(rows)), "A").reference_group == "control"
    t = statistics_table(pd.DataFrame(rows), reference_group="A")
    assert _row(t, "control").reference_group == "A" and _row(t, "A").reference_group == ""


def test_small_or_degenerate_samples_give_nan_with_a_reason():
    rows = _rows("treated", [-1.0], visit="V2") + _rows("treated", [2.0, 2.0, 2.0], visit="V3") \
        + _rows("treated", [0.0, 0.0], visit="V4")
    table = statistics_table(pd.DataFrame(rows))
    one = _row(table, "treated", "V2")
    assert one.n == 1 and one.change_mean == -1.0
    assert all(math.isnan(one[c]) for c in ("change_sd", "change_ci_low", "t_p_value", "wilcoxon_p_value",
                                            "effect_size_dz", "p_value"))
    assert "n = 1 < 2" in one.reason
    same = _row(table, "treated", "V3")
    assert same.change_sd == 0 and math.isnan(same.t_statistic) and "same" in same.reason
    assert not math.isnan(same.wilcoxon_statistic)  # three equal non-zero differences still have ranks
    zero = _row(table, "treated", "V4")
    assert math.isnan(zero.wilcoxon_p_value) and "every change is 0" in zero.reason


def test_missing_values_are_left_out_and_no_group_is_all():
    rows = _rows("x", [1.0, 2.0, 3.0])
    rows[1]["value"] = float("nan")
    df = pd.DataFrame(rows).drop(columns="group")
    r = statistics_table(df).iloc[0]
    assert r.group == "all" and r.n == 2 and r.change_mean == pytest.approx(2.0)
    assert statistics_table(df.iloc[:0]).empty
