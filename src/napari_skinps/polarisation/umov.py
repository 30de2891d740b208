"""The Umov effect: degree of polarisation per channel, light (phase angle) and region; P against albedo.

Umov's law (thesis §5.3, eq. 5.2): the degree of polarisation of light reflected by a surface is inversely
related to its albedo, ``P ∝ 1/albedo``: a darker surface has less multiply scattered, depolarised light. For
skin, P rises from red to blue (skin reflects less toward the blue) and is higher for darker skin
(thesis Tables 5.1–5.2).

What is computed
----------------
* :func:`dop_table`: mean and SD of P over each region of interest, per light and channel — the layout of
  thesis Tables 5.1–5.2 (rows: phase angle × region; columns: channels). The phase angle of a light is the angle
  between the light and the viewing direction, ``arccos(l·v)`` (the thesis's LED slants 31°, 37°, 42°, 55°).
* :func:`umov_fit`: per channel, the least-squares fit ``P ≈ a / albedo + b`` over the valid pixels of all lights
  (linear in ``x = 1/albedo``; :func:`numpy.linalg.lstsq`), with its coefficient of determination R². The albedo
  is the Lambertian PS albedo of the diffuse images (image units: ``a`` carries that unit; ``b`` is
  dimensionless). ``a > 0`` is the Umov effect.

Public objects
--------------
dop_table, DopRow              per (light, region, channel) mean/SD/count of P
write_dop_table                CSV + Markdown (Tables 5.1–5.2 layout), atomic
umov_fit, UmovFit              inverse fit of P against albedo per channel
"""

from __future__ import annotations

import csv
import io as _io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..reconstruction.photometric_stereo import photometric_stereo
from .separation import PolarisationError, PolarisationSeparation
from ..reflectance import VIEW_DIR

__all__ = ["DopRow", "UmovFit", "dop_table", "umov_fit", "write_dop_table"]


@dataclass(frozen=True)
class DopRow:
    """One cell group of Tables 5.1–5.2: P over one region under one light in one channel.

    Parameters
    ----------
    light : int
        Light index (0-based, order of :attr:`PolarisationSeparation.light_dirs`).
    phase_angle_deg : float
        Angle between the light and the viewing direction (degrees).
    region : str
    channel : str
    mean, sd : float
        Mean and standard deviation (ddof = 1) of P over the region's valid pixels (NaN if fewer than 2).
    n_pixels : int
        Valid pixels used.
    """

    light: int
    phase_angle_deg: float
    region: str
    channel: str
    mean: float
    sd: float
    n_pixels: int


def _regions(rois, shape) -> dict[str, np.ndarray]:
    if rois is None:
        return {"all": np.ones(shape, bool)}
    out = {}
    for name, m in dict(rois).items():
        m = np.asarray(m)
        if m.shape != shape:
            raise PolarisationError(f"ROI {name!r} must be a {shape} mask like the images, got shape {m.shape}")
        m = m.astype(bool)
        if not m.any():
            raise PolarisationError(f"ROI {name!r} selects no pixel")
        out[str(name)] = m
    if not out:
        raise PolarisationError("rois is empty; pass None for the whole image")
    return out


def dop_table(sep: PolarisationSeparation, *, rois: dict | None = None) -> list[DopRow]:
    """Mean and SD of the degree of polarisation per light, region and channel (thesis Tables 5.1–5.2).

    Parameters
    ----------
    sep : PolarisationSeparation
        From :func:`napari_skinps.polarisation.separation.separate_acquisition`.
    rois : dict of str → (H, W) bool array_like, optional
        Named regions (e.g. ``{"forehead": m1, "cheek": m2}``); default the whole image (``"all"``).

    Returns
    -------
    list of DopRow
        Ordered by light, region, channel.
    """
    K, H, W, C = sep.dop.shape
    regions = _regions(rois, (H, W))
    v = np.asarray(VIEW_DIR, np.float64)
    phase = np.degrees(np.arccos(np.clip(sep.light_dirs @ v, -1, 1)))
    rows = []
    for k in range(K):
        for name, m in regions.items():
            for c, ch in enumerate(sep.channels):
                vals = sep.dop[k, ..., c][m & sep.valid[k, ..., c]]
                n = int(vals.size)
                rows.append(DopRow(k, round(float(phase[k]), 3), name, ch,
                                   float(vals.mean()) if n else float("nan"),
                                   float(vals.std(ddof=1)) if n > 1 else float("nan"), n))
    return rows


def _csv_text(rows: list[DopRow]) -> str:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["light", "phase_angle_deg", "region", "channel", "mean_dop", "sd_dop", "n_pixels"])
    for r in rows:
        w.writerow([r.light, f"{r.phase_angle_deg:.3f}", r.region, r.channel, f"{r.mean:.4f}", f"{r.sd:.4f}",
                    r.n_pixels])
    return buf.getvalue()


