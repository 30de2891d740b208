"""Image-stack inputs of the "Calibration" dock's sphere and white-target steps (a part of that dock, not a dock).

A :class:`StackInput` is an image-stack layer already in the viewer (lights on the leading axis, e.g. the
``"<name> red"`` layers the plugin's reader adds, or any ``(K, H, W)`` / ``(K, H, W, 3)`` image layer) with an
optional mask Labels layer, or an acquisition file (``.skinps.tif``, UW psmImages ``.txt`` list, DiLiGenT folder)
read by :func:`napari_skinps.io.native.load_acquisition`. A chosen layer wins over the file.
:func:`~._calibration_jobs.gather` turns the choice into arrays; it may read a file and so runs in the dock's
thread worker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from magicgui.widgets import ComboBox, FileEdit

from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY
from ..errors import UsageError

__all__ = ["StackInput"]

_FILTER = "*.skinps.tif *.skinps.tiff *.txt"


class StackInput:
    """A stack-layer choice, a mask-layer choice and a file, for one step of the dock."""

    def __init__(self, dock, what: str):
        self.dock, self.what = dock, what
        self.layer = ComboBox(label=f"{what} (layer)", choices=self._stack_choices, nullable=True, value=None,
                              tooltip="an image stack, lights on the first axis; empty: use the file below")
        self.mask = ComboBox(label=f"{what} mask", choices=self._mask_choices, nullable=True, value=None,
                             tooltip="a Labels layer of the sphere / target; empty: the acquisition's own mask")
        self.file = FileEdit(label=f"{what} (file)", mode="r", filter=_FILTER)
        self.widgets = [self.layer, self.mask, self.file]

    def _stack_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.dock.viewer.layers if type(ly).__name__ == "Image"
                and (ly.ndim == 3 and not ly.rgb or ly.ndim == 4 and ly.rgb)]

    def _mask_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.dock.viewer.layers if type(ly).__name__ == "Labels"]

    def reset_choices(self):
        for box in (self.layer, self.mask):
            box.reset_choices()

    def spec(self):
        """``(kind, name, data, acquisition, channel, mask)``; UsageError when neither a layer nor a file is set."""
        mask = None if self.mask.value is None else np.asarray(self.mask.value.data)
        layer = self.layer.value
        if layer is not None:
            acq = layer.metadata.get(ACQUISITION_KEY)
            channel = layer.metadata.get(CHANNEL_KEY)
            if acq is not None and channel not in acq.available_channels:
                acq = None
            return "layer", layer.name, layer.data, acq, channel, mask
        path = self.file.value
        if path is None or str(path) in ("", ".") or not Path(path).exists():
            raise UsageError(f"{self.what}: choose an image-stack layer or an existing acquisition file "
                             f"(got {str(path)!r})")
        return "file", str(path), None, None, None, mask

    def run(self, job, *args, on_returned, message: str) -> None:
        """``job(spec, *args)`` in the dock's thread worker; a missing input is shown at once as an error."""
        from napari.qt.threading import create_worker

        try:
            spec = self.spec()
        except ValueError as exc:
            self.dock._show_error(str(exc))
            return
        self.dock._start(create_worker(job, spec, *args, _ignore_errors=True), on_returned, message)
