"""What the "Interreflection correction" dock runs off the GUI thread (Qt-free; no napari import either).

Public objects
--------------
correction_job     correction, before/after profile across the most corrected wrinkle, layer-data tuples.
calibration_job    the segmentation weight w against a reference height map.
correction_layers  layer-data tuples of a correction: corrected height and difference corrected − red.
"""

from __future__ import annotations

import numpy as np

from .._napari.layers import CHANNEL_KEY, HEIGHT_COLORMAP, KIND_KEY
from ..interreflection.correction import profile_line_across_wrinkle
from ..interreflection.workflow import (CorrectionSettings, WeightReference, calibrate_reconstruction_weight,
                                        run_correction)

__all__ = ["calibration_job", "correction_job", "correction_layers"]


def correction_layers(run) -> list[tuple]:
    """Layer-data tuples of a :class:`~napari_skinps.interreflection.workflow.CorrectionRun`: the corrected height
    and the difference corrected − red (symmetric limits, 0 = unchanged)."""
    res = run.result
    ps = res.params["pixel_size_mm"]
    d = res.difference_mm
    lim = float(np.nanpercentile(np.abs(d), 99.5)) or 1e-6
    base = {"unit": "mm", "pixel_size_mm": ps}
    return [(res.height_mm, {"name": f"height corrected ({res.params['method']})", "scale": (ps, ps),
                             "colormap": HEIGHT_COLORMAP,
                             "metadata": {KIND_KEY: "height", CHANNEL_KEY: "corrected", "correction": res.params,
                                          **base}}, "image"),
            (d, {"name": "difference (corrected − red)", "scale": (ps, ps), "colormap": "RdBu",
                 "contrast_limits": (-lim, lim), "metadata": {KIND_KEY: "height_difference", **base}}, "image")]


def correction_job(reconstruction, settings: CorrectionSettings, labels=None):
    """Correction, before/after profile across the most corrected wrinkle, layers.

    Returns ``(CorrectionRun, HeightProfile, layer_data)``.
    """
    from ..roughness.profiles import sample_profile

    run = run_correction(reconstruction, settings, labels=labels)
    res = run.result
    ps = res.params["pixel_size_mm"]
    red = res.diagnostics["height_red_mm"]  # after = red + the difference (0 where nothing changed)
    line = profile_line_across_wrinkle(res.difference_mm, red, pixel_size_mm=ps)
    prof = sample_profile({"red": red, "corrected": red + res.difference_mm}, line, pixel_size_mm=ps)
    return run, prof, correction_layers(run)


def calibration_job(reconstruction, reference: WeightReference, settings: CorrectionSettings, labels=None):
    """The segmentation weight against a reference → ``(WeightCalibration, Registration)``."""
    return calibrate_reconstruction_weight(reconstruction, reference, settings=settings, labels=labels)
