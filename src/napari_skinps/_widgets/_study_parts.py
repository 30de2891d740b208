"""The Study dock's Qt-free parts: a study row's layers, the before/after layers of a pair, the re-run job.

Layers are ``(data, kwargs, layer_type)`` tuples (:mod:`napari_skinps._napari.layers`), every one with the
pixel size as ``scale`` and ``units`` mm, names prefixed with the row's ``subject/zone/visit``:

- :func:`row_layers`: the acquisition as the reader shows it (:func:`napari_skinps._napari.reader.read_path`),
  the reconstruction's height per channel (:func:`napari_skinps.io.results.read_reconstruction`; the measured
  one visible), the corrected height, and the relief (form removed, µm) of the measured height
  (:func:`napari_skinps._napari.relief.relief_layer`);
- :func:`before_after_layers`: baseline and follow-up relief side by side (the follow-up translated right of
  the baseline, both on the same symmetric µm limits, so equal colours are equal depths) and the pair's
  ``difference.tif`` (follow-up − baseline, µm) to their right on a diverging colormap centred on 0;
- :func:`rerun_job`: :func:`napari_skinps.study.browse.rerun_acquisition`, then the study read again.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from .._napari.layers import CHANNEL_KEY, HEIGHT_COLORMAP, KIND_KEY, layer_scale_units, main_channel
from .._napari.relief import RELIEF_COLORMAP, relief_layer, relief_um, symmetric_limits
from ..study.errors import StudyError

__all__ = ["GAP_FRACTION", "before_after_layers", "edited_settings", "measured_height", "rerun_job", "row_layers"]

#: gap between the side-by-side maps, a fraction of the baseline's width
GAP_FRACTION = 0.05


def _named(layer: tuple, name: str, **extra) -> tuple:
    data, kwargs, kind = layer
    return data, {**kwargs, "name": name, **extra}, kind


def measured_height(folder: Path):
    """``(height mm, pixel size mm, label)`` of an acquisition folder: the corrected height when there is one
    (what the study measures), else the reconstruction's recommended channel."""
    from ..roughness.workflow import load_height_source

    corrected = folder / "correction" / "height_corrected.tif"
    if corrected.is_file():
        src, label = load_height_source(corrected), "corrected"
    elif (folder / "reconstruction").is_dir():
        src = load_height_source(folder / "reconstruction")
        label = src.description.rsplit("[", 1)[-1].rstrip("]")
    else:
        raise StudyError(f"{folder.name}: no reconstruction in it (not run yet)")
    z = np.asarray(src.height, dtype=np.float32)
    if src.mask is not None:
        z = np.where(np.asarray(src.mask, bool), z, np.float32(np.nan))
    return z, src.pixel_size_mm, label


def row_layers(row) -> list[tuple]:
    """The acquisition and the results of one :class:`~napari_skinps.study.browse.StudyRow` (module docstring)."""
    from .._napari.reader import read_path
    from ..io.results import read_reconstruction

    out = []
    if row.acquisition is not None and row.acquisition.exists():
        out += [_named(t, f"{row.label} {t[1]['name'].split(' ', 1)[-1]}", visible=False)
                for t in read_path(row.acquisition)]
    if row.reconstruction is None:
        return out
    rec = read_reconstruction(row.reconstruction)
    scale, units = layer_scale_units(rec.pixel_size_mm, 2)
    z, px, measured = measured_height(row.folder)
    main = measured if measured in rec.channels else main_channel(rec.channels)
    for ch, h in rec.heights.items():
        out.append((h, {"name": f"{row.label} height {ch}", "scale": scale, "units": units,
                        "colormap": HEIGHT_COLORMAP, "visible": False,
                        "metadata": {KIND_KEY: "height", CHANNEL_KEY: ch, "unit": "mm", "pixel_size_mm": px}},
                    "image"))
    if measured == "corrected":
        out.append((z, {"name": f"{row.label} height corrected", "scale": scale, "units": units,
                        "colormap": HEIGHT_COLORMAP, "visible": False,
                        "metadata": {KIND_KEY: "height", CHANNEL_KEY: "corrected", "unit": "mm",
                                     "pixel_size_mm": px}}, "image"))
    rel = relief_layer(z, pixel_size_mm=px, channel=measured if measured == "corrected" else main,
                       metadata={"unit": "mm"})
    out.append(_named(rel, f"{row.label} relief {measured}"))
    return out


def before_after_layers(view, row) -> list[tuple]:
    """Baseline | follow-up | difference of ``row``'s pair (its own, or a baseline's first follow-up)."""
    from ..study.compare import read_difference

    pairs = [(b, f) for b, f in view.pairs_of(row) if f.pair is not None]
    if not pairs:
        raise StudyError(f"{row.label}: no compared pair (a baseline with no follow-up compared, or its pair "
                         "failed)")
    base, follow = pairs[0]
    label = f"{follow.label} vs {base.visit}"
    zb, px, _ = measured_height(base.folder)
    zf, _, _ = measured_height(follow.folder)
    rb, _ = relief_um(zb, pixel_size_mm=px)
    rf, _ = relief_um(zf, pixel_size_mm=px)
    limits = symmetric_limits(np.concatenate([rb[np.isfinite(rb)], rf[np.isfinite(rf)]]))
    diff, _ = read_difference(follow.pair)
    scale, units = layer_scale_units(px, 2)
    step = zb.shape[1] * px * (1 + GAP_FRACTION)  # mm: the next panel starts right of the previous one
    common = {"scale": scale, "units": units, "colormap": RELIEF_COLORMAP}

    def panel(data, name, i, kind, lim):
        return (data, {**common, "name": name, "translate": (0.0, i * step), "contrast_limits": lim,
                       "metadata": {KIND_KEY: kind, "unit": "µm", "pixel_size_mm": px, "pair": label}}, "image")

    return [panel(rb, f"{label}: baseline {base.visit} relief (µm)", 0, "relief", limits),
            panel(rf, f"{label}: follow-up {follow.visit} relief (µm)", 1, "relief", limits),
            panel(diff.astype(np.float32), f"{label}: difference (µm)", 2, "difference", symmetric_limits(diff))]


def edited_settings(settings, *, ps_method: str, integrator: str, correction_method: str):
    """The study's settings with the dock's editable fields replaced (each stage validates its own)."""
    return replace(settings, reconstruction=replace(settings.reconstruction, ps_method=ps_method, robust=False,
                                                    integrator=integrator),
                   correction=replace(settings.correction, method=correction_method,
                                      weight_from=settings.correction.weight_from
                                      if correction_method == "segmentation" else None))


def rerun_job(view, row, settings, *, progress=None):
    """Re-run ``row`` with ``settings`` (then its pairs); returns ``(RerunOutcome, the study read again)``."""
    from ..study.browse import open_study, rerun_acquisition

    outcome = rerun_acquisition(view, row, settings, progress=progress)
    return outcome, open_study(view.study_dir, manifest=view.manifest)
