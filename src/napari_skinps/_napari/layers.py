"""Acquisitions and reconstructions as napari layer-data tuples (imports neither napari nor Qt).

Public objects
--------------
LayerDataTuple         ``(data, kwargs, layer_type)``, what napari readers return and ``Layer.create`` takes.
acquisition_layers     one ``(K, H, W)`` image layer per channel, the mask as labels, the ground truth.
reconstruction_layers  albedo (RGB or grey), normals (RGB) and height per channel, a Surface mesh of the height.
height_surface         ``(vertices, faces, values)`` of a height map: grid triangulation, NaN pixels left out.
normals_to_rgb         ``(n + 1) / 2`` display image of a normal map.
albedo_to_rgb          red, green, blue albedos on one common scale in [0, 1].
main_channel           the channel shown by default (grey, else green, white, red, blue).
auto_z_exaggeration    a 1-2-5 height factor that makes microrelief visible in 3D.
LayerError             bad data for a layer (a ``ValueError``).
METADATA keys          ``ACQUISITION_KEY``, ``KIND_KEY``, ``CHANNEL_KEY``, ``GROUP_KEY``, ``RECONSTRUCTION_KEY``.

Conventions
-----------
Physical sizes go in ``scale`` (mm when the pixel size is known, else 1 per pixel); the unit is in
``metadata["unit"]``. napari draws rows downward, which is how the images were taken; the y-up frame of the
project only matters for the normal and gradient values, which are left untouched.

The Surface mesh has vertices ``(z, row · px, col · px)``: napari's first axis is the depth axis of the 3D
camera, so the default 3D view looks straight down on the surface like the 2D view, and the relief appears
when the camera is tilted. ``z`` is multiplied by ``z_exaggeration`` (recorded in the layer metadata), because
skin microrelief is a few tenths of a mm over a patch of centimetres.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..acquisition import GREY_WEIGHTS
from ..errors import SkinpsError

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
    "main_channel",
    "normals_to_rgb",
    "rgb_to_normals",
    "reconstruction_layers",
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
#: order of preference for the channel shown by default.
MAIN_CHANNEL_ORDER = ("grey", "green", "white", "red", "blue")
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


def _scale2(pixel_size_mm: float | None) -> tuple[float, float]:
    px = float(pixel_size_mm) if pixel_size_mm else 1.0
    return px, px


def _unit(pixel_size_mm: float | None) -> str:
    return "mm" if pixel_size_mm else "px"


def main_channel(channels) -> str:
    """The channel to show by default: the first of ``MAIN_CHANNEL_ORDER`` present in ``channels``."""
    channels = tuple(channels)
    if not channels:
        raise LayerError("main_channel: no channels given")
    return next((c for c in MAIN_CHANNEL_ORDER if c in channels), channels[0])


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


def height_surface(height: np.ndarray, *, pixel_size_mm: float | None = None, max_vertices: int = 250_000,
                   z_exaggeration: float = 1.0, values: np.ndarray | None = None,
                   colors: np.ndarray | None = None):
    """Triangle mesh of a height map on its pixel grid, for napari's Surface layer.

    Parameters
    ----------
    height : (H, W) ndarray
        Height, NaN where unknown; in mm when ``pixel_size_mm`` is given, else in pixels.
    pixel_size_mm : float, optional
        Pixel side in mm; lateral vertex coordinates are ``row · px`` and ``col · px``.
    max_vertices : int
        The grid is subsampled by the smallest integer step that keeps ≤ ``max_vertices`` grid points.
    z_exaggeration : float
        Factor applied to the height of the vertices.
    values : (H, W) ndarray, optional
        Value per pixel (e.g. albedo); default the height.
    colors : (H, W, 3) ndarray, optional
        RGB in [0, 1] per pixel, returned per vertex.

    Returns
    -------
    vertices : (N, 3) float32 ndarray
        ``(z · z_exaggeration, row · px, col · px)``; no NaN (unknown pixels are left out).
    faces : (M, 3) int32 ndarray
        Two triangles per grid cell, kept when their three corners are known; counter-clockwise seen from
        +z, so the face normals point toward the camera.
    vertex_values : (N,) float32 ndarray
    vertex_colors : (N, 3) float32 ndarray or None
    step : int
        Grid subsampling step.
    """
    height = np.asarray(height, dtype=np.float32)
    if height.ndim != 2:
        raise LayerError(f"height must be (H, W), got shape {height.shape}")
    if max_vertices < 4:
        raise LayerError(f"max_vertices = {max_vertices} must be ≥ 4")
    h, w = height.shape
    step = max(1, int(np.ceil(np.sqrt(h * w / max_vertices))))
    while len(range(0, h, step)) * len(range(0, w, step)) > max_vertices:
        step += 1
    sub = height[::step, ::step]
    valid = np.isfinite(sub)
    index = np.full(sub.shape, -1, dtype=np.int64)
    index[valid] = np.arange(int(valid.sum()))
    rows, cols = np.nonzero(valid)
    px = float(pixel_size_mm) if pixel_size_mm else 1.0
    vertices = np.column_stack([sub[valid] * float(z_exaggeration), rows * (step * px),
                                cols * (step * px)]).astype(np.float32)
    a, b = index[:-1, :-1], index[1:, :-1]  # (i, j), (i+1, j)
    c, d = index[:-1, 1:], index[1:, 1:]  # (i, j+1), (i+1, j+1)
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    faces = tris[np.all(tris >= 0, axis=1)].astype(np.int32)
    vals = sub if values is None else np.asarray(values, dtype=np.float32)[::step, ::step]
    vertex_values = np.nan_to_num(vals[valid].astype(np.float32))
    vertex_colors = None
    if colors is not None:
        vertex_colors = np.clip(np.asarray(colors, dtype=np.float32)[::step, ::step][valid], 0.0, 1.0)
    return vertices, faces, vertex_values, vertex_colors, step


def auto_z_exaggeration(height: np.ndarray, extent: float) -> float:
    """A 1-2-5 factor that makes the height range about a tenth of the lateral extent (never below 1)."""
    finite = height[np.isfinite(height)]
    if finite.size == 0:
        return 1.0
    ptp = float(np.percentile(finite, 99.5) - np.percentile(finite, 0.5))
    if ptp <= 0 or ptp >= 0.1 * extent:
        return 1.0
    raw = 0.1 * extent / ptp
    decade = 10.0 ** np.floor(np.log10(raw))
    return float(max(1.0, max(m * decade for m in (1, 2, 5) if m * decade <= raw)))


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
    common = {"pixel_size_mm": px, "unit": _unit(px), GROUP_KEY: prefix}
    out: list[LayerDataTuple] = []
    for ch in acq.channels:
        stack = acq.raw_stack(ch)
        meta = {ACQUISITION_KEY: acq, KIND_KEY: "acquisition", CHANNEL_KEY: ch, **common}
        out.append((stack, {"name": f"{prefix} {ch}", "scale": (1.0, *s2), "colormap": CHANNEL_COLORMAPS[ch],
                            "blending": "additive", "contrast_limits": _limits(stack, 0.0, 99.9),
                            "metadata": meta}, "image"))
    if acq.mask is not None:
        out.append((acq.mask.astype(np.uint8), {"name": f"{prefix} mask", "scale": s2, "opacity": 0.25,
                                                "visible": False,
                                                "metadata": {KIND_KEY: "mask", ACQUISITION_KEY: acq, **common}},
                    "labels"))
    gt = acq.ground_truth
    if gt is not None and gt.height_mm is not None:
        height = np.array(gt.height_mm, dtype=np.float32)
        if gt.mask is not None:
            height[~gt.mask] = np.nan
        out.append((height, {"name": f"{prefix} true height", "scale": s2, "colormap": HEIGHT_COLORMAP,
                             "contrast_limits": _limits(height, 1, 99), "visible": False,
                             "metadata": {KIND_KEY: "true_height", **common}}, "image"))
    if gt is not None and gt.normals is not None:
        out.append((normals_to_rgb(gt.normals, gt.mask), {"name": f"{prefix} true normals", "scale": s2,
                                                          "rgb": True, "visible": False,
                                                          "metadata": {KIND_KEY: "true_normals", **common}},
                    "image"))
    return out


# --------------------------------------------------------------------------------------------- reconstruction
def reconstruction_layers(rec, *, main: str | None = None, max_vertices: int = 250_000,
                          z_exaggeration: float | None = None) -> list[LayerDataTuple]:
    """Layers that show a reconstruction.

    Parameters
    ----------
    rec : Reconstruction
    main : str, optional
        Channel shown by default and meshed as the Surface; default :func:`main_channel`.
    max_vertices : int
        Upper bound on the Surface's vertex count (the grid is subsampled).
    z_exaggeration : float, optional
        Height factor of the Surface; default a 1-2-5 value making the relief ≈ 1/10 of the patch width.

    Returns
    -------
    list of LayerDataTuple, with fixed names so a new run can replace the data of the previous one:
        ``"albedo"``   (H, W, 3) RGB in [0, 1] when red, green and blue were reconstructed, else the main
                       channel's (H, W) albedo in [0, 1], grey colormap;
        ``"normals <channel>"``  (H, W, 3) RGB ``(n + 1) / 2``, black outside the mask;
        ``"height <channel>"``   (H, W) float32, NaN outside the mask, ``scale=(px, px)``, metadata with the
                                 channel, ``unit`` and ``pixel_size_mm``;
        ``"surface"``  (vertices, faces, values) of the main channel's height, coloured by the albedo,
                       translated along z so its lowest point is at 0 (see below); hidden (it is for 3D).
    Only the albedo and the main channel's height are visible.

    Notes
    -----
    napari aligns layers on their trailing axes, so the Surface's z axis shares the first world axis with the
    light axis of the acquisition stacks (``(K, H, W)``). Translating the surface to ``z ≥ 0`` keeps that
    slider starting at light 0; in 2D the slider may extend past ``K - 1`` by the relief height.
    """
    channels = rec.channels
    if not channels:
        raise LayerError("reconstruction has no channel results")
    main = main or main_channel(channels)
    if main not in channels:
        raise LayerError(f"main channel {main!r} was not reconstructed; choose one of {channels}")
    px = rec.pixel_size_mm
    s2 = _scale2(px)
    mask = np.any([rec[c].mask for c in channels], axis=0)
    base = {"pixel_size_mm": px, "unit": rec[main].height_unit}
    out: list[LayerDataTuple] = []

    if all(c in channels for c in _RGB):
        albedo = albedo_to_rgb({c: rec[c].albedo for c in _RGB}, mask)
        out.append((albedo, {"name": "albedo", "scale": s2, "rgb": True, "contrast_limits": (0.0, 1.0),
                             "metadata": {KIND_KEY: "albedo", CHANNEL_KEY: "rgb", **base}}, "image"))
        colors = albedo
        grey = albedo @ np.array([GREY_WEIGHTS[c] for c in _RGB], dtype=np.float32)
    else:
        grey = _grey_to_unit(rec[main].albedo, rec[main].mask)
        out.append((grey, {"name": "albedo", "scale": s2, "colormap": "gray", "contrast_limits": (0.0, 1.0),
                           "metadata": {KIND_KEY: "albedo", CHANNEL_KEY: main, **base}}, "image"))
        colors = None

    for ch in channels:
        res = rec[ch]
        out.append((normals_to_rgb(res.normals, res.mask),
                    {"name": f"normals {ch}", "scale": s2, "rgb": True, "visible": False,
                     "metadata": {KIND_KEY: "normals", CHANNEL_KEY: ch, RECONSTRUCTION_KEY: rec, **base}}, "image"))
    for ch in channels:
        res = rec[ch]
        height = np.asarray(res.height, dtype=np.float32)
        out.append((height, {"name": f"height {ch}", "scale": s2, "colormap": HEIGHT_COLORMAP,
                             "contrast_limits": _limits(height, 1, 99), "visible": ch == main,
                             "metadata": {KIND_KEY: "height", CHANNEL_KEY: ch, "unit": res.height_unit,
                                          "pixel_size_mm": px}}, "image"))

    height = np.asarray(rec[main].height, dtype=np.float32)
    extent = max(height.shape) * s2[0]
    zx = auto_z_exaggeration(height, extent) if z_exaggeration is None else float(z_exaggeration)
    vertices, faces, values, vcolors, step = height_surface(
        height, pixel_size_mm=px, max_vertices=max_vertices, z_exaggeration=zx, values=grey, colors=colors)
    z_min = float(vertices[:, 0].min()) if len(vertices) else 0.0
    kwargs = {"name": "surface", "colormap": "gray", "contrast_limits": (0.0, 1.0), "shading": "smooth",
              "translate": (-z_min, 0.0, 0.0), "visible": False,
              "metadata": {KIND_KEY: "surface", CHANNEL_KEY: main, "z_exaggeration": zx, "grid_step": step,
                           **base}}
    if vcolors is not None:
        kwargs["vertex_colors"] = vcolors
    out.append(((vertices, faces, values), kwargs, "surface"))
    return out
