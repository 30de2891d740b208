"""The pixel-size rows of the "Calibration" dock: a ruler (two points) or a checkerboard (a part of that dock).

Thin views over :func:`~napari_skinps.calibration.scale.pixel_size_from_ruler` and
:func:`~napari_skinps.calibration.scale.pixel_size_from_checkerboard` (OpenCV; in the dock's thread worker).
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, FloatSpinBox, Label, PushButton, SpinBox

from ._coords import to_pixels

__all__ = ["RULER_LAYER", "ScaleSteps"]

RULER_LAYER = "ruler"


def _checkerboard_job(image, pattern, square_mm):
    from ..calibration.scale import pixel_size_from_checkerboard

    return pixel_size_from_checkerboard(image, pattern, square_mm)


class ScaleSteps:
    """Ruler and checkerboard widgets of a :class:`~._widgets.calibration.CalibrationWidget`."""

    def __init__(self, dock):
        self.dock = dock
        self.ruler_mm = FloatSpinBox(label="ruler distance (mm)", value=10.0, min=0.001, max=1e4, step=1.0)
        self.ruler_button = PushButton(text=f"7a. Pixel size from the 2 '{RULER_LAYER}' points")
        self.board = ComboBox(label="checkerboard image", choices=self._image_choices, nullable=True, value=None)
        self.cols = SpinBox(label="inner corners per row", value=9, min=2, max=100)
        self.rows = SpinBox(label="inner corners per column", value=6, min=2, max=100)
        self.square_mm = FloatSpinBox(label="square side (mm)", value=2.0, min=0.001, max=1e3, step=0.1)
        self.board_button = PushButton(text="7b. Pixel size from the checkerboard")
        self.result = Label(value="")
        self.result.native.setWordWrap(True)
        self.buttons = (self.board_button,)
        self.widgets = [self.ruler_mm, self.ruler_button, self.board, self.cols, self.rows, self.square_mm,
                        self.board_button, self.result]
        self.ruler_button.changed.connect(self.ruler)
        self.board_button.changed.connect(self.checkerboard)

    def _image_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.dock.viewer.layers if type(ly).__name__ == "Image"
                and ly.ndim - int(ly.rgb) == 2]

    def reset_choices(self):
        self.board.reset_choices()

    def _store(self, ps, source):
        self.dock.calibration = self.dock.calibration.updated("scale", {**source, **ps.source}, pixel_scale=ps)
        extra = f", spread {100 * ps.spread:.2f} %, anisotropy {100 * ps.anisotropy:+.2f} %" if ps.spread else ""
        self.result.value = f"pixel size {ps.pixel_size_mm:.5g} mm ({ps.method}{extra})"
        self.dock.status.value = "pixel size measured"
        self.dock.error.value = ""

    def ruler(self, *_):
        """Pixel size from two points of the "ruler" Points layer (in the chart image's pixels) and their distance."""
        from ..calibration.scale import pixel_size_from_ruler

        viewer, ref = self.dock.viewer, self.board.value or self.dock.image.value
        layer = viewer.layers[RULER_LAYER] if RULER_LAYER in viewer.layers else None
        if layer is None or len(layer.data) != 2 or ref is None:
            n = "no" if layer is None else len(layer.data)
            self.dock._show_error(f"add a Points layer named '{RULER_LAYER}' with two points on the ruler over an "
                                  f"image layer (it has {n} points)")
            return
        p = to_pixels(layer.data, layer, ref)
        try:
            ps = pixel_size_from_ruler(p[0], p[1], self.ruler_mm.value)
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        self._store(ps, {"from": f"ruler on {ref.name}"})

    def checkerboard(self, *_):
        """Pixel size from the checkerboard image layer (thread worker)."""
        from napari.qt.threading import create_worker

        layer = self.board.value
        if layer is None:
            self.dock._show_error("choose the checkerboard image layer")
            return
        pattern, square = (self.cols.value, self.rows.value), self.square_mm.value
        worker = create_worker(_checkerboard_job, np.asarray(layer.data), pattern, square, _ignore_errors=True)
        self.dock._start(worker, lambda ps: self._store(ps, {"from": layer.name}), "finding the checkerboard…")
