"""The pixel-size rows of the "Calibration" dock: a ruler (two points) or a checkerboard (a part of that dock).

Both are :func:`~napari_skinps.calibration.workflow.run_scale` (as ``skinps calibrate scale``); the
checkerboard (OpenCV) runs in the dock's thread worker.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, FloatSpinBox, Label, PushButton, SpinBox

from ..calibration.workflow import ScaleSettings, run_scale
from ._coords import to_pixels

__all__ = ["RULER_LAYER", "ScaleSteps"]

RULER_LAYER = "ruler"


class ScaleSteps:
    """Ruler and checkerboard widgets of a :class:`~.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        d = ScaleSettings()
        self.ruler_mm = FloatSpinBox(label="ruler distance (mm)", value=d.distance_mm, min=0.001, max=1e4, step=1.0)
        self.ruler_button = PushButton(text=f"7a. Pixel size from the 2 '{RULER_LAYER}' points")
        self.board = ComboBox(label="checkerboard image", choices=self._image_choices, nullable=True, value=None)
        self.cols = SpinBox(label="inner corners per row", value=d.pattern[0], min=2, max=100)
        self.rows = SpinBox(label="inner corners per column", value=d.pattern[1], min=2, max=100)
        self.square_mm = FloatSpinBox(label="square side (mm)", value=d.square_mm, min=0.001, max=1e3, step=0.1)
        self.board_button = PushButton(text="7b. Pixel size from the checkerboard")
        self.result = Label(value="")
        self.result.native.setWordWrap(True)
        self.buttons = (self.ruler_button, self.board_button)
        self.widgets = [self.ruler_mm, self.ruler_button, self.board, self.cols, self.rows, self.square_mm,
                        self.board_button, self.result]
        self.ruler_button.changed.connect(self.ruler)
        self.board_button.changed.connect(self.checkerboard)

    def _image_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.dock.viewer.layers if type(ly).__name__ == "Image"
                and ly.ndim - int(ly.rgb) == 2]

    def reset_choices(self):
        self.board.reset_choices()

    def _store(self, res):
        self.dock.store(res, self.result, "pixel size measured")

    def ruler(self, *_):
        """Pixel size from two points of the "ruler" Points layer (in the chart image's pixels) and their distance."""
        viewer, ref = self.dock.viewer, self.board.value or self.dock.image.value
        layer = viewer.layers[RULER_LAYER] if RULER_LAYER in viewer.layers else None
        if layer is None or len(layer.data) != 2 or ref is None:
            n = "no" if layer is None else len(layer.data)
            self.dock._show_error(f"add a Points layer named '{RULER_LAYER}' with two points on the ruler over an "
                                  f"image layer (it has {n} points)")
            return
        p = to_pixels(layer.data, layer, ref)
        settings = ScaleSettings(method="ruler", ruler_rc=(tuple(p[0]), tuple(p[1])), distance_mm=self.ruler_mm.value)
        try:
            res = run_scale(None, settings, self.dock.calibration, name=f"ruler on {ref.name}")
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        self._store(res)

    def checkerboard(self, *_):
        """Pixel size from the checkerboard image layer (thread worker)."""
        from napari.qt.threading import create_worker

        layer = self.board.value
        if layer is None:
            self.dock._show_error("choose the checkerboard image layer")
            return
        settings = ScaleSettings(method="checkerboard", pattern=(self.cols.value, self.rows.value),
                                 square_mm=self.square_mm.value)
        worker = create_worker(run_scale, np.asarray(layer.data), settings, self.dock.calibration, name=layer.name,
                               _ignore_errors=True)
        self.dock._start(worker, self._store, "finding the checkerboard…")
