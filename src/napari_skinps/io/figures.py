"""PNG report figures of a reconstruction (albedo, normals, height, relief per channel, error vs ground truth).

Drawn directly with OpenCV, without matplotlib (whose import and per-call overhead took 4–12 s per 1000²
reconstruction; now ~0.15 s, ``benchmarks/bench_process.py``): each map is resampled to a panel
:data:`PANEL_PX` pixels on its longer side (area average down, nearest neighbour up), colour-mapped with
OpenCV's viridis / magma lookup tables or grey, and written as an 8-bit RGB PNG. Safe from the CLI, scripts
and worker threads (no GUI, no global state).

Layout of every figure: a header line (the figure's title) on a white background, then one panel per channel
side by side, each with its channel name above and, for colour-mapped maps, a colour bar below labelled
with its range and unit (ASCII: ``um`` for µm, ``deg`` for degrees). :func:`panel_box` gives where panel
``i`` lies. NaN (outside the mask) is pale blue.

Public objects
--------------
write_figures   write the report figures of a :class:`~napari_skinps.reconstruction.pipeline.Reconstruction` into a folder.
panel_box       rows and columns of panel ``i`` in a figure of maps of a given shape.
PANEL_PX        the longer side of each panel, pixels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._napari.layers import albedo_to_rgb
from ..validation.metrics import angular_error_deg, relief
from .imagefile import write_image

__all__ = ["PANEL_PX", "panel_box", "write_figures"]

#: Longer side of each panel in pixels (the map is resampled to it).
PANEL_PX = 320
_MARGIN, _HEADER, _TITLE, _BAR = 10, 30, 24, 40  # px: gap between panels, header line, panel title, colour bar
_NAN_RGB = (205, 220, 245)  # pale blue: apart from grey, viridis and magma
_ASCII = {"µ": "u", "σ": "sigma", "°": " deg", "−": "-", "²": "^2"}


def _panel_shape(shape) -> tuple[int, int]:
    """(rows, columns) of a panel showing a map of ``shape``."""
    h, w = shape[:2]
    s = PANEL_PX / max(h, w)
    return max(1, round(h * s)), max(1, round(w * s))


def panel_box(shape, index: int) -> tuple[slice, slice]:
    """Rows and columns of panel ``index`` (0 = leftmost) in a figure of maps of ``shape`` (H, W)."""
    ph, pw = _panel_shape(shape)
    x = _MARGIN + index * (pw + _MARGIN)
    return slice(_HEADER + _TITLE, _HEADER + _TITLE + ph), slice(x, x + pw)


def _resample(img: np.ndarray, shape) -> np.ndarray:
    import cv2

    img = np.ascontiguousarray(img, dtype=np.float32)
    ph, pw = _panel_shape(shape)
    down = ph <= img.shape[0]
    return cv2.resize(img, (pw, ph), interpolation=cv2.INTER_AREA if down else cv2.INTER_NEAREST)


def _text(s: str) -> str:
    for k, v in _ASCII.items():
        s = s.replace(k, v)
    return " ".join(s.encode("ascii", "replace").decode().split())


def _colour(values: np.ndarray, lo: float, hi: float, cmap: str) -> np.ndarray:
    """(H, W) values → (H, W, 3) uint8 RGB through ``cmap`` ("gray", "viridis", "magma"); NaN → pale blue."""
    import cv2

    span = hi - lo if hi > lo else 1.0
    finite = np.isfinite(values)
    u8 = (np.clip((np.where(finite, values, lo) - lo) / span, 0, 1) * 255 + 0.5).astype(np.uint8)
    if cmap == "gray":
        rgb = np.repeat(u8[..., None], 3, axis=2)
    else:
        code = {"viridis": cv2.COLORMAP_VIRIDIS, "magma": cv2.COLORMAP_MAGMA}[cmap]
        rgb = cv2.applyColorMap(u8, code)[..., ::-1]
    rgb = np.ascontiguousarray(rgb)
    rgb[~finite] = _NAN_RGB
    return rgb


def _range(maps, lo_pct: float | None = 0.5, hi_pct: float = 99.5) -> tuple[float, float]:
    finite = np.concatenate([m[np.isfinite(m)] for m in maps])
    if not finite.size:
        return 0.0, 1.0
    lo, hi = np.percentile(finite, [lo_pct or 0.0, hi_pct])
    return (0.0 if lo_pct is None else float(lo)), float(hi)


def _write(path: Path, header: str, shape, panels: list[tuple]) -> None:
    """Compose ``panels`` — (title, (h, w, 3) uint8 RGB, colour bar (cmap, lo, hi, unit) or None) — and write."""
    import cv2

    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    header = _text(header)
    ph, pw = _panel_shape(shape)
    hw = cv2.getTextSize(header, font, 0.5, 1)[0][0]
    width = max(_MARGIN + len(panels) * (pw + _MARGIN), hw + 2 * _MARGIN)
    bars = any(p[2] for p in panels)
    canvas = np.full((_HEADER + _TITLE + ph + (_BAR if bars else _MARGIN), width, 3), 255, np.uint8)
    cv2.putText(canvas, header, (_MARGIN, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (title, rgb, bar) in enumerate(panels):
        rows, cols = panel_box(shape, i)
        canvas[rows, cols] = rgb
        cv2.putText(canvas, _text(title), (cols.start, rows.start - 7), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
        if bar:
            cmap, lo, hi, unit = bar
            ramp = np.broadcast_to(np.linspace(lo, hi, pw, dtype=np.float32), (12, pw))
            canvas[rows.stop + 4:rows.stop + 16, cols] = _colour(ramp, lo, hi, cmap)
            right = _text(f"{hi:.3g} {unit}".strip())
            rw = cv2.getTextSize(right, font, scale, 1)[0][0]
            y = rows.stop + 32
            cv2.putText(canvas, _text(f"{lo:.3g}"), (cols.start, y), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.putText(canvas, right, (cols.stop - rw, y), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
    # zlib level 1 with the "up" filter: the fastest of OpenCV's PNG settings at about the default's size
    png = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    write_image(path, canvas, png)


def write_figures(rec, folder: str | Path) -> list[str]:
    """Write ``albedo.png``, ``normals.png``, ``height.png``, ``relief.png`` and (with ground truth) ``error.png``.

    Albedo: grey per channel from 0 to its 99.5th percentile, plus the RGB composite when red, green and blue
    were reconstructed. Normals: RGB = (n + 1) / 2. Height: viridis on one scale for all channels (0.5th to
    99.5th percentile). Relief: height minus its Gaussian-smoothed form (σ =
    :data:`~napari_skinps.reconstruction.pipeline.RELIEF_SIGMA_MM`, computed on the panel), grey, in µm with a
    pixel size. Error: angular error vs the ground truth's normals, magma from 0 to max(1°, 99th percentile).

    Parameters
    ----------
    rec : Reconstruction
    folder : path-like
        Existing folder.

    Returns
    -------
    list of str
        File names written, relative to ``folder``.
    """
    from concurrent.futures import ThreadPoolExecutor

    # one thread composes and encodes each PNG (OpenCV releases the GIL) while the next figure's panels are drawn
    with ThreadPoolExecutor(max_workers=1) as pool:
        jobs = []
        written = _draw(rec, Path(folder), lambda *fig: jobs.append(pool.submit(_write, *fig)))
    for job in jobs:
        job.result()  # an encoding or writing error is raised here
    return written


def _draw(rec, folder: Path, write) -> list[str]:
    """The panels of :func:`write_figures`; ``write(path, header, shape, panels)`` writes one figure."""
    import cv2

    from ..reconstruction.pipeline import RELIEF_SIGMA_MM as sigma_mm  # the form removal of the reported relief

    chans = list(rec.results)
    shape = rec.acquisition.shape
    ps = rec.pixel_size_mm
    unit = "mm" if ps else "px"
    ph, pw = _panel_shape(shape)
    masks = {c: cv2.resize(rec[c].mask.astype(np.uint8), (pw, ph), interpolation=cv2.INTER_NEAREST) > 0
             for c in chans}
    written = []

    albedos = {c: np.where(masks[c], _resample(rec[c].albedo, shape), np.nan) for c in chans}
    panels = []
    for c in chans:
        lo, hi = _range([albedos[c]], lo_pct=None)
        panels.append((c, _colour(albedos[c], lo, hi, "gray"), ("gray", lo, hi, "")))
    if all(c in chans for c in ("red", "green", "blue")):
        rgb = albedo_to_rgb({c: albedos[c] for c in ("red", "green", "blue")},
                            np.any([masks[c] for c in ("red", "green", "blue")], axis=0))
        panels.append(("RGB", (rgb * 255 + 0.5).astype(np.uint8), None))
    write(folder / "albedo.png", "Albedo", shape, panels)
    written.append("albedo.png")

    panels = [(c, (np.clip((_resample(rec[c].normals, shape) + 1) / 2, 0, 1) * 255 + 0.5).astype(np.uint8), None)
              for c in chans]
    write(folder / "normals.png", "Normals (x right, y up, z to camera) as RGB = (n + 1) / 2", shape, panels)
    written.append("normals.png")

    heights = {c: _resample(rec[c].height, shape) for c in chans}
    lo, hi = _range(heights.values())
    write(folder / "height.png", f"Height ({unit})", shape,
           [(c, _colour(heights[c], lo, hi, "viridis"), ("viridis", lo, hi, unit)) for c in chans])
    written.append("height.png")

    # The form (forehead curvature) dominates the height's range; the relief figure shows the wrinkles. A display
    # aid only (ISO 16610 filtering for measurements belongs to the roughness module); σ scaled to the panel.
    sigma_px = (sigma_mm / ps if ps else 30.0) * pw / shape[1]
    reliefs = {c: relief(heights[c], sigma_px=sigma_px) * (1e3 if ps else 1.0) for c in chans}
    lo, hi = _range(reliefs.values())
    runit = "µm" if ps else "px"
    title = (f"Relief: height - Gaussian-smoothed form (σ = {sigma_mm:g} mm), µm" if ps
             else "Relief: height - Gaussian-smoothed form (σ = 30 px), px")
    write(folder / "relief.png", title, shape,
           [(c, _colour(reliefs[c], lo, hi, "gray"), ("gray", lo, hi, runit)) for c in chans])
    written.append("relief.png")

    gt = rec.acquisition.ground_truth
    if gt is not None and gt.normals is not None:
        panels = []
        for c in chans:
            err = angular_error_deg(rec[c].normals, gt.normals, rec[c].mask)
            hi = max(1.0, float(np.nanpercentile(err, 99)))
            panels.append((f"{c}: mean {np.nanmean(err):.2f}°", _colour(_resample(err, shape), 0.0, hi, "magma"),
                           ("magma", 0.0, hi, "°")))
        write(folder / "error.png", "Angular error vs ground truth (degrees)", shape, panels)
        written.append("error.png")
    return written
