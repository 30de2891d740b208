"""Regions of interest (ROIs) on a height map: rectangles and polygons, in pixels or mm, to boolean masks.

Public objects
--------------
ROI               frozen record: ``kind`` ("rectangle" / "polygon"), ``vertices_px`` (N, 2) (row, col), ``name``.
ROI_KINDS         registry of the kinds (``kind -> minimum number of vertices``).
RoiMask           frozen record returned by :func:`roi_mask`: the mask, pixel count, clipping flag and warning.
roi_mask          ROI -> (H, W) bool mask (pixel centres inside the polygon), validated and clipped to the map.
roi_masks         several ROIs -> ``{name: mask}`` and their clipping warnings (names must be unique).
rectangle         axis-aligned rectangle from two corners (pixels or mm).
rois_from_shapes  ROIs from a napari Shapes layer's ``data`` (world coordinates) and ``scale`` (no napari import).
parse_roi_spec    ``"[NAME=]rect:r0,c0,r1,c1"`` (mm, row first) or a JSON file -> list of ROIs (every command's
                  ``--roi``; the one ROI syntax of the package).
read_rois_json    JSON file ``{"rois": [{"name", "kind", "vertices_mm" | "vertices_px"}]}`` -> list of ROIs.
RoiError          raised for an empty ROI, an ROI entirely outside the map and malformed input (``ValueError``).

Coordinates. Vertices are ``(row, col)`` pairs in pixel units with pixel ``(i, j)``'s centre at ``(i, j)``: exactly
a napari Shapes layer's data divided by the layer's ``scale`` (napari puts pixel centres at ``index * scale``).
In mm, ``row_mm = row * pixel_size_mm`` and ``col_mm = col * pixel_size_mm`` (rows grow downwards, as in the
image). A pixel belongs to the ROI when its centre lies inside the polygon (:func:`skimage.draw.polygon2mask`,
i.e. the even-odd rule on pixel centres), so a rectangle from ``(0, 0)`` to ``(9, 9)`` px covers the 10 × 10
pixels 0..9.

Validation. An ROI with fewer vertices than its kind needs, non-finite vertices, zero area or no pixel centre
inside is *empty* -> :class:`RoiError`. An ROI that covers no pixel of the map because it lies outside it ->
:class:`RoiError` ("entirely outside the map"). An ROI that extends beyond the map is clipped to it; the returned
:class:`RoiMask` has ``clipped=True`` and a human-readable ``warning`` with the fraction of its area kept.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import SkinpsError

__all__ = ["ROI", "ROI_KINDS", "RoiError", "RoiMask", "parse_roi_spec", "read_rois_json", "rectangle",
           "roi_mask", "roi_masks", "rois_from_shapes"]

#: kind -> minimum number of vertices.
ROI_KINDS = {"rectangle": 4, "polygon": 3}


class RoiError(SkinpsError, ValueError):
    """Invalid, empty or out-of-map ROI; the message names the ROI and what is wrong."""


def _pixel_size(pixel_size_mm) -> float:
    if (isinstance(pixel_size_mm, bool) or not isinstance(pixel_size_mm, numbers.Real)
            or not math.isfinite(pixel_size_mm) or pixel_size_mm <= 0):
        raise RoiError(f"pixel_size_mm must be a positive finite number (mm), got {pixel_size_mm!r}")
    return float(pixel_size_mm)


@dataclass(frozen=True, eq=False)
class ROI:
    """A region of interest on a height map.

    Parameters
    ----------
    vertices_px : (N, 2) array_like of float
        Polygon vertices as ``(row, col)`` in pixels (pixel centres at integer coordinates); a rectangle has its
        4 corners (any order along the outline, e.g. a napari rectangle).
    kind : {"rectangle", "polygon"}
        Shape kind (:data:`ROI_KINDS`); only used for validation and for the report.
    name : str
        Label used in reports (default ``"roi"``).

    Raises
    ------
    RoiError
        Unknown kind (lists the valid ones), wrong array shape, too few or non-finite vertices.
    """

    vertices_px: np.ndarray
    kind: str = "polygon"
    name: str = "roi"

    def __post_init__(self):
        if self.kind not in ROI_KINDS:
            raise RoiError(f"ROI {self.name!r}: unknown kind {self.kind!r}; valid kinds: {', '.join(ROI_KINDS)}")
        v = np.array(self.vertices_px, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2:
            raise RoiError(f"ROI {self.name!r}: vertices must be an (N, 2) array of (row, col), got shape {v.shape}")
        if len(v) < ROI_KINDS[self.kind]:
            raise RoiError(f"ROI {self.name!r} is empty: a {self.kind} needs at least {ROI_KINDS[self.kind]} "
                           f"vertices, got {len(v)}")
        if not np.isfinite(v).all():
            raise RoiError(f"ROI {self.name!r}: vertices must be finite, got {v.tolist()}")
        v.flags.writeable = False
        object.__setattr__(self, "vertices_px", v)
        object.__setattr__(self, "name", str(self.name))

    @classmethod
    def from_mm(cls, vertices_mm, *, pixel_size_mm: float, kind: str = "polygon", name: str = "roi") -> "ROI":
        """ROI from ``(row_mm, col_mm)`` vertices (``row_mm = row * pixel_size_mm``)."""
        v = np.asarray(vertices_mm, dtype=np.float64) / _pixel_size(pixel_size_mm)
        # mm / px rounding (0.57 / 0.01 = 56.99999999999999) must not drop the boundary pixel centre: snap
        # vertices within 1e-6 px of a pixel centre onto it
        near = np.rint(v)
        return cls(np.where(np.abs(v - near) < 1e-6, near, v), kind=kind, name=name)

    def vertices_mm(self, pixel_size_mm: float) -> np.ndarray:
        """(N, 2) float64 vertices ``(row_mm, col_mm)`` in mm."""
        return self.vertices_px * _pixel_size(pixel_size_mm)

    @property
    def area_px(self) -> float:
        """Polygon area in pixels² (shoelace formula), before clipping to the map."""
        r, c = self.vertices_px[:, 0], self.vertices_px[:, 1]
        return float(0.5 * abs(np.dot(r, np.roll(c, -1)) - np.dot(c, np.roll(r, -1))))

    def to_dict(self, pixel_size_mm: float | None = None) -> dict:
        """JSON-ready description (vertices in px, and in mm when ``pixel_size_mm`` is given)."""
        d = {"name": self.name, "kind": self.kind, "vertices_px": self.vertices_px.tolist()}
        if pixel_size_mm is not None:
            d["vertices_mm"] = self.vertices_mm(pixel_size_mm).tolist()
        return d


@dataclass(frozen=True, eq=False)
class RoiMask:
    """A rasterised ROI.

    Parameters
    ----------
    roi : ROI
    mask : (H, W) bool ndarray
        True on the pixels whose centre lies inside the ROI (and inside the map).
    n_pixels : int
        ``mask.sum()``.
    clipped : bool
        The ROI extends beyond the map and was clipped to it.
    warning : str
        Empty, or a sentence saying how much of the ROI was clipped.
    bbox : tuple of slice
        ``(rows, cols)`` slices of the mask's bounding box.
    """

    roi: ROI
    mask: np.ndarray
    n_pixels: int
    clipped: bool = False
    warning: str = ""
    bbox: tuple = field(default=(slice(0, 0), slice(0, 0)))


def roi_mask(roi: ROI, shape: tuple[int, int]) -> RoiMask:
    """Rasterise an ROI on a map of ``shape`` (pixel centres inside the polygon).

    Parameters
    ----------
    roi : ROI
        The region (pixel coordinates).
    shape : (int, int)
        ``(H, W)`` of the height map.

    Returns
    -------
    RoiMask
        The mask and whether the ROI was clipped to the map (with a warning).

    Raises
    ------
    RoiError
        ``roi`` is not an :class:`ROI`, the map shape is invalid, the ROI has zero area or contains no pixel
        centre (empty), or it lies entirely outside the map.
    """
    from skimage.draw import polygon2mask

    if not isinstance(roi, ROI):
        raise RoiError(f"roi must be an ROI, got {type(roi).__name__}")
    if len(shape) != 2 or min(shape) < 1:
        raise RoiError(f"shape must be (H, W) with H, W >= 1, got {shape!r}")
    h, w = int(shape[0]), int(shape[1])
    v = roi.vertices_px
    if roi.area_px <= 0:
        raise RoiError(f"ROI {roi.name!r} is empty: its vertices enclose no area ({v.tolist()})")
    lo, hi = v.min(axis=0), v.max(axis=0)
    if hi[0] < -0.5 or hi[1] < -0.5 or lo[0] > h - 0.5 or lo[1] > w - 0.5:
        raise RoiError(f"ROI {roi.name!r} lies entirely outside the {w}×{h} px map: rows {lo[0]:g}..{hi[0]:g}, "
                       f"cols {lo[1]:g}..{hi[1]:g} px (map rows 0..{h - 1}, cols 0..{w - 1})")
    mask = polygon2mask((h, w), v)
    n = int(np.count_nonzero(mask))
    clipped = bool(lo[0] < -0.5 or lo[1] < -0.5 or hi[0] > h - 0.5 or hi[1] > w - 0.5)
    if n == 0:
        where = "outside the map" if clipped else "between pixel centres"
        raise RoiError(f"ROI {roi.name!r} is empty: no pixel centre lies inside it ({where}); draw it larger")
    warning = ""
    if clipped:
        warning = (f"ROI {roi.name!r} extends beyond the {w}×{h} px map and was clipped to it "
                   f"({n} px kept of about {roi.area_px:.0f} px², {100.0 * min(1.0, n / roi.area_px):.0f} %)")
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    bbox = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))
    return RoiMask(roi=roi, mask=mask, n_pixels=n, clipped=clipped, warning=warning, bbox=bbox)


def rectangle(r0: float, c0: float, r1: float, c1: float, *, pixel_size_mm: float | None = None,
              name: str = "roi") -> ROI:
    """Axis-aligned rectangle between corners ``(r0, c0)`` and ``(r1, c1)``.

    Coordinates are in pixels, or in mm when ``pixel_size_mm`` is given (``row_mm = row * pixel_size_mm``).
    """
    v = np.array([[r0, c0], [r0, c1], [r1, c1], [r1, c0]], dtype=np.float64)
    if pixel_size_mm is not None:
        return ROI.from_mm(v, pixel_size_mm=pixel_size_mm, kind="rectangle", name=name)
    return ROI(v, kind="rectangle", name=name)


_SHAPE_KINDS = {"rectangle": "rectangle", "polygon": "polygon"}


def rois_from_shapes(data, shape_types, *, scale=(1.0, 1.0), names=None) -> list[ROI]:
    """ROIs from a napari Shapes layer's ``data`` / ``shape_type`` / ``scale`` (plain arrays, no napari import).

    Parameters
    ----------
    data : sequence of (N, 2) array_like
        Vertices per shape in the layer's data coordinates (``layer.data``); ``data / scale`` is in pixels when the
        Shapes layer shares the Image layer's ``scale = (pixel_size_mm, pixel_size_mm)``.
    shape_types : sequence of str
        ``layer.shape_type`` ("rectangle", "polygon"; other types raise).
    scale : (float, float)
        ``layer.scale`` (the last two entries are used).
    names : sequence of str, optional
        One name per shape (default ``"roi1"``, ``"roi2"``, ...).

    Raises
    ------
    RoiError
        A shape type other than rectangle/polygon (lists the valid ones), length mismatch, bad scale.
    """
    data, shape_types = list(data), list(shape_types)
    if len(data) != len(shape_types):
        raise RoiError(f"data has {len(data)} shapes but shape_types has {len(shape_types)}")
    s = np.asarray(scale, dtype=np.float64).ravel()[-2:]
    if s.size != 2 or not np.all(np.isfinite(s) & (s > 0)):
        raise RoiError(f"scale must hold two positive numbers, got {scale!r}")
    names = [f"roi{i + 1}" for i in range(len(data))] if names is None else list(names)
    out = []
    for verts, kind, name in zip(data, shape_types, names):
        if kind not in _SHAPE_KINDS:
            raise RoiError(f"shape {name!r} is a {kind!r}; ROIs can be: {', '.join(_SHAPE_KINDS)}")
        v = np.asarray(verts, dtype=np.float64)
        out.append(ROI(v[:, -2:] / s, kind=_SHAPE_KINDS[kind], name=name))
    return out


def read_rois_json(path: str | os.PathLike, *, pixel_size_mm: float | None) -> list[ROI]:
    """Read ROIs from JSON: ``{"rois": [{"name": ..., "kind": ..., "vertices_mm": [[row, col], ...]}]}``.

    Each entry has ``vertices_mm`` (needs ``pixel_size_mm``) or ``vertices_px``; ``kind`` defaults to
    ``"polygon"``. A top-level list of such entries and the ``rois`` list of a measurement report JSON
    (:mod:`napari_skinps.io.report`) are accepted too, so a report's ROIs can be re-applied to another map.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:  # ValueError: invalid JSON or bytes that are not UTF-8
        raise RoiError(f"{path}: cannot read ROI JSON ({exc})") from None
    entries = doc.get("rois") if isinstance(doc, dict) else doc
    if not isinstance(entries, list) or not entries:
        raise RoiError(f"{path}: expected a non-empty list of ROIs under 'rois'")
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise RoiError(f"{path}: ROI #{i + 1} must be an object with 'vertices_mm' or 'vertices_px'")
        name, kind = str(e.get("name", f"roi{i + 1}")), e.get("kind", "polygon")
        try:
            if "vertices_mm" in e:
                if pixel_size_mm is None:
                    raise RoiError(f"{path}: ROI {name!r} is in mm but the map has no pixel size")
                out.append(ROI.from_mm(e["vertices_mm"], pixel_size_mm=pixel_size_mm, kind=kind, name=name))
            elif "vertices_px" in e:
                out.append(ROI(e["vertices_px"], kind=kind, name=name))
            else:
                raise RoiError(f"ROI {name!r} has neither 'vertices_mm' nor 'vertices_px'")
        except (TypeError, ValueError) as exc:
            raise RoiError(f"{path}: {exc}") from None
    return out


