"""Height maps as triangle meshes: grid triangulation, PLY and binary STL writers (Qt-free).

Public objects
--------------
height_to_mesh   grid triangulation of a height map: ``(vertices (N, 3) mm, faces (M, 3))``.
write_ply        PLY (binary little endian or ASCII), optional per-vertex colours, atomically.
write_stl        binary STL with per-face normals, atomically.

Bad input raises :class:`~napari_skinps.io.native.ExportError` (a ``ValueError``), as the X3P writer does.

Mesh frame
----------
The project's frame (docs/ARCHITECTURE.md): ``x = col * px``, ``y = -row * px`` (y up), ``z = height`` in mm.
Triangles are counter-clockwise seen from +z, so face normals of a flat map point +z.

References
----------
.. [1] PLY: G. Turk, "The PLY polygon file format", 1994.
.. [2] STL: 3D Systems, "StereoLithography Interface Specification", 1989 (binary STL: 80-byte header, uint32
       count, 50 bytes per triangle).
"""

from __future__ import annotations

import io as _io
import os
from pathlib import Path

import numpy as np

from .native import ExportError, atomic_write
from .x3p import _apply_mask, _check_height, _check_pixel_size

__all__ = ["height_to_mesh", "write_ply", "write_stl"]


def height_to_mesh(height_mm, *, pixel_size_mm: float, mask=None, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a height map on its pixel grid.

    Each grid cell (2 × 2 neighbouring samples, after taking every ``step``-th row and column) gives up to two
    triangles; a triangle is kept only when its three corners are valid (finite and inside ``mask``), so NaN or
    masked pixels leave holes. Only vertices used by a triangle are returned.

    Coordinates are the project's frame in mm: ``x = col * pixel_size_mm``, ``y = -row * pixel_size_mm`` (y up,
    row/col of the full-resolution map), ``z = height_mm``. Triangles are counter-clockwise seen from +z (normals
    of a flat map point +z).

    Returns
    -------
    vertices : (N, 3) float64, mm
    faces : (M, 3) int64 indices into ``vertices``
    """
    h = _apply_mask(_check_height(height_mm), mask)
    px = _check_pixel_size(pixel_size_mm)
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ExportError(f"step must be a positive integer, got {step!r}")
    rows = np.arange(0, h.shape[0], step)
    cols = np.arange(0, h.shape[1], step)
    hs = h[np.ix_(rows, cols)]
    hh, ww = hs.shape
    valid = np.isfinite(hs)
    idx = np.arange(hh * ww).reshape(hh, ww)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()   # (r, c), (r, c+1)
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()     # (r+1, c), (r+1, c+1)
    v = valid.ravel()
    tri1 = np.stack([a, c, b], axis=1)[v[a] & v[c] & v[b]]
    tri2 = np.stack([b, c, d], axis=1)[v[b] & v[c] & v[d]]
    faces = np.concatenate([tri1, tri2]).astype(np.int64) if (tri1.size or tri2.size) else np.empty((0, 3), np.int64)
    used = np.zeros(hh * ww, dtype=bool)
    used[faces.ravel()] = True
    remap = np.full(hh * ww, -1, dtype=np.int64)
    remap[used] = np.arange(int(used.sum()))
    faces = remap[faces]
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    vertices = np.stack([cc.ravel() * px, -rr.ravel() * px, hs.ravel()], axis=1)[used]
    return vertices, faces


def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ExportError(f"vertices must be (N, 3), got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ExportError("vertices contain NaN or inf")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ExportError(f"faces must be (M, 3) vertex indices, got shape {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ExportError(f"faces must be integer indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ExportError(f"faces index vertices 0..{len(v) - 1}, got indices {f.min()}..{f.max()}")
    if f.size and f.max() > np.iinfo(np.int32).max:
        raise ExportError("more than 2**31 vertices are not supported")
    return v, f


def _check_colors(colors, n: int) -> np.ndarray | None:
    if colors is None:
        return None
    col = np.asarray(colors)
    if col.ndim != 2 or col.shape[0] != n or col.shape[1] not in (3, 4):
        raise ExportError(f"colors must be (N, 3) or (N, 4) for {n} vertices, got shape {col.shape}")
    if np.issubdtype(col.dtype, np.floating):
        if not np.isfinite(col).all() or col.min() < 0 or col.max() > 1:
            raise ExportError("float colors must lie in [0, 1] (or pass uint8 0..255)")
        col = np.round(col * 255)
    elif col.dtype != np.uint8 and (col.min() < 0 or col.max() > 255):
        raise ExportError("integer colors must lie in 0..255")
    return col.astype(np.uint8)


def write_ply(path: str | os.PathLike, vertices, faces, *, colors=None, binary: bool = True,
              overwrite: bool = False) -> Path:
    """Write a triangle mesh as PLY (float32 x y z, optional uchar red green blue [alpha], int vertex_indices).

    ``colors``: (N, 3|4) uint8, or float in [0, 1]. ``binary``: little endian (default) or ASCII. Atomic; an
    existing file is replaced only with ``overwrite=True``.
    """
    v, f = _check_mesh(vertices, faces)
    col = _check_colors(colors, len(v))
    vfields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if col is not None:
        vfields += [(name, "u1") for name in ("red", "green", "blue", "alpha")[: col.shape[1]]]
    vrec = np.empty(len(v), dtype=vfields)
    for i, name in enumerate("xyz"):
        vrec[name] = v[:, i]
    if col is not None:
        for i, (name, _) in enumerate(vfields[3:]):
            vrec[name] = col[:, i]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              "comment napari-skinps mesh, mm, x = col*px, y = -row*px, z = height", f"element vertex {len(v)}"]
    header += [f"property {'float' if t == '<f4' else 'uchar'} {name}" for name, t in vfields]
    header += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    head = ("\n".join(header) + "\n").encode("ascii")
    with atomic_write(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(head)
            if binary:
                frec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
                frec["n"] = 3
                frec["i"] = f
                fh.write(vrec.tobytes())
                fh.write(frec.tobytes())
            else:
                buf = _io.StringIO()
                vfmt = ["%.9g"] * 3 + ["%d"] * (len(vfields) - 3)
                np.savetxt(buf, np.column_stack([v.astype(np.float32)] + ([col] if col is not None else [])),
                           fmt=vfmt)
                np.savetxt(buf, np.column_stack([np.full(len(f), 3), f]), fmt="%d")
                fh.write(buf.getvalue().encode("ascii"))
    return Path(path)


def _face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)  # degenerate triangle -> 0 normal


def write_stl(path: str | os.PathLike, vertices, faces, *, overwrite: bool = False) -> Path:
    """Write a triangle mesh as binary STL with per-face unit normals (right-hand rule on the vertex order).

    STL has no unit; values are the vertices' (mm for :func:`height_to_mesh`). Atomic; an existing file is
    replaced only with ``overwrite=True``.
    """
    v, f = _check_mesh(vertices, faces)
    rec = np.zeros(len(f), dtype=[("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["normal"] = _face_normals(v, f)
    rec["v"] = v[f]
    header = b"napari-skinps binary STL, mm".ljust(80, b" ")
    with atomic_write(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(np.uint32(len(f)).astype("<u4").tobytes())
            fh.write(rec.tobytes())
    return Path(path)
