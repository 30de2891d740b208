"""What the "Calibration" dock runs off the GUI thread (Qt-free; no napari import either).

Thin wrappers over :mod:`napari_skinps.calibration.workflow` and
:mod:`~napari_skinps.calibration.workflow_stacks`, the steps ``skinps calibrate`` runs as well.

Public objects
--------------
gather           a :meth:`~._calibration_inputs.StackInput.spec` as a :class:`~napari_skinps.calibration.workflow_stacks.StackSource`.
detect_job       the chart's corners in an RGB image.
chart_job        the chart step, and the colour-corrected image to show beside the chart.
chrome_job       light directions from a chrome-sphere input.
matte_job        light intensities from a matte-sphere input.
flat_job         the flat field from a white-target input.
"""

from __future__ import annotations

import numpy as np

from ..calibration.workflow import linear_rgb, locate_chart, run_chart
from ..calibration.workflow_stacks import StackSource, run_flat_field, run_lights

__all__ = ["chart_job", "chrome_job", "detect_job", "flat_job", "gather", "matte_job"]


def gather(spec) -> StackSource:
    """The images a ``(kind, name, data, acquisition, channel, mask)`` spec points at (reads the file if it names one)."""
    kind, name, data, acq, channel, mask = spec
    if kind == "file":
        from ..io.native import load_acquisition

        return StackSource.from_acquisition(load_acquisition(name), name, mask=mask)
    if acq is not None:
        return StackSource.from_acquisition(acq, name, channel=channel, mask=mask)
    return StackSource.from_array(data, name, mask=mask)


def detect_job(image) -> np.ndarray:
    """(4, 2) chart corners (row, col) in ``image`` pixels."""
    return locate_chart(linear_rgb(image)[0])


def chart_job(image, settings, calibration, name: str):
    """``(StepResult, corrected)``: the chart step and the chart image through its CCM (linear sRGB, float32)."""
    res = run_chart(image, settings, calibration, name=name)
    rgb = linear_rgb(image, settings.black_level)[0].astype(np.float64)
    return res, res.result.colour_correction.apply(rgb).astype(np.float32)


def chrome_job(spec, settings, calibration):
    return run_lights(gather(spec), None, settings, calibration)


def matte_job(spec, settings, calibration):
    return run_lights(None, gather(spec), settings, calibration)


def flat_job(spec, settings, calibration):
    return run_flat_field(gather(spec), settings, calibration)
