"""PNG report figures of a reconstruction (albedo, normals, height per channel, error vs ground truth).

Uses matplotlib's object-oriented API with the Agg canvas only (no pyplot, no global backend change), so it
is safe to call from the CLI, scripts and worker threads.

Public objects
--------------
write_figures   write the report figures of a :class:`~napari_skinps.reconstruction.pipeline.Reconstruction` into a folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._napari.layers import albedo_to_rgb
from ..validation.metrics import angular_error_deg, relief

__all__ = ["write_figures"]


def _figure(ncols: int, title: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3.6 * ncols, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(title)
    return fig, fig.subplots(1, ncols, squeeze=False)[0]


def _extent(shape, pixel_size_mm):
    h, w = shape
    s = pixel_size_mm or 1.0
    return (0, w * s, h * s, 0)


def write_figures(rec, folder: str | Path) -> list[str]:
    """Write ``albedo.png``, ``normals.png``, ``height.png``, ``relief.png`` and (with ground truth) ``error.png``.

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
    folder = Path(folder)
    chans = list(rec.results)
    ps = rec.pixel_size_mm
    unit = "mm" if ps else "px"
    ext = _extent(rec.acquisition.shape, ps)
    written = []

    rgb = None
    if all(c in chans for c in ("red", "green", "blue")):
        rgb = albedo_to_rgb({c: rec[c].albedo for c in ("red", "green", "blue")},
                            np.any([rec[c].mask for c in ("red", "green", "blue")], axis=0))
    fig, axes = _figure(len(chans) + (rgb is not None), "Albedo")
    for ax, ch in zip(axes, chans):
        im = ax.imshow(rec[ch].albedo, cmap="gray", extent=ext)
        ax.set_title(ch)
        fig.colorbar(im, ax=ax, shrink=0.8)
    if len(axes) > len(chans):
        axes[-1].imshow(rgb, extent=ext)
        axes[-1].set_title("RGB")
    for ax in axes:
        ax.set_xlabel(f"x ({unit})")
    fig.savefig(folder / "albedo.png")
    written.append("albedo.png")

    fig, axes = _figure(len(chans), "Normals (x right, y up, z to camera) as RGB = (n + 1) / 2")
    for ax, ch in zip(axes, chans):
        ax.imshow(np.clip((rec[ch].normals + 1) / 2, 0, 1), extent=ext)
        ax.set_title(ch)
        ax.set_xlabel(f"x ({unit})")
    fig.savefig(folder / "normals.png")
    written.append("normals.png")

    fig, axes = _figure(len(chans), f"Height ({unit})")
    finite = np.concatenate([rec[c].height[np.isfinite(rec[c].height)] for c in chans])
    lo, hi = np.percentile(finite, [0.5, 99.5]) if finite.size else (0, 1)
    for ax, ch in zip(axes, chans):
        im = ax.imshow(rec[ch].height, cmap="viridis", vmin=lo, vmax=hi, extent=ext)
        ax.set_title(ch)
        ax.set_xlabel(f"x ({unit})")
        fig.colorbar(im, ax=ax, shrink=0.8, label=unit)
    fig.savefig(folder / "height.png")
    written.append("height.png")

    # The form (forehead curvature) dominates the height's range; the relief figure shows the wrinkles. This is a
    # display aid only: ISO 16610 filtering for measurements belongs to the roughness module.
    from ..reconstruction.pipeline import RELIEF_SIGMA_MM as sigma_mm  # the same form removal as the reported relief errors

    fig, axes = _figure(len(chans), f"Relief: height − Gaussian-smoothed form (σ = {sigma_mm:g} mm), µm"
                        if ps else "Relief: height − Gaussian-smoothed form (σ = 30 px), px")
    reliefs = [relief(rec[ch].height, sigma_px=sigma_mm / ps if ps else 30.0) * (1e3 if ps else 1) for ch in chans]
    finite = np.concatenate([r[np.isfinite(r)] for r in reliefs])
    lo, hi = np.percentile(finite, [0.5, 99.5]) if finite.size else (0, 1)
    for ax, ch, rel in zip(axes, chans, reliefs):
        im = ax.imshow(rel, cmap="gray", vmin=lo, vmax=hi, extent=ext)
        ax.set_title(ch)
        ax.set_xlabel(f"x ({unit})")
        fig.colorbar(im, ax=ax, shrink=0.8, label="µm" if ps else "px")
    fig.savefig(folder / "relief.png")
    written.append("relief.png")

    gt = rec.acquisition.ground_truth
    if gt is not None and gt.normals is not None:
        fig, axes = _figure(len(chans), "Angular error vs ground truth (degrees)")
        for ax, ch in zip(axes, chans):
            err = angular_error_deg(rec[ch].normals, gt.normals, rec[ch].mask)
            im = ax.imshow(err, cmap="magma", vmin=0, vmax=max(1.0, float(np.nanpercentile(err, 99))), extent=ext)
            ax.set_title(f"{ch}: mean {np.nanmean(err):.2f}°")
            ax.set_xlabel(f"x ({unit})")
            fig.colorbar(im, ax=ax, shrink=0.8, label="°")
        fig.savefig(folder / "error.png")
        written.append("error.png")
    return written
