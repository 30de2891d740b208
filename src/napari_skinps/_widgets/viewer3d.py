"""A separate pyvista window showing a height map as a coloured 3D surface.

Public objects
--------------
height_mesh      pyvista PolyData of a height map (x right, y up, z toward the camera), NaN pixels left out.
open_3d_view     a pyvistaqt ``BackgroundPlotter`` showing it.
Viewer3DWindows  keeps the open windows and closes them when the napari window (or the dock) closes.

pyvista and pyvistaqt are imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

import numpy as np
from qtpy.QtCore import QEvent, QObject

from .._napari.layers import LayerError, height_surface

__all__ = ["Viewer3DWindows", "height_mesh", "open_3d_view"]


def height_mesh(height: np.ndarray, *, pixel_size_mm: float | None = None, colors: np.ndarray | None = None,
                z_exaggeration: float = 1.0, max_vertices: int = 250_000):
    """Triangle mesh of a height map in the camera frame.

    Parameters
    ----------
    height : (H, W) ndarray
        Height (mm with ``pixel_size_mm``, else pixels), NaN where unknown.
    pixel_size_mm : float, optional
    colors : (H, W, 3) ndarray, optional
        RGB in [0, 1] (e.g. the albedo), stored as the point array ``"rgb"`` (uint8).
    z_exaggeration : float
    max_vertices : int
        The pixel grid is subsampled to stay below this many points.

    Returns
    -------
    pyvista.PolyData
        Points ``(col · px, -row · px, z · z_exaggeration)`` (x right, y up, z toward the camera), the point
        array ``"height"`` (unexaggerated) and, with ``colors``, ``"rgb"``.
    """
    import pyvista as pv

    vertices, faces, _, vcolors, _ = height_surface(height, pixel_size_mm=pixel_size_mm, colors=colors,
                                                    max_vertices=max_vertices, z_exaggeration=z_exaggeration)
    if len(faces) == 0:
        raise LayerError("height map has no 2×2 block of finite pixels to draw")
    points = np.column_stack([vertices[:, 2], -vertices[:, 1], vertices[:, 0]])
    cells = np.column_stack([np.full(len(faces), 3, dtype=np.int64), faces]).ravel()
    mesh = pv.PolyData(points, cells)
    mesh.point_data["height"] = vertices[:, 0] / float(z_exaggeration)
    if vcolors is not None:
        mesh.point_data["rgb"] = np.round(vcolors * 255).astype(np.uint8)
    return mesh


def open_3d_view(height: np.ndarray, *, pixel_size_mm: float | None = None, colors: np.ndarray | None = None,
                 z_exaggeration: float = 1.0, title: str = "napari-skinps 3D view", unit: str = "mm",
                 show: bool = True):
    """Open a pyvistaqt ``BackgroundPlotter`` window with the height map as a surface.

    The surface is coloured by ``colors`` (RGB albedo) when given, else by height. Returns the plotter; close
    it with ``plotter.close()``.
    """
    from pyvistaqt import BackgroundPlotter

    mesh = height_mesh(height, pixel_size_mm=pixel_size_mm, colors=colors, z_exaggeration=z_exaggeration)
    plotter = BackgroundPlotter(title=title, show=show, toolbar=False, menu_bar=False, editor=False,
                                update_app_icon=False, allow_quit_keypress=True)
    if "rgb" in mesh.point_data:
        plotter.add_mesh(mesh, scalars="rgb", rgb=True, smooth_shading=True)
    else:
        plotter.add_mesh(mesh, scalars="height", cmap="viridis", smooth_shading=True,
                         scalar_bar_args={"title": f"height ({unit})"})
    if z_exaggeration != 1:
        plotter.add_text(f"height × {z_exaggeration:g}", font_size=10)
    plotter.view_isometric()
    return plotter


class Viewer3DWindows(QObject):
    """The 3D windows opened from one dock; closes them all when a watched window closes.

    Call :meth:`watch` with the napari main window (``dock.window()``); :meth:`close_all` also runs when
    this object's owner is destroyed if you connect ``owner.destroyed`` to it.
    """

    def __init__(self):
        super().__init__()
        self.plotters: list = []
        self._watched: list = []

    def add(self, plotter) -> None:
        self.plotters.append(plotter)
        plotter.app_window.signal_close.connect(lambda p=plotter: self._forget(p))

    def _forget(self, plotter) -> None:
        if plotter in self.plotters:
            self.plotters.remove(plotter)

    def watch(self, window) -> None:
        if window is not None and window not in self._watched:
            window.installEventFilter(self)
            self._watched.append(window)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt API)
        if event.type() == QEvent.Type.Close:
            self.close_all()
        return False

    def close_all(self, *_) -> None:
        for plotter in list(self.plotters):
            plotter.close()
        self.plotters.clear()
        for window in self._watched:
            try:
                window.removeEventFilter(self)
            except RuntimeError:  # already deleted
                pass
        self._watched.clear()
