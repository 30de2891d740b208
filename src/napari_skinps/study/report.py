"""The study's self-contained HTML report (one file a researcher can send: no external file, script or CDN).

:func:`write_report` writes ``report.html`` with, in order: the summary (acquisitions, pairs, failures), the
statistics table (:func:`napari_skinps.study.statistics.statistics_table`'s main columns, every number to 4
significant digits), per-parameter plots (baseline against follow-up per subject, joined per subject, coloured by
group; the distribution of the percentage change per group, each subject a point over a box), a thumbnail of every
pair's difference map, the failures, the settings and the software versions. The plots are inline SVG written
directly (vector, searchable, each subject's line names it on hover; a plotting library took seconds per study);
the difference maps are PNGs embedded as base64 ``data:`` URIs.

Every string from the data is escaped (:func:`html.escape`), and paths are never shown absolute: a path inside the
report's folder becomes relative to it, any other absolute path its last part (settings and failure messages name
files).

Public objects
--------------
write_report           write the report (atomic, :func:`napari_skinps.io.native.atomic_write`)
PLOT_PARAMETERS        the parameters plotted by default (when present); the table has them all
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import time
from pathlib import Path

import numpy as np

__all__ = ["PLOT_PARAMETERS", "write_report"]

#: Plotted by default, in this order, when the changes have them (every parameter is in the statistics table).
PLOT_PARAMETERS = ("Sa", "Sq", "Sz", "Sdr", "wrinkle_count", "wrinkle_volume_in_roi", "wrinkle_length_in_roi")
_TABLE = ("group", "visit", "roi", "channel", "parameter", "unit", "n", "change_mean", "change_sd",
          "change_percent_mean", "change_percent_ci_low", "change_percent_ci_high", "p_value", "wilcoxon_p_value",
          "effect_size_dz", "reference_group", "welch_p_value", "mannwhitney_p_value", "reason")
_ABS = re.compile(r"(?<![\w.~-])(?:[A-Za-z]:[\\/]|/)(?:[^\s/\\'\"<>:;,()]+[\\/])*([^\s/\\'\"<>:;,()]*)")
_CSS = """body{font-family:sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:2px 6px}
th{background:#eee}td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{display:inline-block;margin:6px;vertical-align:top}figcaption{font-size:12px}
pre{background:#f6f6f6;padding:8px;font-size:12px;overflow:auto}img{max-width:100%}"""


def _clean(text, root: Path | None) -> str:
    """``text`` with absolute paths made relative to ``root`` (when inside it) or cut to their last part."""
    s = str(text)
    if root is not None:
        for r in {str(root), str(root.resolve())}:
            s = s.replace(r.rstrip("/\\") + "/", "").replace(r.rstrip("/\\") + "\\", "")
    return _ABS.sub(lambda m: m.group(1) or ".", s)


def _esc(text, root) -> str:
    return html.escape(_clean(text, root), quote=True)


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "NaN" if not math.isfinite(float(v)) else f"{float(v):.4g}"
    return "" if v is None else str(v)


def _frame(data):
    import pandas as pd

    if data is None:
        return pd.DataFrame()
    if isinstance(data, pd.DataFrame):
        return data
    if isinstance(data, (str, Path)):
        return pd.read_csv(data)
    return pd.DataFrame(list(data))


def _table(df, columns, root, *, limit: int | None = None) -> str:
    cols = [c for c in columns if c in df.columns] if columns else list(df.columns)
    if not cols or df.empty:
        return "<p>None.</p>"
    head = "".join(f"<th>{_esc(c, root)}</th>" for c in cols)
    body = []
    for rec in df[cols].head(limit).itertuples(index=False):
        cells = []
        for v in rec:
            num = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            cells.append(f"<td class=\"num\">{_esc(_fmt(v), root)}</td>" if num else f"<td>{_esc(_fmt(v), root)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    more = f"<p>{len(df) - limit} more rows in the CSV.</p>" if limit is not None and len(df) > limit else ""
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>{more}"


def _img(png: bytes, alt: str, root) -> str:
    return f"<img alt=\"{_esc(alt, root)}\" src=\"data:image/png;base64,{base64.b64encode(png).decode('ascii')}\">"


#: matplotlib's "tab10" colours (one per group)
_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
            "#17becf")
#: the plot's size and its two panels' box ``(left, right)``, ``(top, bottom)`` in SVG px
_W, _H, _PANELS, _Y = 660, 250, ((70, 310), (410, 650)), (34, 206)


def _ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values covering ``[lo, hi]`` (step 1, 2, 2.5 or 5 × 10^k, about ``n`` of them)."""
    if not hi > lo:
        pad = abs(lo) * 0.1 or 1.0
        lo, hi = lo - pad, hi + pad
    raw = (hi - lo) / n
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    return np.arange(math.floor(lo / step), math.ceil(hi / step) + 1) * step


def _axis(ticks, x0: float, x1: float, label: str) -> tuple[list[str], object]:
    """A y axis with grid lines at ``ticks`` between x0 and x1, its rotated label; returns (elements, y(v))."""
    lo, hi = float(ticks[0]), float(ticks[-1])
    top, bottom = _Y

    def y(v):
        return bottom - (float(v) - lo) / (hi - lo) * (bottom - top)

    els = [f'<rect x="{x0}" y="{top}" width="{x1 - x0}" height="{bottom - top}" fill="none" stroke="#888"/>']
    for t in ticks:
        yy = y(t)
        els.append(f'<line x1="{x0}" x2="{x1}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="#eee"/>'
                   f'<text x="{x0 - 4}" y="{yy + 4:.1f}" text-anchor="end">{float(t):.4g}</text>')
    mid = (top + bottom) / 2
    els.append(f'<text x="{x0 - 52}" y="{mid}" text-anchor="middle" transform="rotate(-90 {x0 - 52} {mid})">'
               f'{html.escape(label)}</text>')
    return els, y


def _plot(sub, parameter: str, unit: str) -> str:
    """Baseline vs follow-up per subject (left: one line each, hover for its ID) and the % change per group (right:
    box of quartiles, whiskers to the furthest point within 1.5 IQR, each subject a dot), as inline SVG.

    Written directly (no plotting library: a study's report draws tens of plots, matplotlib took ~0.3 s each)."""
    groups = sorted(sub["group"].astype(str).unique()) if "group" in sub else ["all"]
    colour = {g: _COLOURS[i % len(_COLOURS)] for i, g in enumerate(groups)}
    gcol = sub["group"].astype(str) if "group" in sub else None
    els = [f'<text x="{_W / 2}" y="16" text-anchor="middle" font-size="13">{html.escape(parameter)}</text>']
    # left: baseline -> follow-up per subject
    (l0, l1), (r0, r1) = _PANELS
    pairs = sub[["baseline", "value"]].to_numpy(float)
    finite = pairs[np.isfinite(pairs)]
    ticks = _ticks(float(finite.min()), float(finite.max())) if finite.size else _ticks(0.0, 1.0)
    axis, y = _axis(ticks, l0, l1, f"{parameter} ({unit})" if unit else parameter)
    els += axis
    xb, xf = l0 + 0.22 * (l1 - l0), l0 + 0.78 * (l1 - l0)
    els.append(f'<text x="{xb}" y="{_Y[1] + 16}" text-anchor="middle">baseline</text>'
               f'<text x="{xf}" y="{_Y[1] + 16}" text-anchor="middle">follow-up</text>')
    names = sub["subject_id"].astype(str).tolist() if "subject_id" in sub else [""] * len(sub)
    for (b, v), g, name in zip(pairs, gcol if gcol is not None else ["all"] * len(sub), names):
        if not (math.isfinite(b) and math.isfinite(v)):
            continue
        c = colour[g]
        els.append(f'<g class="subject" stroke="{c}" fill="{c}" opacity="0.8"><title>{html.escape(name)} '
                   f'({html.escape(g)})</title><line x1="{xb}" y1="{y(b):.1f}" x2="{xf}" y2="{y(v):.1f}"/>'
                   f'<circle cx="{xb}" cy="{y(b):.1f}" r="3"/><circle cx="{xf}" cy="{y(v):.1f}" r="3"/></g>')
    for i, g in enumerate(groups):  # legend
        els.append(f'<rect x="{l0 + 8}" y="{_Y[0] + 8 + 14 * i}" width="9" height="9" fill="{colour[g]}"/>'
                   f'<text x="{l0 + 21}" y="{_Y[0] + 16 + 14 * i}">{html.escape(g)}</text>')
    # right: % change per group
    data = [sub.loc[gcol == g, "change_percent"] if gcol is not None else sub["change_percent"] for g in groups]
    data = [d.to_numpy(float)[np.isfinite(d.to_numpy(float))] for d in data]
    every = np.concatenate([[0.0], *data])
    axis, y = _axis(_ticks(float(every.min()), float(every.max())), r0, r1, "change (%)")
    els += axis
    els.append(f'<line x1="{r0}" x2="{r1}" y1="{y(0):.1f}" y2="{y(0):.1f}" stroke="#999"/>')
    slot = (r1 - r0) / len(groups)
    for i, (g, d) in enumerate(zip(groups, data)):
        cx, c = r0 + (i + 0.5) * slot, colour[g]
        els.append(f'<text x="{cx:.1f}" y="{_Y[1] + 16}" text-anchor="middle">{html.escape(g)}</text>')
        if not d.size:
            continue
        q1, med, q3 = np.percentile(d, [25, 50, 75])
        lo_w, hi_w = d[d >= q1 - 1.5 * (q3 - q1)].min(), d[d <= q3 + 1.5 * (q3 - q1)].max()
        hw = 0.25 * slot
        els.append(f'<g class="box" stroke="#444" fill="none"><line x1="{cx:.1f}" x2="{cx:.1f}" y1="{y(lo_w):.1f}" '
                   f'y2="{y(hi_w):.1f}"/><rect x="{cx - hw:.1f}" y="{y(q3):.1f}" width="{2 * hw:.1f}" '
                   f'height="{max(y(q1) - y(q3), 0.5):.1f}" fill="#fff"/><line x1="{cx - hw:.1f}" x2="{cx + hw:.1f}" '
                   f'y1="{y(med):.1f}" y2="{y(med):.1f}" stroke="#e06000" stroke-width="2"/></g>')
        els += [f'<circle class="change" cx="{cx:.1f}" cy="{y(v):.1f}" r="3.5" fill="{c}" opacity="0.8"/>' for v in d]
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{_W}" height="{_H}" viewBox="0 0 {_W} {_H}" '
            f'font-family="sans-serif" font-size="11" role="img"><title>{html.escape(parameter)}</title>'
            + "".join(els) + "</svg>")


def _plots(changes, parameters, root) -> str:
    if changes.empty or "parameter" not in changes:
        return "<p>No pairs to plot.</p>"
    present = list(dict.fromkeys(changes["parameter"].astype(str)))
    wanted = [p for p in (parameters or PLOT_PARAMETERS) if p in present] or present[:6]
    out = []
    keys = [c for c in ("roi", "channel", "visit") if c in changes.columns]
    for p in wanted:
        sel = changes[changes["parameter"].astype(str) == p]
        for key, sub in (sel.groupby(keys, sort=False) if keys else [((), sel)]):
            key = key if isinstance(key, tuple) else (key,)
            label = " · ".join([p, *map(str, key)])
            unit = str(sub["unit"].iloc[0]) if "unit" in sub and len(sub) else ""
            out.append(f"<figure>{_plot(sub, p, unit)}<figcaption>{_esc(label, root)}</figcaption></figure>")
    return "\n".join(out)


def _thumbnails(pair_images: dict, root) -> str:
    if not pair_images:
        return "<p>No difference maps.</p>"
    out = []
    for name, image in pair_images.items():
        try:
            png = image if isinstance(image, (bytes, bytearray)) else Path(image).read_bytes()
        except OSError:  # a pair folder removed since: say so, the rest of the report stands
            out.append(f"<p>{_esc(name, root)}: no difference map.</p>")
            continue
        out.append(f"<figure>{_img(bytes(png), f'difference {name}', root)}<figcaption>{_esc(name, root)}"
                   "</figcaption></figure>")
    return "\n".join(out)


def _json(value, root) -> str:
    from ..io.jsonio import json_text

    try:
        text = json_text(value)
    except Exception:  # noqa: BLE001 (a non-JSON value: its repr is enough for a report)
        text = json.dumps(value, indent=2, default=str)
    return f"<pre>{_esc(text, root)}</pre>"


def write_report(path, *, settings: dict, versions: dict, measurements, changes, statistics, failures,
                 pair_images: dict, title: str = "napari-skinps study report", parameters=None,
                 overwrite: bool = True) -> Path:
    """Write the self-contained HTML report (module docstring).

    Parameters
    ----------
    path : path-like
        The ``report.html`` to write (atomically; replaced when ``overwrite``, the default).
    settings, versions : dict
        The study's settings and software versions (shown as JSON).
    measurements, changes, statistics, failures : pandas.DataFrame, CSV path, list of dicts or None
        The study's tables (measurements are summarised, the others shown).
    pair_images : dict
        ``{pair name: PNG bytes or a PNG file}``, e.g. each pair's ``difference.png``.
    title : str
    parameters : sequence of str, optional
        Parameters to plot (default :data:`PLOT_PARAMETERS` present in the changes).

    Returns
    -------
    Path
    """
    from ..io.native import atomic_write

    path = Path(path)
    root = path.parent.resolve()
    meas, chg, stats, fail = (_frame(x) for x in (measurements, changes, statistics, failures))
    n_acq = (meas.groupby([c for c in ("subject_id", "zone", "visit") if c in meas.columns]).ngroups
             if not meas.empty and "subject_id" in meas.columns else 0)
    n_pairs = (chg.groupby([c for c in ("subject_id", "zone", "visit") if c in chg.columns]).ngroups
               if not chg.empty and "subject_id" in chg.columns else 0)
    summary = (f"<ul><li>{n_acq} acquisition(s) measured ({len(meas)} measurement rows)</li>"
               f"<li>{n_pairs} follow-up pair(s) compared ({len(chg)} change rows)</li>"
               f"<li>{len(fail)} failure(s)</li></ul>")
    parts = [
        "<!DOCTYPE html>", "<html lang=\"en\">", "<head>", "<meta charset=\"utf-8\">",
        f"<title>{_esc(title, root)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
        f"<h1>{_esc(title, root)}</h1>",
        f"<p>Written {_esc(time.strftime('%Y-%m-%d %H:%M:%S %z'), root)}.</p>",
        "<h2>Summary</h2>", summary,
        "<h2>Statistics</h2>",
        "<p>Per group × visit × ROI × channel × parameter: change = follow-up − baseline; p_value is the paired "
        "t-test's, Wilcoxon's the signed-rank test's; effect_size_dz = mean / SD of the change; between groups, "
        "Welch's t and Mann–Whitney's U compare the changes with the reference group (statistics.csv has every "
        "column, docs/study-comparison.md defines them).</p>",
        _table(stats, _TABLE, root),
        "<h2>Baseline and follow-up per parameter</h2>", _plots(chg, parameters, root),
        "<h2>Difference maps (follow-up − baseline, µm)</h2>", _thumbnails(pair_images, root),
        "<h2>Failures</h2>", _table(fail, None, root),
        "<h2>Settings</h2>", _json(settings, root),
        "<h2>Software</h2>", _json(versions, root),
        "</body>", "</html>",
    ]
    with atomic_write(path, overwrite=overwrite) as tmp:
        Path(tmp).write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
