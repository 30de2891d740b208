"""Layer geometry shared by the docks: pixel coordinates across layers, a layer's pixel size, ROIs of a Shapes layer.

Public objects
--------------
to_pixels      data coordinates of one layer → pixel coordinates of another (scale and translate)
pixel_size_of  a layer's pixel size in mm from its scale, cross-checked with ``metadata["pixel_size_mm"]``
shapes_rois    the ROIs of a Shapes layer in an image layer's pixels (every dock that reads ROIs uses it)

Qt-free (layers are read through their attributes; no napari import). napari maps a layer's data to the world
by ``world = data · scale + translate``; the plugin's image layers carry ``scale = (pixel_size_mm,
pixel_size_mm)`` and, for its own layers, the same number in ``metadata["pixel_size_mm"]``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import UsageError
from ..roi import ROI, RoiError, rois_from_shapes

__all__ = ["pixel_size_of", "shapes_rois", "to_pixels"]

#: relative tolerance for "square pixels" and for scale vs metadata agreement
PIXEL_SIZE_RTOL = 1e-6


def to_pixels(coords, source, target) -> np.ndarray:
    """``(N, 2)`` ``(row, col)`` pixel coordinates in ``target`` of ``(N, D)`` data coordinates of ``source``.

    Uses the last two axes' ``scale`` and ``translate`` of both layers (rotation, shear and a full affine are
    not supported: the plugin's layers only carry a scale and a translate). Coordinates within 1e-6 px of a
    pixel centre are snapped onto it, so that mm round-off (``63 · 0.05 + 1 − 1) / 0.05 = 62.99999999999999``)
    does not move an ROI's edge off the boundary pixel centres (as :meth:`napari_skinps.roi.ROI.from_mm` does).
    """
    v = np.asarray(coords, dtype=np.float64)[:, -2:]
    world = v * np.asarray(source.scale)[-2:] + np.asarray(source.translate)[-2:]
    px = (world - np.asarray(target.translate)[-2:]) / np.asarray(target.scale)[-2:]
    near = np.rint(px)
    return np.where(np.abs(px - near) < 1e-6, near, px)


def pixel_size_of(layer) -> float | None:
    """Pixel size in mm of a napari layer, from its ``scale`` cross-checked with ``metadata["pixel_size_mm"]``.

    Parameters
    ----------
    layer : napari layer
        Its last two ``scale`` axes are the pixel pitch (mm) along rows and columns.

    Returns
    -------
    float or None
        The pixel size in mm; ``None`` when the layer is in pixel units (``scale`` of 1 on both axes and no
        ``metadata["pixel_size_mm"]``), i.e. it has no physical size.

    Raises
    ------
    ValueError
        Naming the layer, when its pixels are not square (the two scales differ by more than
        ``PIXEL_SIZE_RTOL`` relative), a scale is not finite and positive, or the scale and
        ``metadata["pixel_size_mm"]`` disagree (by more than ``PIXEL_SIZE_RTOL`` relative).
    """
    sy, sx = (float(s) for s in np.asarray(layer.scale, dtype=np.float64)[-2:])
    if not (np.isfinite(sy) and np.isfinite(sx) and sy > 0 and sx > 0):
        raise UsageError(f"layer {layer.name!r} has scale ({sy:g}, {sx:g}); a pixel size must be finite and > 0")
    if not np.isclose(sy, sx, rtol=PIXEL_SIZE_RTOL, atol=0.0):
        raise UsageError(f"layer {layer.name!r} has non-square pixels: scale ({sy:g}, {sx:g}) mm; "
                         f"measurements need one pixel size for rows and columns")
    meta = (layer.metadata or {}).get("pixel_size_mm")
    if meta is None or meta == 0:
        return None if sx == 1.0 else sx
    meta = float(meta)
    if not np.isclose(sx, meta, rtol=PIXEL_SIZE_RTOL, atol=0.0):
        raise UsageError(f"layer {layer.name!r}: scale ({sy:g}, {sx:g}) disagrees with "
                         f"metadata['pixel_size_mm'] = {meta:g} mm; set the layer's scale to "
                         f"({meta:g}, {meta:g}) or correct the metadata")
    return sx


def _shape_names(shapes_layer) -> list[str]:
    """The ``name`` feature of each shape; a shape without one (blank, NaN) is ``"roi<i>"`` (1-based)."""
    n = len(shapes_layer.data)
    feats = getattr(shapes_layer, "features", None)
    given = list(feats["name"]) if feats is not None and "name" in feats else [None] * n
    return [f"roi{i + 1}" if _blank(v) else str(v) for i, v in enumerate(given)]


def _blank(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or not str(value).strip()


def shapes_rois(shapes_layer, image_layer) -> list[ROI]:
    """ROIs (:class:`napari_skinps.roi.ROI`, in ``image_layer``'s pixels) of a Shapes layer; ``[]`` without one.

    Every dock that reads ROIs from a Shapes layer calls this, so the same layer gives the same ROIs everywhere.

    Parameters
    ----------
    shapes_layer : napari Shapes layer or None
        Its rectangles and polygons; each shape is one ROI. None or a layer without shapes gives ``[]`` (the
        docks then use the whole map).
    image_layer : napari layer
        The layer whose pixels the ROIs are in: each shape is mapped through both layers' ``scale`` and
        ``translate`` (:func:`to_pixels`).

    Returns
    -------
    list of ROI
        In the layer's shape order, named by the layer's ``name`` feature when present (a blank name and a
        layer without the feature give ``"roi1"``, ``"roi2"``, … by position, as
        :func:`napari_skinps.roi.rois_from_shapes` and ``--roi`` files name them).

    Raises
    ------
    RoiError
        Naming the layer and the shape, for a shape that is not a rectangle or polygon (ellipse, line, path).
    """
    if shapes_layer is None or len(shapes_layer.data) == 0:
        return []
    pixels = [to_pixels(v, shapes_layer, image_layer) for v in shapes_layer.data]
    try:  # already in the image's pixels: scale 1
        return rois_from_shapes(pixels, shapes_layer.shape_type, names=_shape_names(shapes_layer))
    except RoiError as exc:
        raise RoiError(f"ROI layer {shapes_layer.name!r}: {exc}") from None
