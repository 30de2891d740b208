"""The lights rows of the "Calibration" dock: directions from a chrome sphere, relative intensities from a matte
sphere (a part of that dock, not a dock).

Each button runs :func:`~napari_skinps.calibration.workflow_stacks.run_lights` (as ``skinps calibrate lights``)
in the dock's thread worker, through :mod:`._calibration_jobs`. Inputs are :class:`~._calibration_inputs.StackInput`
s (a stack layer with a mask layer, or a file). After the chrome sphere, the fitted circle ("chrome sphere
circle", a Shapes ellipse) and the highlights ("chrome highlights", Points, one per light) are drawn over the
input in its scale (mm when it has a pixel size), and the directions are listed in a table (x, y, z, slant,
azimuth).
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import Label, PushButton, Table

from ..calibration.workflow_stacks import LightsSettings
from ._calibration_inputs import StackInput
from ._calibration_jobs import chrome_job, matte_job

__all__ = ["CIRCLE_LAYER", "HIGHLIGHTS_LAYER", "LightSteps", "direction_rows"]

CIRCLE_LAYER, HIGHLIGHTS_LAYER = "chrome sphere circle", "chrome highlights"
DIRECTION_COLUMNS = ("x", "y", "z", "slant (°)", "azimuth (°)")


def direction_rows(dirs) -> list[list[str]]:
    """Table rows of unit light directions: x, y, z, slant from the view axis and azimuth from x (counter-clockwise
    seen from the camera, y up), degrees."""
    d = np.asarray(dirs, dtype=np.float64)
    slant = np.degrees(np.arccos(np.clip(d[:, 2], -1, 1)))
    azimuth = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360
    return [[f"{x:+.3f}", f"{y:+.3f}", f"{z:+.3f}", f"{s:.1f}", f"{a:.1f}"]
            for (x, y, z), s, a in zip(d, slant, azimuth)]


class LightSteps:
    """Chrome- and matte-sphere widgets of a :class:`~.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        self.chrome = StackInput(dock, "chrome sphere")
        self.chrome_button = PushButton(text="5a. Light directions from the chrome sphere")
        self.matte = StackInput(dock, "matte sphere")
        self.matte_button = PushButton(text="5b. Light intensities from the matte sphere")
        self.result = Label(value="")
        self.result.native.setWordWrap(True)
        self.directions = Table(value={"data": [], "index": [], "columns": list(DIRECTION_COLUMNS)}, visible=False)
        self.buttons = (self.chrome_button, self.matte_button)
        self.widgets = [*self.chrome.widgets, self.chrome_button, *self.matte.widgets, self.matte_button,
                        self.result, self.directions]
        self.chrome_button.changed.connect(self.lights)
        self.matte_button.changed.connect(self.intensities)

    def reset_choices(self):
        self.chrome.reset_choices()
        self.matte.reset_choices()

    def lights(self, *_):
        """Light directions from the chrome sphere (thread worker); they replace older intensities."""
        self.chrome.run(chrome_job, LightsSettings(), self.dock.calibration, on_returned=self._on_chrome,
                        message="finding the highlights on the chrome sphere…")

    def _on_chrome(self, res):
        self.dock.store(res, self.result, "light directions measured: check the circle and highlights drawn")
        lc = res.result[0]
        dirs = lc.light_dirs
        self.directions.value = {"data": direction_rows(dirs), "index": [f"light {i}" for i in range(len(dirs))],
                                 "columns": list(DIRECTION_COLUMNS)}
        self.directions.visible = True
        self.directions.native.resizeColumnsToContents()
        self.directions.native.setMinimumHeight(min(60 + 24 * len(dirs), 320))
        self._draw_sphere(lc)

    def _draw_sphere(self, lc) -> None:
        """The fitted circle and the highlights over the chosen input layer (its scale and translation)."""
        viewer, ref = self.dock.viewer, self.chrome.layer.value
        scale = tuple(ref.scale[-2:]) if ref is not None else (1.0, 1.0)
        translate = tuple(ref.translate[-2:]) if ref is not None else (0.0, 0.0)
        units = tuple(ref.units[-2:]) if ref is not None else ("pixel", "pixel")  # napari drops mixed units
        (r, c), rad = lc.sphere.centre_rc, lc.sphere.radius_px
        box = np.array([[r - rad, c - rad], [r - rad, c + rad], [r + rad, c + rad], [r + rad, c - rad]])
        common = {"scale": scale, "translate": translate, "units": units}
        width = max(rad / 60, 1.0)
        for name, add, data, style in (
                (CIRCLE_LAYER, viewer.add_shapes, [box], {"shape_type": "ellipse", "edge_color": "cyan",
                                                          "face_color": "transparent", "edge_width": width}),
                (HIGHLIGHTS_LAYER, viewer.add_points, np.asarray(lc.highlights_rc, dtype=np.float64),
                 {"size": max(rad / 12, 3.0), "face_color": "transparent", "border_color": "magenta",
                  "text": {"string": [str(i) for i in range(len(lc.highlights_rc))], "color": "magenta"}})):
            if name in viewer.layers:
                viewer.layers.remove(name)  # redrawn: another input may have another scale or count
            add(data, name=name, **common, **style)

    def intensities(self, *_):
        """Relative light intensities from the matte sphere with the measured directions (thread worker)."""
        self.matte.run(matte_job, LightsSettings(), self.dock.calibration,
                       on_returned=lambda res: self.dock.store(res, self.result, "light intensities measured"),
                       message="fitting the light intensities on the matte sphere…")
