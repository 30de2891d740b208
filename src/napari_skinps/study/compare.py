"""Before/after comparison of one zone: a follow-up registered to its baseline and measured identically in both.

:func:`compare_pair` (what ``skinps study compare`` and the study run call for every follow-up):

1. **Heights.** Each side is an acquisition's study folder (``<visit>/`` with ``correction/`` and
   ``reconstruction/``), a correction output folder, a reconstruction output folder, or a height file. Read is the
   correction's ``height_corrected.tif`` when present (channel ``"corrected"``), else the reconstruction's
   recommended channel (:func:`napari_skinps.interreflection.recommend.recommended_channel`); ``channel=`` picks a
   reconstruction channel (or ``"corrected"``) explicitly, the same on both sides.
2. **Registration** with the validation stage's :func:`napari_skinps.validation.registration.register`: the
   baseline is the reference, the follow-up the moving map; coarse NCC over the rotations within
   ±``max_rotation_deg`` (:class:`~napari_skinps.study.settings.ComparisonSettings`, 10°: a re-imaged zone is
   never turned further, and skin texture resembles itself at a half turn) (or the marker pairs of a
   ``markers.csv`` in the follow-up's folder, or ``markers=``: ``ref`` = baseline, ``our`` = follow-up, napari mm),
   then point-to-plane ICP, rigid by default (rotation, shift, tilt and piston; the same device's pixel size), on
   the texture both visits share (``icp_highpass_mm``, 0.5 mm: the relief's form changes between visits and would
   pull the fit laterally), tilt and piston then fitted on the full heights.
   A registration that does not converge, whose residual exceeds ``max_rms_ratio`` of the baseline's relief, or
   whose rotation reaches 90 % of the bound raises :class:`~napari_skinps.study.errors.StudyError` naming both
   sides and the reason.
3. **Overlap.** The follow-up is resampled onto the baseline's grid (:meth:`Registration.resample`: cubic spline,
   its vertical gap returned along the baseline's z, so tilt and piston are gone); the overlap is where both are
   valid. ``difference_um`` = follow-up − baseline there (µm, float32), NaN elsewhere.
4. **Measurement.** Both maps, cut to exactly the overlap, go through
   :func:`napari_skinps.roughness.workflow.run_measurement` with the same settings and ROIs. Wrinkles
   (``wrinkles="baseline"``, default) are segmented once, on the baseline, and the same labels measure the
   follow-up: the same wrinkles in the same place, so their volume and depth change is the relief's and not a
   segmentation threshold crossing (``"each"`` segments each side on its own, as separate visits would).
5. **Rows.** Per ROI and parameter: ``baseline``, ``value`` (follow-up), ``change = value − baseline`` and
   ``change_percent = 100 · change / |baseline|`` (NaN for a zero or missing baseline), with the unit: the
   display units of measurements.csv (heights µm, volumes per area µm³/mm², ...), not the library's mm.

:func:`write_pair` writes the pair's folder (new or empty, atomic and exclusive, :mod:`napari_skinps.io.output`):

``difference.tif``     follow-up − baseline, float32 µm (unit ``"um"`` and the pixel size in the file, like the
                       height TIFFs: :func:`~napari_skinps.io.native.write_height_tiff`), NaN outside the overlap
``registration.json``  rotation_deg, shift_mm, tilt_deg, rms_um, overlap_fraction, converged, the matrix, ...
``changes.csv``        roi, channel, parameter, unit, baseline, value, change, change_percent
``difference.png``     thumbnail (OpenCV viridis, symmetric range, colour bar in µm; :mod:`napari_skinps.io.figures`)

Public objects
--------------
PairComparison   baseline and follow-up names, registration, difference map, pixel size, change rows
compare_pair     two acquisitions (folders) -> :class:`PairComparison`
write_pair       the pair's output folder
difference_png   the difference map's thumbnail (also what the report embeds)
read_difference  the difference map of a written pair, in µm (``difference.tif``)
read_pair_rows   the change rows of a written pair (``changes.csv``)
DIFFERENCE_NAME  ``"difference.tif"``
CHANGE_COLUMNS   columns of the rows and of ``changes.csv``
WRINKLE_MODES    ``"baseline"``, ``"each"``
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import StudyError

__all__ = ["CHANGE_COLUMNS", "DIFFERENCE_NAME", "WRINKLE_MODES", "PairComparison", "compare_pair", "difference_png",
           "read_difference", "read_pair_rows", "write_pair"]

CHANGE_COLUMNS = ("roi", "channel", "parameter", "unit", "baseline", "value", "change", "change_percent")
WRINKLE_MODES = ("baseline", "each")
#: the measured region's bookkeeping, identical on both sides by construction (not a change)
_SKIP = ("area", "n_valid", "valid_fraction")
_CORRECTED = "corrected"
_PAIR_FILES = ("registration.json", "changes.csv")
#: the pair's difference map, written by :func:`write_pair` and read by :func:`read_difference` (µm)
DIFFERENCE_NAME = "difference.tif"


@dataclass(frozen=True, eq=False)
class PairComparison:
    """One follow-up compared with its baseline (module docstring).

    Parameters
    ----------
    baseline, followup : str
        Names of the two sides (``subject/zone/visit`` for study folders, else the folder or file name; never an
        absolute path).
    registration : dict
        ``rotation_deg``, ``shift_mm`` (dx, dy), ``tilt_deg``, ``rms_um``, ``overlap_fraction`` (of the baseline's
        valid pixels), ``converged``, ``coarse``, ``markers`` (used), ``matrix`` (baseline → follow-up frame, mm).
    difference_um : (H, W) float32 ndarray
        Follow-up − baseline in the baseline's frame, µm, NaN outside the overlap.
    pixel_size_mm : float
        The baseline's pixel size.
    rows : tuple of dict
        One per ROI × parameter, keys :data:`CHANGE_COLUMNS`.
    channel : str
        The height compared (``"corrected"`` or a channel name).
    settings : dict
        The measurement settings (:meth:`MeasurementSettings.to_dict`) and the wrinkle mode.
    """

    baseline: str
    followup: str
    registration: dict
    difference_um: np.ndarray
    pixel_size_mm: float
    rows: tuple
    channel: str = ""
    settings: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------- reading
def _name(path: Path) -> str:
    """``subject/zone/visit`` for a study acquisition folder (``…/acquisitions/S/Z/V``), else the last part."""
    if path.parent.parent.parent.name == "acquisitions":
        return "/".join(path.parts[-3:])
    return path.name


def _load(path, channel: str | None):
    """``(HeightSource in mm with its valid mask, channel label)`` of one side (module docstring, step 1)."""
    from ..roughness.workflow import load_height_source

    path = Path(path)
    if not path.exists():
        from ..errors import InputNotFoundError

        raise InputNotFoundError(f"{path}: no such acquisition folder or height file")
    if path.is_file() and path.name.lower().endswith(".skinps.tif"):  # raw images have no height to compare
        raise StudyError(f"{path.name}: a raw acquisition; compare its study folder (STUDY/acquisitions/<subject>/"
                         "<zone>/<visit> of `skinps study run`) or its `skinps reconstruct` / `skinps correct` output")
    if path.is_dir() and (path / "reconstruction").is_dir():          # a study acquisition folder
        corrected = path / "correction" / "height_corrected.tif"
        if channel in (None, _CORRECTED) and corrected.is_file():
            path = path / "correction"
        elif channel == _CORRECTED:
            raise StudyError(f"{path}: no correction output (correction/height_corrected.tif) to compare")
        else:
            path = path / "reconstruction"
    if path.is_dir() and (path / "height_corrected.tif").is_file():   # a correction output
        if channel not in (None, _CORRECTED):
            raise StudyError(f"{path}: a correction output has no channel {channel!r}")
        src, label = load_height_source(path / "height_corrected.tif"), _CORRECTED
    elif path.is_dir():
        if channel == _CORRECTED:
            raise StudyError(f"{path}: a reconstruction folder has no corrected height")
        src = load_height_source(path, channel)
        label = src.description.rsplit("[", 1)[-1].rstrip("]")
    else:
        src, label = load_height_source(path), channel or "height"
    if src.pixel_size_mm is None or src.unit != "mm":
        raise StudyError(f"{path}: the height has no pixel size (mm); a study compares heights in mm")
    z = np.asarray(src.height, dtype=np.float32)
    valid = np.isfinite(z) if src.mask is None else np.isfinite(z) & np.asarray(src.mask, dtype=bool)
    return replace(src, height=np.where(valid, z, np.float32(np.nan)), mask=valid), label


def _markers(markers, followup: Path):
    """Marker pairs (baseline, follow-up) in napari mm, or None: ``markers`` (a CSV or a pair), else the
    follow-up folder's ``markers.csv``."""
    from ..validation.reference_io import read_markers

    if markers is None:
        found = followup / "markers.csv" if followup.is_dir() else None
        return read_markers(found) if found is not None and found.is_file() else None
    if isinstance(markers, (str, Path)):
        return read_markers(markers)
    return markers


