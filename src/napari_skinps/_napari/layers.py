"""Acquisitions and reconstructions as napari layer-data tuples (imports neither napari nor Qt).

Public objects
--------------
LayerDataTuple         ``(data, kwargs, layer_type)``, what napari readers return and ``Layer.create`` takes.
acquisition_layers     one ``(K, H, W)`` image layer per channel, the mask as labels, the ground truth.
reconstruction_layers  albedo (RGB or grey), normals (RGB) and height per channel, the relief of the main one.
reconstruction_surface the Surface mesh of the main channel's height (shown in 3D only; see :mod:`.surface`).
layer_scale_units      ``(scale, units)`` of a layer: mm per pixel and ``"mm"`` when the pixel size is known.
normals_to_rgb         ``(n + 1) / 2`` display image of a normal map.
albedo_to_rgb          red, green, blue albedos on one common scale in [0, 1].
main_channel           the channel shown by default: :func:`~napari_skinps.interreflection.recommend.recommended_channel`.
height_surface, auto_z_exaggeration   re-exported from :mod:`.surface`.
LayerError             bad data for a layer (a ``ValueError``).
METADATA keys          ``ACQUISITION_KEY``, ``KIND_KEY``, ``CHANNEL_KEY``, ``GROUP_KEY``, ``RECONSTRUCTION_KEY``.

Conventions
-----------
Physical sizes go in ``scale`` (mm when the pixel size is known, else 1 per pixel) and in napari's layer
``units`` (``"mm"``, else ``"pixel"``), so the scale bar reads mm; the unit of the values is in
``metadata["unit"]``. napari needs one unit dimensionality per world axis across all layers (else it drops
units altogether, and in 3D every displayed axis must be a length), so the light axis of ``(K, H, W)`` stacks
carries ``"mm"`` too, with a scale of 1 per light. napari draws rows downward, which is how the images were
taken; the y-up frame of the project only matters for the normal and gradient values, left untouched.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..acquisition import GREY_WEIGHTS
from ..errors import SkinpsError
from .surface import auto_z_exaggeration, height_surface

__all__ = [
    "ACQUISITION_KEY",
    "CHANNEL_KEY",
    "GROUP_KEY",
    "KIND_KEY",
    "LayerDataTuple",
    "LayerError",
    "RECONSTRUCTION_KEY",
    "acquisition_layers",
    "albedo_to_rgb",
    "auto_z_exaggeration",
    "height_surface",
    "layer_scale_units",
    "main_channel",
    "normals_to_rgb",
    "rgb_to_normals",
    "reconstruction_layers",
    "reconstruction_surface",
]

LayerDataTuple = tuple[Any, dict, str]


class LayerError(SkinpsError, ValueError):
    """Data that cannot be shown as the layers asked for (wrong shape or range, a missing channel)."""


#: layer metadata key holding the :class:`~napari_skinps.acquisition.Acquisition` a layer shows.
ACQUISITION_KEY = "skinps_acquisition"
#: layer metadata key naming what a layer is: "acquisition", "mask", "true_height", "true_normals",
#: "albedo", "normals", "height", "surface".
KIND_KEY = "skinps_kind"
#: layer metadata key naming the colour channel.
CHANNEL_KEY = "skinps_channel"
#: layer metadata key with the name prefix shared by the layers of one acquisition.
GROUP_KEY = "skinps_group"
#: normals layer metadata key holding the :class:`~napari_skinps.reconstruction.pipeline.Reconstruction` shown.
RECONSTRUCTION_KEY = "skinps_reconstruction"

CHANNEL_COLORMAPS = {"red": "red", "green": "green", "blue": "blue", "white": "gray", "grey": "gray"}
HEIGHT_COLORMAP = "viridis"
_RGB = ("red", "green", "blue")


# --------------------------------------------------------------------------------------------- helpers
def _limits(a: np.ndarray, lo: float = 0.5, hi: float = 99.5) -> tuple[float, float]:
    """Contrast limits from the finite values of ``a`` (percentiles of a subsample of ≤ ~1e6 values)."""
    a = np.asarray(a)
    step = max(1, int(np.ceil((a.size / 1e6) ** (1 / max(a.ndim, 1)))))
    sub = a[(slice(None, None, step),) * a.ndim].astype(np.float64, copy=False)
    sub = sub[np.isfinite(sub)]
    if sub.size == 0:
        return 0.0, 1.0
    vmin, vmax = (float(v) for v in np.percentile(sub, [lo, hi]))
    if not vmax > vmin:
        vmin, vmax = float(sub.min()), float(sub.max())
    if not vmax > vmin:
        vmax = vmin + 1.0
    return vmin, vmax


def layer_scale_units(pixel_size_mm: float | None, ndim: int = 2) -> tuple[tuple, tuple]:
    """``(scale, units)`` of an ``ndim``-D layer whose last two axes are image rows and columns.

    The image axes get the pixel size (1 without one); leading axes (lights) a scale of 1. Every axis is in
    ``"mm"`` when the pixel size is known, else in ``"pixel"`` (see the module's conventions).
    """
    px = float(pixel_size_mm) if pixel_size_mm else 1.0
    unit = "mm" if pixel_size_mm else "pixel"
    return (1.0,) * (ndim - 2) + (px, px), (unit,) * ndim


def _scale2(pixel_size_mm: float | None) -> tuple[float, float]:
    return layer_scale_units(pixel_size_mm, 2)[0]


def _unit(pixel_size_mm: float | None) -> str:
    return "mm" if pixel_size_mm else "px"


def main_channel(channels) -> str:
    """The channel shown (and meshed) by default: the least biased one present (see
    :func:`~napari_skinps.interreflection.recommend.recommended_channel`)."""
    from ..interreflection.recommend import recommended_channel

    channels = tuple(channels)
    if not channels:
        raise LayerError("main_channel: no channels given")
    return recommended_channel(channels)[0]


def normals_to_rgb(normals: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Display image of a normal map.

    Parameters
    ----------
    normals : (H, W, 3) ndarray
        Unit normals, camera frame (x right, y up, z toward the camera).
    mask : (H, W) bool ndarray, optional
        Pixels outside are black.

    Returns
    -------
    (H, W, 3) float32 ndarray in [0, 1]: ``(n + 1) / 2``, so a flat surface is (0.5, 0.5, 1).
    """
    rgb = np.clip((np.asarray(normals, dtype=np.float32) + 1.0) / 2.0, 0.0, 1.0)
    rgb[~np.all(np.isfinite(rgb), axis=-1)] = 0.0
    if mask is not None:
        rgb[~np.asarray(mask, dtype=bool)] = 0.0
    return rgb


def rgb_to_normals(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`normals_to_rgb`.

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray in [0, 1]
        A normals display image ``(n + 1) / 2``, black outside the mask (what the normals layers hold).

    Returns
    -------
    normals : (H, W, 3) float32 ndarray
        Unit normals, camera frame; NaN outside the mask.
    mask : (H, W) bool ndarray
        Non-black pixels. Exact for the float32 image: a normal seen by the camera has n_z > 0, so it is never
        black.

    Raises
    ------
    ValueError
        Not (H, W, 3), not floating point (an 8-bit screenshot is not invertible), or outside [0, 1].
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise LayerError(f"normals display image must be (H, W, 3); got shape {rgb.shape}")
    if not np.issubdtype(rgb.dtype, np.floating):
        raise LayerError(f"normals display image must be float (n + 1) / 2 in [0, 1]; got dtype {rgb.dtype}")
    rgb = rgb.astype(np.float32, copy=False)
    if np.nanmin(rgb) < 0 or np.nanmax(rgb) > 1:
        raise LayerError("normals display image values must lie in [0, 1] ((n + 1) / 2)")
    mask = np.any(rgb > 0, axis=-1)
    normals = 2.0 * rgb - 1.0
    normals[~mask] = np.nan
    return normals, mask


def albedo_to_rgb(albedos: dict[str, np.ndarray], mask: np.ndarray | None = None, *,
                  percentile: float = 99.5) -> np.ndarray:
    """Red, green and blue albedos as one RGB image on a common scale (so the colour balance is kept).

    Parameters
    ----------
    albedos : dict of (H, W) ndarray
        Keys ``"red"``, ``"green"``, ``"blue"``.
    mask : (H, W) bool ndarray, optional
        Pixels used for the scale; outside are black.
    percentile : float
        The ``percentile``-th value over all three channels inside the mask maps to 1 (brighter ones clip).

    Returns
    -------
    (H, W, 3) float32 ndarray in [0, 1].
    """
    missing = [c for c in _RGB if c not in albedos]
    if missing:
        raise LayerError(f"albedo_to_rgb needs red, green and blue albedos; missing {missing}")
    rgb = np.stack([np.asarray(albedos[c], dtype=np.float32) for c in _RGB], axis=-1)
    rgb[~np.isfinite(rgb)] = 0.0
    inside = np.ones(rgb.shape[:2], bool) if mask is None else np.asarray(mask, dtype=bool)
    values = rgb[inside]
    top = float(np.percentile(values, percentile)) if values.size else 0.0
    rgb = np.clip(rgb / top, 0.0, 1.0) if top > 0 else np.zeros_like(rgb)
    rgb[~inside] = 0.0
    return rgb


def _grey_to_unit(albedo: np.ndarray, mask: np.ndarray | None, percentile: float = 99.5) -> np.ndarray:
    a = np.asarray(albedo, dtype=np.float32).copy()
    a[~np.isfinite(a)] = 0.0
    inside = np.ones(a.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
    top = float(np.percentile(a[inside], percentile)) if inside.any() else 0.0
    a = np.clip(a / top, 0.0, 1.0) if top > 0 else np.zeros_like(a)
    a[~inside] = 0.0
    return a


# --------------------------------------------------------------------------------------------- acquisition
def acquisition_layers(acq, *, name: str | None = None) -> list[LayerDataTuple]:
    """Layers that show an acquisition.

    Parameters
    ----------
    acq : Acquisition
    name : str, optional
        Prefix of the layer names; default the subject ID, else ``"acquisition"``.

    Returns
    -------
    list of LayerDataTuple
        Per stored channel an image ``"<name> <channel>"`` of shape (K, H, W) (lights on the leading axis) in the
        stored dtype, ``scale=(1, px, px)``, the channel's colormap, additive blending, contrast from the data,
        and ``metadata[ACQUISITION_KEY] = acq``. Then the mask as labels ``"<name> mask"`` and, when present,
        the true height ``"<name> true height"`` and true normals ``"<name> true normals"`` (hidden).
    """
    prefix = name or acq.metadata.subject_id or "acquisition"
    px = acq.pixel_size_mm
    s2 = _scale2(px)
    u2, u3 = layer_scale_units(px, 2)[1], layer_scale_units(px, 3)[1]
    common = {"pixel_size_mm": px, "unit": _unit(px), GROUP_KEY: prefix}
    out: list[LayerDataTuple] = []
    for ch in acq.channels:
        stack = acq.raw_stack(ch)
        meta = {ACQUISITION_KEY: acq, KIND_KEY: "acquisition", CHANNEL_KEY: ch, **common}
        out.append((stack, {"name": f"{prefix} {ch}", "scale": (1.0, *s2), "units": u3, "colormap": CHANNEL_COLORMAPS[ch],
                            "blending": "additive", "contrast_limits": _limits(stack, 0.0, 99.9),
                            "metadata": meta}, "image"))
    if acq.mask is not None:
        out.append((acq.mask.astype(np.uint8), {"name": f"{prefix} mask", "scale": s2, "units": u2, "opacity": 0.25,
                                                "visible": False,
                                                "metadata": {KIND_KEY: "mask", ACQUISITION_KEY: acq, **common}},
                    "labels"))
    gt = acq.ground_truth
    if gt is not None and gt.height_mm is not None:
        height = np.array(gt.height_mm, dtype=np.float32)
        if gt.mask is not None:
            height[~gt.mask] = np.nan
        out.append((height, {"name": f"{prefix} true height", "scale": s2, "units": u2, "colormap": HEIGHT_COLORMAP,
                             "contrast_limits": _limits(height, 1, 99), "visible": False,
                             "metadata": {KIND_KEY: "true_height", **common}}, "image"))
    if gt is not None and gt.normals is not None:
        out.append((normals_to_rgb(gt.normals, gt.mask), {"name": f"{prefix} true normals", "scale": s2, "units": u2,
                                                          "rgb": True, "visible": False,
                                                          "metadata": {KIND_KEY: "true_normals", **common}},
                    "image"))
    return out


# --------------------------------------------------------------------------------------------- reconstruction
def reconstruction_layers(rec, *, main: str | None = None, part: str | None = None) -> list[LayerDataTuple]:
    """Layers that show a reconstruction (2D; the Surface is :func:`reconstruction_surface`).

    Parameters
    ----------
    rec : Reconstruction
    main : str, optional
        Channel shown by default (its height and relief visible); default :func:`main_channel`.
    part : {None, "shown", "hidden", "top", "below"}
        Only the visible layers (albedo, the main height, the relief) or only the hidden ones, computed alone
        (a dock draws the first while the second are computed); ``"top"``: what makes the 2D picture — the
        relief (opaque, on top), with the albedo when the height has unknown pixels (the relief is transparent
        there) — and ``"below"``: the rest of ``"shown"``; ``None``: all, in the order below.

    Returns
    -------
    list of LayerDataTuple, with fixed names so a new run can replace the data of the previous one:
        ``"albedo"``   (H, W, 3) RGB in [0, 1] when red, green and blue were reconstructed, else the main
                       channel's (H, W) albedo in [0, 1], grey colormap;
        ``"normals <channel>"``  (H, W, 3) RGB ``(n + 1) / 2``, black outside the mask;
        ``"height <channel>"``   (H, W) float32 in the height unit (mm), NaN outside the mask, percentile
                                 contrast, metadata with the channel, ``unit`` and ``pixel_size_mm``;
        ``"relief <main>"``      the main channel's height with its form removed, in µm, on symmetric limits
                                 and a diverging colormap (:func:`.relief.relief_layer`), last (on top).
    All with ``scale = (px, px)`` and ``units = ("mm", "mm")`` (``"pixel"`` without a pixel size). Visible:
    the albedo, the main channel's height and its relief.
    """
    from .relief import relief_layer

    channels = rec.channels
    if not channels:
        raise LayerError("reconstruction has no channel results")
    main = main or main_channel(channels)
    if main not in channels:
        raise LayerError(f"main channel {main!r} was not reconstructed; choose one of {channels}")
    if part not in (None, "shown", "hidden", "top", "below"):
        raise LayerError(f"part must be None, 'shown', 'hidden', 'top' or 'below', got {part!r}")
    px = rec.pixel_size_mm
    s2, u2 = layer_scale_units(px, 2)
    base = {"pixel_size_mm": px, "unit": rec[main].height_unit}
    common = {"scale": s2, "units": u2}
    hidden, with_relief = part in (None, "hidden"), part in (None, "shown", "top")
    with_height = with_albedo = part in (None, "shown", "below")  # the main channel's height; the albedo
    if part in ("top", "below") and not np.isfinite(rec[main].height).all():
        with_albedo = part == "top"  # the relief is transparent at unknown pixels: there the albedo is the picture
    out: list[LayerDataTuple] = []
    if with_albedo and all(c in channels for c in _RGB):
        mask = np.any([rec[c].mask for c in channels], axis=0)
        albedo = albedo_to_rgb({c: rec[c].albedo for c in _RGB}, mask)
        out.append((albedo, {"name": "albedo", **common, "rgb": True, "contrast_limits": (0.0, 1.0),
                             "metadata": {KIND_KEY: "albedo", CHANNEL_KEY: "rgb", **base}}, "image"))
    elif with_albedo:
        out.append((_grey_to_unit(rec[main].albedo, rec[main].mask),
                    {"name": "albedo", **common, "colormap": "gray", "contrast_limits": (0.0, 1.0),
                     "metadata": {KIND_KEY: "albedo", CHANNEL_KEY: main, **base}}, "image"))
    for ch in channels if hidden else ():
        res = rec[ch]
        out.append((normals_to_rgb(res.normals, res.mask),
                    {"name": f"normals {ch}", **common, "rgb": True, "contrast_limits": (0.0, 1.0),
                     "visible": False,
                     "metadata": {KIND_KEY: "normals", CHANNEL_KEY: ch, RECONSTRUCTION_KEY: rec, **base}}, "image"))
    for ch in channels:
        if not (with_height if ch == main else hidden):
            continue
        res = rec[ch]
        height = np.asarray(res.height, dtype=np.float32)
        out.append((height, {"name": f"height {ch}", **common, "colormap": HEIGHT_COLORMAP,
                             "contrast_limits": _limits(height, 1, 99), "visible": ch == main,
                             "metadata": {KIND_KEY: "height", CHANNEL_KEY: ch, "unit": res.height_unit,
                                          "pixel_size_mm": px}}, "image"))
    if with_relief:
        out.append(relief_layer(rec[main].height, pixel_size_mm=px, channel=main,
                                metadata={"unit": rec[main].height_unit}))
    return out


def reconstruction_surface(rec, *, main: str | None = None, albedo: np.ndarray | None = None,
                           max_vertices: int = 250_000, z_exaggeration: float | None = None) -> LayerDataTuple:
    """The ``"surface"`` layer of the ``main`` channel's height (:func:`.surface.surface_layer`).

    ``albedo`` is the data of the ``"albedo"`` layer (RGB → vertex colours, grey → values); default computed
    here as :func:`reconstruction_layers` does.
    """
    from .surface import surface_layer

    main = main or main_channel(rec.channels)
    if albedo is None:
        if all(c in rec.channels for c in _RGB):
            mask = np.any([rec[c].mask for c in rec.channels], axis=0)
            albedo = albedo_to_rgb({c: rec[c].albedo for c in _RGB}, mask)
        else:
            albedo = _grey_to_unit(rec[main].albedo, rec[main].mask)
    albedo = np.asarray(albedo, dtype=np.float32)
    if albedo.ndim == 3:
        grey = albedo @ np.array([GREY_WEIGHTS[c] for c in _RGB], dtype=np.float32)
        return surface_layer(rec, main, colors=albedo, values=grey, max_vertices=max_vertices,
                             z_exaggeration=z_exaggeration)
    return surface_layer(rec, main, values=albedo, max_vertices=max_vertices, z_exaggeration=z_exaggeration)