def roi_masks(rois, shape: tuple[int, int]) -> tuple[dict[str, np.ndarray], list[str]]:
    """``({name: (H, W) bool mask}, [clipping warnings])`` of several ROIs on a map of ``shape``.

    Raises
    ------
    RoiError
        Two ROIs with the same name (the masks are keyed by name), or any error of :func:`roi_mask`.
    """
    rois = list(rois)
    names = [r.name for r in rois]
    if len(set(names)) != len(names):
        raise RoiError(f"ROI names must be unique, got {names}")
    masks = [roi_mask(r, shape) for r in rois]
    return {m.roi.name: m.mask for m in masks}, [m.warning for m in masks if m.warning]


def parse_roi_spec(spec: str, *, pixel_size_mm: float | None, name: str | None = None) -> list[ROI]:
    """Parse a command-line ROI: ``"[NAME=]rect:r0,c0,r1,c1"`` in mm (row, col of two corners) or a JSON file.

    ``NAME=`` names the rectangle (default ``name``, else the four numbers as written); a JSON file
    (:func:`read_rois_json`) names its own ROIs and holds polygons too.

    Raises
    ------
    RoiError
        Malformed rectangle (says the expected form), mm without a pixel size, unreadable JSON.
    """
    spec = str(spec).strip()
    label, sep, rest = spec.partition("=")
    if sep and rest.strip().lower().startswith("rect:"):
        if not label.strip():
            raise RoiError(f"ROI {spec!r}: the name before '=' is empty; expected NAME=rect:r0,c0,r1,c1")
        name, spec = label.strip(), rest.strip()
    if spec.lower().startswith("rect:"):
        try:
            vals = [float(t) for t in spec[5:].split(",")]
        except ValueError:
            vals = []
        if len(vals) != 4:
            raise RoiError(f"ROI {spec!r}: expected 'rect:r0,c0,r1,c1' (or 'NAME=rect:r0,c0,r1,c1') with four "
                           "numbers in mm, row first")
        if pixel_size_mm is None:
            raise RoiError(f"ROI {spec!r} is in mm but the map has no pixel size; pass --pixel-size-mm")
        return [rectangle(*vals, pixel_size_mm=pixel_size_mm, name=name or spec[5:])]
    if not Path(spec).is_file():
        raise RoiError(f"ROI {spec!r}: neither 'rect:r0,c0,r1,c1' / 'NAME=rect:r0,c0,r1,c1' (mm, row first) nor "
                       "an existing JSON file")
    return read_rois_json(spec, pixel_size_mm=pixel_size_mm)
