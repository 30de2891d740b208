"""The study's tidy change table and its paired statistics per group (Qt-free; pandas + scipy.stats).

:func:`changes_table` — one row per subject × zone × follow-up visit × ROI × channel × parameter, from the pairs
(:class:`~napari_skinps.study.compare.PairComparison`) and their keys: the keys' columns (``subject_id``,
``zone``, ``visit``, ``group`` and every covariate, in the order given), then ``roi``, ``channel``,
``parameter``, ``unit``, ``baseline``, ``value``, ``change`` (= value − baseline) and ``change_percent``
(= 100 · change / |baseline|).

:func:`statistics_table` — one row per group × visit × ROI × channel × parameter (columns :data:`STATISTICS_COLUMNS`):

===========================  ==========================================================================================
``group, visit, roi, channel, parameter, unit``   what the row summarises (``group`` "all" without a group column)
``n``                        pairs with a finite baseline and value
``baseline_mean``            mean baseline value; ``value_mean`` mean follow-up value
``change_mean, change_sd``   mean and sample SD (ddof 1) of the change, in the parameter's unit
``change_ci_low/high``       95 % confidence interval of the mean change: mean ± t₀.₉₇₅,ₙ₋₁ · SD / √n (Student t)
``change_percent_*``         the same four for ``change_percent`` (mean, sd, ci_low, ci_high; %)
``t_statistic, t_p_value``   paired t-test of value against baseline (``scipy.stats.ttest_rel``, two-sided)
``wilcoxon_statistic``       Wilcoxon signed-rank test of value against baseline (``scipy.stats.wilcoxon``, two-sided;
``wilcoxon_p_value``         exact for small n without ties, zero differences dropped — scipy's defaults)
``p_value``                  the paired t-test's p (the primary test; Wilcoxon is the distribution-free check)
``effect_size_dz``           Cohen's d_z = mean change / SD of the change (the paired design's standardised effect)
``reference_group``          between groups: the group this row is compared with (empty on that group's own rows)
``between_mean_difference``  mean change of this group − mean change of the reference group
``welch_t_statistic``        Welch's unequal-variance t-test of the changes, this group vs the reference
``welch_p_value``            (``scipy.stats.ttest_ind(equal_var=False)``, two-sided)
``mannwhitney_statistic``    Mann–Whitney U of the changes, this group vs the reference (``scipy.stats.mannwhitneyu``,
``mannwhitney_p_value``      two-sided)
``reason``                   why numbers are NaN (``n = 1 < 2``, no variation, ...), empty when none are
===========================  ==========================================================================================

The reference group is the one named ``control``, ``placebo``, ``vehicle``, ``sham`` or ``untreated`` (case
ignored), else the first in sorted order; ``reference_group=`` chooses it. Nothing raises for small samples:
n < 2 (or a constant change) gives NaN with the reason.

References
----------
Cohen J. (1988) Statistical Power Analysis for the Behavioral Sciences, 2nd ed., §2.3.5 (d_z for paired designs).
Welch B. L. (1947) Biometrika 34:28-35. Wilcoxon F. (1945) Biometrics Bull. 1:80-83. Mann H. B., Whitney D. R.
(1947) Ann. Math. Stat. 18:50-60.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = ["CHANGE_VALUE_COLUMNS", "KEY_COLUMNS", "REFERENCE_GROUP_NAMES", "STATISTICS_COLUMNS", "changes_table",
           "statistics_table"]

KEY_COLUMNS = ("subject_id", "zone", "visit", "group")
CHANGE_VALUE_COLUMNS = ("roi", "channel", "parameter", "unit", "baseline", "value", "change", "change_percent")
_BY = ("group", "visit", "roi", "channel", "parameter", "unit")
STATISTICS_COLUMNS = (
    *_BY, "n", "baseline_mean", "value_mean",
    "change_mean", "change_sd", "change_ci_low", "change_ci_high",
    "change_percent_mean", "change_percent_sd", "change_percent_ci_low", "change_percent_ci_high",
    "t_statistic", "t_p_value", "wilcoxon_statistic", "wilcoxon_p_value", "p_value", "effect_size_dz",
    "reference_group", "between_mean_difference", "welch_t_statistic", "welch_p_value",
    "mannwhitney_statistic", "mannwhitney_p_value", "reason")
REFERENCE_GROUP_NAMES = ("control", "placebo", "vehicle", "sham", "untreated")
_NAN = math.nan


def changes_table(pairs):
    """The tidy change table (module docstring) of ``(keys, PairComparison)`` items.

    Parameters
    ----------
    pairs : iterable of (dict, PairComparison)
        ``keys``: ``subject_id``, ``zone``, ``visit`` (the follow-up's), ``group`` and any covariates.

    Returns
    -------
    pandas.DataFrame
        Key columns (:data:`KEY_COLUMNS` first, then the covariates in first-seen order), then
        :data:`CHANGE_VALUE_COLUMNS`; empty (with those columns) for no pairs.
    """
    import pandas as pd

    records, keys_seen = [], list(KEY_COLUMNS)
    for keys, pair in pairs:
        for k in keys:
            if k not in keys_seen:
                keys_seen.append(k)
        for row in pair.rows:
            records.append({**keys, **{c: row.get(c) for c in CHANGE_VALUE_COLUMNS}})
    columns = keys_seen + list(CHANGE_VALUE_COLUMNS)
    frame = pd.DataFrame.from_records(records, columns=columns)
    for c in ("baseline", "value", "change", "change_percent"):
        frame[c] = pd.to_numeric(frame[c], errors="coerce").astype(float)
    return frame


def _mean_sd_ci(x: np.ndarray) -> tuple[float, float, float, float]:
    """Mean, SD (ddof 1), and the 95 % Student-t interval of the mean; NaN where n is too small."""
    from scipy import stats

    n = x.size
    if n == 0:
        return _NAN, _NAN, _NAN, _NAN
    mean = float(np.mean(x))
    if n < 2:
        return mean, _NAN, _NAN, _NAN
    sd = float(np.std(x, ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return mean, sd, mean - half, mean + half


def _quiet(fn, *args, **kw):
    """A scipy test's (statistic, p) as floats; NaN when it cannot be computed (degenerate input)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = fn(*args, **kw)
        except ValueError:
            return _NAN, _NAN
    return float(res.statistic), float(res.pvalue)


def _paired(base: np.ndarray, value: np.ndarray, reasons: list) -> dict:
    from scipy import stats

    d = value - base
    n = d.size
    out = dict.fromkeys(("t_statistic", "t_p_value", "wilcoxon_statistic", "wilcoxon_p_value", "effect_size_dz"),
                        _NAN)
    if n < 2:
        reasons.append(f"n = {n} < 2: no spread, no test")
        return out
    sd = float(np.std(d, ddof=1))
    if not sd > 0:
        reasons.append("every change is the same: no t-test or effect size")
    else:
        out["t_statistic"], out["t_p_value"] = _quiet(stats.ttest_rel, value, base)
        out["effect_size_dz"] = float(np.mean(d)) / sd
    if not np.any(d != 0):
        reasons.append("every change is 0: no Wilcoxon test")
    else:
        out["wilcoxon_statistic"], out["wilcoxon_p_value"] = _quiet(stats.wilcoxon, value, base)
    return out


def _between(d: np.ndarray, d_ref: np.ndarray, reasons: list) -> dict:
    from scipy import stats

    out = dict.fromkeys(("between_mean_difference", "welch_t_statistic", "welch_p_value", "mannwhitney_statistic",
                         "mannwhitney_p_value"), _NAN)
    if d.size and d_ref.size:
        out["between_mean_difference"] = float(np.mean(d) - np.mean(d_ref))
    if d.size < 2 or d_ref.size < 2:
        reasons.append(f"between groups: n = {d.size} and {d_ref.size}, need 2 each")
        return out
    if np.std(d, ddof=1) > 0 or np.std(d_ref, ddof=1) > 0:
        out["welch_t_statistic"], out["welch_p_value"] = _quiet(stats.ttest_ind, d, d_ref, equal_var=False)
    else:
        reasons.append("between groups: no variation in either group: no Welch test")
    out["mannwhitney_statistic"], out["mannwhitney_p_value"] = _quiet(stats.mannwhitneyu, d, d_ref,
                                                                      alternative="two-sided")
    return out


def _reference(groups, given: str | None) -> str | None:
    groups = [str(g) for g in groups]
    if len(groups) < 2:
        return None
    if given is not None:
        return str(given)
    for g in sorted(groups):
        if g.strip().lower() in REFERENCE_GROUP_NAMES:
            return g
    return sorted(groups)[0]


def statistics_table(changes, *, reference_group: str | None = None):
    """Paired statistics of the changes per group × visit × ROI × channel × parameter (module docstring).

    Parameters
    ----------
    changes : pandas.DataFrame
        :func:`changes_table`'s frame (a ``group`` column is optional).
    reference_group : str, optional
        The group the others are compared with (default: module docstring).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`STATISTICS_COLUMNS`; empty (with them) for an empty table.
    """
    import pandas as pd

    df = changes.copy()
    if "group" not in df.columns:
        df["group"] = "all"
    df["group"] = df["group"].fillna("").astype(str).replace("", "all")
    for c in ("roi", "channel", "unit"):
        if c not in df.columns:
            df[c] = ""
        df[c] = df[c].fillna("").astype(str)
    if df.empty:
        return pd.DataFrame(columns=list(STATISTICS_COLUMNS))
    ref = _reference(df["group"].unique(), reference_group)
    rows = []
    for key, sub in df.groupby(list(_BY), sort=False, dropna=False):
        ok = np.isfinite(sub["baseline"].to_numpy(float)) & np.isfinite(sub["value"].to_numpy(float))
        sub = sub[ok]
        base, value = sub["baseline"].to_numpy(float), sub["value"].to_numpy(float)
        reasons: list[str] = []
        row = dict(zip(_BY, key))
        row["n"] = int(base.size)
        row["baseline_mean"] = float(np.mean(base)) if base.size else _NAN
        row["value_mean"] = float(np.mean(value)) if value.size else _NAN
        for name, x in (("change", value - base), ("change_percent", sub["change_percent"].to_numpy(float))):
            x = x[np.isfinite(x)]
            row[f"{name}_mean"], row[f"{name}_sd"], row[f"{name}_ci_low"], row[f"{name}_ci_high"] = _mean_sd_ci(x)
        row.update(_paired(base, value, reasons))
        row["p_value"] = row["t_p_value"]
        row["reference_group"] = ""
        between = dict.fromkeys(("between_mean_difference", "welch_t_statistic", "welch_p_value",
                                 "mannwhitney_statistic", "mannwhitney_p_value"), _NAN)
        if ref is not None and row["group"] != ref:
            other = df[(df["group"] == ref) & np.logical_and.reduce(
                [df[c] == row[c] for c in _BY if c != "group"])]
            d_ref = (other["value"] - other["baseline"]).to_numpy(float)
            row["reference_group"] = ref
            between = _between(value - base, d_ref[np.isfinite(d_ref)], reasons)
        row.update(between)
        row["reason"] = "; ".join(reasons)
        rows.append(row)
    return pd.DataFrame.from_records(rows, columns=list(STATISTICS_COLUMNS))