# --------------------------------------------------------------------------------------------- compare
def _percent(change: float, base: float) -> float:
    return 100.0 * change / abs(base) if math.isfinite(base) and base != 0 and math.isfinite(change) else math.nan


def _rows(rep_b, rep_f, channel: str) -> tuple:
    """The change rows in the units measurements.csv shows (heights µm, ...: ``roughness.result.display``), so a
    pair's baseline is comparable with the acquisition's measured value (one scale factor: % unchanged)."""
    from ..roughness.result import display

    rows = []
    for rb, rf in zip(rep_b.rois, rep_f.rois):
        for p, vb in rb.values.items():
            if p in _SKIP or p not in rf.values:
                continue
            unit = rb.units.get(p, "")
            (vb, shown), (vf, _) = display(p, float(vb), unit), display(p, float(rf.values[p]), unit)
            ch = vf - vb
            rows.append({"roi": rb.name, "channel": channel, "parameter": p, "unit": shown,
                         "baseline": vb, "value": vf, "change": ch, "change_percent": _percent(ch, vb)})
    return tuple(rows)


def compare_pair(baseline, followup, *, measurement=None, channel: str | None = None, progress=None,
                 rois=None, markers=None, wrinkles: str = "baseline", with_scale: bool = False,
                 comparison=None, registration_options: dict | None = None) -> PairComparison:
    """Register ``followup`` to ``baseline``, measure both on their overlap and tabulate the changes.

    Parameters
    ----------
    baseline, followup : path-like
        An acquisition's study folder, a correction or reconstruction output folder, or a height file.
    measurement : MeasurementSettings, optional
        The settings both sides are measured with (default ``MeasurementSettings()``).
    channel : str, optional
        ``"corrected"`` or a reconstruction channel; default the correction's height, else the recommended channel.
    progress : callable(message, fraction), optional
    rois : sequence of ROI or ROI specs, optional
        Evaluation areas in the baseline's frame (default the whole overlap).
    markers : path or (baseline (N, 2), follow-up (N, 2)), optional
        Marker pairs in napari mm; default the follow-up folder's ``markers.csv`` when present.
    wrinkles : {"baseline", "each"}
        The baseline's wrinkle labels measure both sides (default), or each side is segmented on its own.
    with_scale : bool
        Also fit a lateral scale (different devices or pixel sizes).
    comparison : ComparisonSettings, optional
        The registration's bounds (default ``ComparisonSettings()``: rotations within ±10°; a fit reaching 90 % of
        the bound, or whose residual exceeds half the baseline's relief, is refused).
    registration_options : dict, optional
        Further keyword arguments of :func:`~napari_skinps.validation.registration.register`.

    Returns
    -------
    PairComparison

    Raises
    ------
    StudyError
        The registration did not converge, is poor or reaches the rotation bound, no overlap, a height without a
        pixel size, a bad option. The message names both acquisitions.
    """
    from ..roughness.settings import MeasurementSettings
    from ..roughness.workflow import HeightSource, run_measurement
    from ..validation.registration import register
    from .settings import ComparisonSettings

    if wrinkles not in WRINKLE_MODES:
        raise StudyError(f"wrinkles must be one of {', '.join(WRINKLE_MODES)}, got {wrinkles!r}")
    settings = MeasurementSettings() if measurement is None else measurement
    report = progress or (lambda msg, frac: None)
    b_path, f_path = Path(baseline), Path(followup)
    b_name, f_name = _name(b_path), _name(f_path)
    report(f"{f_name}: reading", 0.0)
    b, b_ch = _load(b_path, channel)
    f, f_ch = _load(f_path, channel)
    if b_ch != f_ch:
        raise StudyError(f"{b_name} is compared on its {b_ch!r} height but {f_name} on {f_ch!r}; pass channel= "
                         "so that both sides use the same one")
    mk = _markers(markers, f_path)
    bounds = ComparisonSettings() if comparison is None else comparison
    report(f"{f_name}: registration onto {b_name}", 0.1)
    options = {"max_rotation_deg": bounds.max_rotation_deg, "max_rms_ratio": bounds.max_rms_ratio,
               "icp_highpass_mm": bounds.icp_highpass_mm, **(registration_options or {})}
    reg = register(f.height, b.height, pixel_size_mm=f.pixel_size_mm, reference_pixel_size_mm=b.pixel_size_mm,
                   markers=mk, with_scale=with_scale, **options)
    if not reg.converged:
        raise StudyError(f"{f_name}: registration onto the baseline {b_name} failed: {reg.message}")
    bound = options["max_rotation_deg"]
    if bound is not None and mk is None and abs(reg.rotation_deg) >= 0.9 * bound:
        raise StudyError(f"{f_name}: registration onto the baseline {b_name} refused: its rotation "
                         f"{reg.rotation_deg:.1f}° reaches the bound of the search (max_rotation_deg {bound:g}°), "
                         "so the true match may lie outside it; check the pair, or raise max_rotation_deg")
    moved = reg.resample(f.height, b.height, pixel_size_mm=f.pixel_size_mm, reference_pixel_size_mm=b.pixel_size_mm)
    overlap = np.isfinite(moved) & b.mask
    n_base = int(b.mask.sum())
    if overlap.sum() < 16:
        raise StudyError(f"{f_name}: no overlap with the baseline {b_name} after registration")
    nan = np.float32(np.nan)
    ps = float(b.pixel_size_mm)
    report(f"{f_name}: measuring the overlap", 0.5)
    src_b = HeightSource(np.where(overlap, b.height, nan), ps, "mm", overlap, b.metadata, b_name)
    src_f = HeightSource(np.where(overlap, moved, nan), ps, "mm", overlap, f.metadata, f_name)
    run_b = run_measurement(src_b, settings, rois=rois)
    labels = run_b.report.labels if wrinkles == "baseline" else None
    run_f = run_measurement(src_f, settings, rois=rois, labels=labels)
    diff = np.where(overlap, (src_f.height - src_b.height) * np.float32(1000.0), nan).astype(np.float32)
    dx, dy = reg.shift_mm
    registration = {"rotation_deg": reg.rotation_deg, "shift_mm": [dx, dy], "tilt_deg": reg.tilt_deg,
                    "rms_um": reg.rms_mm * 1000.0, "overlap_fraction": float(overlap.sum()) / max(n_base, 1),
                    "scale": reg.scale, "converged": reg.converged, "iterations": reg.iterations,
                    "coarse": reg.coarse, "coarse_score": reg.coarse_score, "markers": mk is not None,
                    "matrix": reg.matrix.tolist(),
                    "frame": "baseline points (x = col*px, y = -row*px, z; mm) -> follow-up frame"}
    report(f"{f_name}: done", 1.0)
    return PairComparison(baseline=b_name, followup=f_name, registration=registration, difference_um=diff,
                          pixel_size_mm=ps, rows=_rows(run_b.report, run_f.report, b_ch), channel=b_ch,
                          settings={"measurement": settings.to_dict(), "wrinkles": wrinkles,
                                    "with_scale": bool(with_scale), "max_rotation_deg": bound,
                                    "max_rms_ratio": options["max_rms_ratio"],
                                    "icp_highpass_mm": options["icp_highpass_mm"]})


