"""The 3D views of a height map: a separate PyVista window, and the Surface layer in napari's own 3D mode.

Public objects
--------------
height_mesh      pyvista PolyData of a height map (x right, y up, z toward the camera), NaN pixels left out.
open_3d_view     a pyvistaqt ``BackgroundPlotter`` showing it, with axes and bounds labelled in mm.
Viewer3DWindows  keeps the open windows and closes them when the napari window (or the dock) closes.
Surface3D        shows a dock's Surface layers while napari is in 3D and takes them out in 2D.

pyvista and pyvistaqt are imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

import numpy as np
from qtpy.QtCore import QEvent, QObject

from .._napari.layers import KIND_KEY, LayerError, height_surface
from ._layer_update import add_or_update_layers
from ._worker import disconnect_quietly

__all__ = ["Surface3D", "Viewer3DWindows", "height_mesh", "open_3d_view"]

#: camera angles of napari's 3D view when the Surface first appears: tilted so the relief shows.
TILTED_VIEW = (-30.0, 25.0, 0.0)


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

    The surface is coloured by ``colors`` (RGB albedo) when given, else by height. An orientation widget
    (x right, y up, z toward the camera) and the bounding box with ticks labelled in ``unit`` (the z axis
    titled with the exaggeration) give the scale. Returns the plotter; close it with ``plotter.close()``.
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
    z_title = f"z ({unit}) × {z_exaggeration:g}" if z_exaggeration != 1 else f"z ({unit})"
    plotter.show_bounds(xtitle=f"x ({unit})", ytitle=f"y ({unit})", ztitle=z_title, grid=False,
                        location="outer", ticks="outside", fmt="%.3g")
    plotter.add_axes(xlabel="x", ylabel="y", zlabel="z")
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


class Surface3D:
    """The Surface layers of one dock, in the viewer only while it displays 3D.

    napari aligns the Surface's z axis with the light axis of the acquisition stacks, so in 2D a Surface would
    stretch the light slider (and draw only a contour of the mesh). :meth:`set` stores a Surface tuple per
    owner; switching to 3D adds them (visible, the camera tilted if the user had not turned it) and hides the
    plugin's other layers, which would be drawn as flat planes through the relief; switching back to 2D takes
    the Surfaces out and shows the hidden layers again.
    """

    def __init__(self, viewer):
        self.viewer = viewer
        self._surfaces: dict = {}  # owner -> layer-data tuple
        self._added: list = []  # Surface layers this object put in the viewer
        self._hidden: list = []  # layers it hid on entering 3D
        viewer.dims.events.ndisplay.connect(self._on_ndisplay)

    def set(self, surface, owner=None) -> None:
        """Keep ``surface`` (a ``"surface"`` layer-data tuple) for ``owner``; shown now if in 3D."""
        self._surfaces[owner] = surface
        if self.viewer.dims.ndisplay == 3:
            self._show()

    @property
    def layers(self) -> list:
        """The Surface layers in the viewer now (empty in 2D)."""
        return [ly for ly in self._added if ly in self.viewer.layers]

    def _on_ndisplay(self, event=None) -> None:
        if self.viewer.dims.ndisplay == 3:
            self._show()
        else:
            self._hide()

    def _show(self) -> None:
        if not self._surfaces:
            return
        first = not self.layers
        for owner, surface in self._surfaces.items():
            for layer in add_or_update_layers(self.viewer, [surface], owner=owner):
                layer.visible = True
                if layer not in self._added:
                    self._added.append(layer)
        for layer in self.viewer.layers:  # planes of the 2D layers would cut through the relief
            if layer.visible and layer not in self._added and layer.metadata.get(KIND_KEY) is not None:
                layer.visible = False
                self._hidden.append(layer)
        if first:
            camera = getattr(self.viewer, "scene", self.viewer).camera  # napari ≥ 0.9: viewer.scene.camera
            untouched = tuple(camera.angles) == (0.0, 0.0, 0.0)
            self.viewer.reset_view(reset_camera_angle=False)  # frame the relief, keep a turned camera
            if untouched:
                camera.angles = TILTED_VIEW
                camera.zoom *= 0.8  # the tilted patch's corners stay in the canvas

    def _hide(self) -> None:
        for layer in self.layers:
            self.viewer.layers.remove(layer)
        self._added.clear()
        for layer in self._hidden:
            if layer in self.viewer.layers:
                layer.visible = True
        self._hidden.clear()

    def close(self) -> None:
        """Stop following the viewer's 2D / 3D switch."""
        disconnect_quietly(self.viewer.dims.events.ndisplay, self._on_ndisplay)