def _markdown_text(rows: list[DopRow], title: str) -> str:
    channels = list(dict.fromkeys(r.channel for r in rows))
    keys = list(dict.fromkeys((r.light, r.phase_angle_deg, r.region) for r in rows))
    cell = {(r.light, r.region, r.channel): r for r in rows}
    lines = [f"# {title}", "", "Degree of polarisation P = (I_par − I_per)/(I_par + I_per), mean ± SD over the "
             "region's valid pixels (thesis Tables 5.1–5.2 layout).", "",
             "| Light | Phase angle (°) | Region | " + " | ".join(f"{c} light" for c in channels) + " |",
             "|---|---|---|" + "---|" * len(channels)]
    for light, phase, region in keys:
        vals = [cell[(light, region, c)] for c in channels]
        lines.append(f"| {light} | {phase:.1f} | {region} | " +
                     " | ".join(f"{v.mean:.4f} ± {v.sd:.4f}" for v in vals) + " |")
    return "\n".join(lines) + "\n"


def write_dop_table(rows: list[DopRow], out_dir, *, stem: str = "umov_table", title: str = "Umov table",
                    overwrite: bool = False) -> tuple[Path, Path]:
    """Write ``<stem>.csv`` and ``<stem>.md`` into ``out_dir`` atomically (never half-written).

    Returns
    -------
    (Path, Path)
        The CSV and Markdown paths.
    """
    out_dir = Path(out_dir)
    if not rows:
        raise PolarisationError("no rows to write")
    paths = out_dir / f"{stem}.csv", out_dir / f"{stem}.md"
    from ..io.native import atomic_write  # here, not at the top: the CLI parser imports this module (tifffile)

    for path, text in zip(paths, (_csv_text(rows), _markdown_text(rows, title))):
        with atomic_write(path, overwrite=overwrite) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return paths


@dataclass(frozen=True)
class UmovFit:
    """Least-squares fit ``P ≈ a / albedo + b`` of one channel.

    Parameters
    ----------
    channel : str
    a : float
        Coefficient of 1/albedo (albedo units; > 0 is the Umov effect).
    b : float
        Offset (dimensionless).
    r2 : float
        Coefficient of determination of the fit.
    n_pixels : int
        Observations used (valid pixels × lights).
    mean_dop, mean_albedo : float
        Channel means over the same observations.
    """

    channel: str
    a: float
    b: float
    r2: float
    n_pixels: int
    mean_dop: float
    mean_albedo: float


def umov_fit(sep: PolarisationSeparation, *, mask=None, albedo: dict | None = None) -> dict[str, UmovFit]:
    """Fit ``P ≈ a/albedo + b`` per channel over all lights and valid pixels.

    Parameters
    ----------
    sep : PolarisationSeparation
    mask : (H, W) bool array_like, optional
        Pixels to use (default all).
    albedo : dict of channel → (H, W) array_like, optional
        Albedo maps; default the Lambertian PS albedo of the diffuse images (``dark_fraction`` 0.05).

    Returns
    -------
    dict of str → UmovFit
    """
    K, H, W, C = sep.dop.shape
    region = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    if region.shape != (H, W):
        raise PolarisationError(f"mask must be ({H}, {W}), got {region.shape}")
    out = {}
    for c, ch in enumerate(sep.channels):
        if albedo is not None and ch in albedo:
            rho = np.asarray(albedo[ch], np.float64)
            ok_rho = np.isfinite(rho) & (rho > 0)
        else:
            nm = photometric_stereo(sep.diffuse[..., c], sep.light_dirs, dark_fraction=0.05)
            rho, ok_rho = nm.albedo.astype(np.float64), nm.mask & (nm.albedo > 0)
        sel = sep.valid[..., c] & (region & ok_rho)[None]
        P = sep.dop[..., c][sel].astype(np.float64)
        x = 1.0 / np.broadcast_to(rho, (K, H, W))[sel]
        if P.size < 3 or np.ptp(x) == 0:
            raise PolarisationError(f"channel {ch}: need >= 3 valid pixels with different albedo to fit "
                                    "P = a/albedo + b")
        A = np.stack([x, np.ones_like(x)], axis=1)
        (a, b), *_ = np.linalg.lstsq(A, P, rcond=None)
        resid = P - A @ np.array([a, b])
        r2 = 1.0 - float(resid @ resid) / max(float(((P - P.mean()) ** 2).sum()), 1e-300)
        out[ch] = UmovFit(ch, float(a), float(b), r2, int(P.size), float(P.mean()), float((1 / x).mean()))
    return out