# --------------------------------------------------------------------------------------------- writing
def _csv_text(rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CHANGE_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k in CHANGE_COLUMNS})
    return buf.getvalue()


def difference_png(difference_um: np.ndarray, path, *, title: str = "follow-up - baseline") -> Path:
    """The difference map as a PNG in the style of :mod:`napari_skinps.io.figures` (viridis, a range symmetric
    about 0 at the 99th percentile of ``|difference|``, colour bar in µm, NaN pale blue)."""
    from ..io.figures import _colour, _resample, _write  # the project figures' colour maps and layout

    d = np.asarray(difference_um, dtype=np.float32)
    finite = d[np.isfinite(d)]
    hi = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    hi = hi if hi > 0 else 1.0
    rgb = _colour(_resample(d, d.shape), -hi, hi, "viridis")
    _write(Path(path), title, d.shape, [("difference", rgb, ("viridis", -hi, hi, "um"))])
    return Path(path)


def _not_a_pair(folder: Path) -> str | None:
    return None if all((folder / n).is_file() for n in _PAIR_FILES) else "no registration.json and changes.csv"


def write_pair(pair: PairComparison, out_dir, *, overwrite: bool = False) -> Path:
    """Write the pair's folder (module docstring): new or empty; with ``overwrite`` only a previous pair folder is
    replaced. Atomic and exclusive (:func:`napari_skinps.io.output.output_folder`). Returns the folder."""
    from ..io.jsonio import json_text
    from ..io.native import write_height_tiff  # unit "um": read back in µm by read_difference
    from ..io.output import output_folder

    with output_folder(out_dir, overwrite=overwrite, not_ours=_not_a_pair, what="study pair") as tmp:
        write_height_tiff(tmp / DIFFERENCE_NAME, pair.difference_um, pixel_size_mm=pair.pixel_size_mm, unit="um",
                          extra={"what": "follow-up - baseline", "baseline": pair.baseline,
                                 "followup": pair.followup, "channel": pair.channel})
        record = {"schema": "napari-skinps/study-pair/1", "baseline": pair.baseline, "followup": pair.followup,
                  "channel": pair.channel, "pixel_size_mm": pair.pixel_size_mm,
                  "registration": pair.registration, "settings": pair.settings}
        (tmp / "registration.json").write_text(json_text(record), encoding="utf-8")
        (tmp / "changes.csv").write_text(_csv_text(pair.rows), encoding="utf-8")
        difference_png(pair.difference_um, tmp / "difference.png",
                       title=f"{pair.followup} - {pair.baseline} [{pair.channel}]")
    return Path(out_dir).resolve()


def read_difference(folder) -> tuple[np.ndarray, float | None]:
    """``(difference (H, W) float32 µm, pixel size mm)`` of a written pair (its ``difference.tif``).

    The file says its unit (``"um"``, :func:`write_pair`); :func:`~napari_skinps.io.native.read_height_tiff`
    returns heights in mm, so the map is turned back into the µm it was written in."""
    from ..io.native import read_height_tiff

    path = Path(folder) / DIFFERENCE_NAME
    diff, px, unit = read_height_tiff(path)
    if unit != "mm":
        raise StudyError(f"{path}: the difference map's unit {unit!r} is not a length")
    return (diff * np.float32(1000.0)).astype(np.float32, copy=False), px


def read_pair_rows(folder) -> tuple:
    """The rows of a written pair's ``changes.csv`` (numbers as floats)."""
    path = Path(folder) / "changes.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    num = ("baseline", "value", "change", "change_percent")
    return tuple({k: (float(v) if k in num else v) for k, v in r.items()} for r in rows)
