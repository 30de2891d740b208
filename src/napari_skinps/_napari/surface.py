"""The Surface layer of a height map: napari's 3D view of the relief (imports neither napari nor Qt).

Public objects
--------------
height_surface       ``(vertices, faces, values, colors, step)`` of a height map: grid triangulation, NaN left out.
auto_z_exaggeration  a 1-2-5 height factor that makes microrelief visible in 3D.
surface_layer        the ``"surface"`` layer-data tuple of a reconstruction's channel.

The Surface mesh has vertices ``(z, row · px, col · px)``: napari's first axis is the depth axis of the 3D
camera, so the 3D view looks straight down on the surface like the 2D view, and the relief appears when the
camera is tilted. ``z`` is multiplied by ``z_exaggeration`` (recorded in the layer metadata), because skin
microrelief is a few tenths of a mm over a patch of centimetres.

napari aligns layers on their trailing axes, so the Surface's z axis is the light axis of the acquisition
stacks ``(K, H, W)``: in 2D its relief would stretch the light slider (0–3 to 0–6 on the sample). The docks
therefore show the Surface only in 3D (:mod:`napari_skinps._widgets._surface3d`), where that axis has no slider.
"""

from __future__ import annotations

import numpy as np

__all__ = ["auto_z_exaggeration", "height_surface", "surface_layer"]


def _error(message: str):
    from .layers import LayerError  # layers imports this module: the error class is looked up when raised

    return LayerError(message)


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
        raise _error(f"height must be (H, W), got shape {height.shape}")
    if max_vertices < 4:
        raise _error(f"max_vertices = {max_vertices} must be ≥ 4")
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


def surface_layer(rec, main: str, *, colors: np.ndarray | None = None, values: np.ndarray | None = None,
                  max_vertices: int = 250_000, z_exaggeration: float | None = None):
    """The ``"surface"`` layer-data tuple: the ``main`` channel's height meshed, coloured by the albedo.

    Parameters
    ----------
    rec : Reconstruction
    main : str
        The channel meshed.
    colors : (H, W, 3) ndarray, optional
        RGB albedo in [0, 1] per pixel (vertex colours); else ``values`` on a grey colormap.
    values : (H, W) ndarray, optional
        Grey albedo in [0, 1]; default the height.
    max_vertices : int
        Upper bound on the vertex count (the grid is subsampled).
    z_exaggeration : float, optional
        Height factor; default :func:`auto_z_exaggeration` (relief ≈ 1/10 of the patch width).

    Returns
    -------
    LayerDataTuple
        ``(vertices, faces, values)``, translated along z so the lowest point is at 0, ``units`` mm on all three
        axes (the z axis shares the world's first axis), ``shading="smooth"``, visible.
    """
    from .layers import CHANNEL_KEY, KIND_KEY, layer_scale_units

    px = rec.pixel_size_mm
    height = np.asarray(rec[main].height, dtype=np.float32)
    extent = max(height.shape) * (px or 1.0)
    zx = auto_z_exaggeration(height, extent) if z_exaggeration is None else float(z_exaggeration)
    vertices, faces, vvalues, vcolors, step = height_surface(
        height, pixel_size_mm=px, max_vertices=max_vertices, z_exaggeration=zx, values=values, colors=colors)
    z_min = float(vertices[:, 0].min()) if len(vertices) else 0.0
    kwargs = {"name": "surface", "colormap": "gray", "contrast_limits": (0.0, 1.0), "shading": "smooth",
              "translate": (-z_min, 0.0, 0.0), "units": layer_scale_units(px, 3)[1],
              "metadata": {KIND_KEY: "surface", CHANNEL_KEY: main, "z_exaggeration": zx, "grid_step": step,
                           "pixel_size_mm": px, "unit": rec[main].height_unit}}
    if vcolors is not None:
        kwargs["vertex_colors"] = vcolors
    return (vertices, faces, vvalues), kwargs, "surface"
