"""What the "Interreflection correction" dock runs off the GUI thread (Qt-free; no napari import either).

Public objects
--------------
correction_job     correction, before/after profile across the most corrected wrinkle, layer-data tuples.
calibration_job    the segmentation weight w against a reference height map.
correction_layers  layer-data tuples of a correction: corrected height, difference corrected − red (both named
                   by the method, so two methods' results stand side by side) and the profile's line.
change_summary     what a correction changed, in units a reader acts on: area (mm²) changed by more than a
                   threshold, RMS change inside and outside the pixels the method acted on (µm).
CHANGE_THRESHOLD_UM  that threshold: 1 µm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._napari.layers import CHANNEL_KEY, HEIGHT_COLORMAP, KIND_KEY
from ..interreflection.correction import profile_line_across_wrinkle
from ..interreflection.workflow import (CorrectionSettings, WeightReference, calibrate_reconstruction_weight,
                                        run_correction)

__all__ = ["CHANGE_THRESHOLD_UM", "ChangeSummary", "calibration_job", "change_summary", "correction_job",
           "correction_layers", "difference_layer_name", "profile_layer_name"]

#: A pixel counts as changed when |corrected − red| exceeds this (µm): half the PRIMOS 4's 2 µm vertical
#: resolution (thesis §4.6.1), so smaller changes are below what a reference device could confirm.
CHANGE_THRESHOLD_UM = 1.0
#: Width of the drawn profile line, mm (at least 1.5 px).
PROFILE_LINE_WIDTH_MM = 0.1


def difference_layer_name(method: str) -> str:
    return f"difference {method} (corrected − red)"


def profile_layer_name(method: str) -> str:
    return f"profile line ({method})"


@dataclass(frozen=True)
class ChangeSummary:
    """What a correction changed (see :func:`change_summary`)."""

    changed_mm2: float         #: area where |corrected − red| > threshold, mm²
    valid_mm2: float           #: valid (compared) area, mm²
    threshold_um: float
    rms_inside_um: float       #: RMS of corrected − red where the method acted (NaN: it acted nowhere)
    rms_outside_um: float      #: ... on the other valid pixels (NaN: it acted everywhere)
    deepest_um: float          #: most negative change (deepening), µm

    def text(self) -> str:
        def um(v):
            return "–" if not np.isfinite(v) else f"{v:.1f} µm"
        share = 100.0 * self.changed_mm2 / self.valid_mm2 if self.valid_mm2 else 0.0
        return (f"{self.changed_mm2:.1f} mm² ({share:.0f} % of {self.valid_mm2:.0f} mm²) changed by more than "
                f"{self.threshold_um:g} µm; RMS change {um(self.rms_inside_um)} where the method acted, "
                f"{um(self.rms_outside_um)} elsewhere; deepest {um(self.deepest_um)}")


def change_summary(run, threshold_um: float = CHANGE_THRESHOLD_UM) -> ChangeSummary:
    """Area changed by more than ``threshold_um`` and the RMS change in and outside the acted (wrinkle) mask.

    The change is the corrected height minus red's as shown (``height_mm − height_red_mm``: the method's
    difference plus its alignment offset), so an offset the method added everywhere is counted too.
    """
    res = run.result
    ps = float(res.params["pixel_size_mm"])
    change_um = 1000.0 * (np.asarray(res.height_mm, np.float64) - res.diagnostics["height_red_mm"])
    valid = np.isfinite(change_um)
    acted = valid & np.asarray(res.wrinkle_mask, bool)

    def rms(where):
        return float(np.sqrt(np.mean(change_um[where] ** 2))) if where.any() else float("nan")

    return ChangeSummary(changed_mm2=float((np.abs(change_um[valid]) > threshold_um).sum()) * ps * ps,
                         valid_mm2=float(valid.sum()) * ps * ps, threshold_um=float(threshold_um),
                         rms_inside_um=rms(acted), rms_outside_um=rms(valid & ~acted),
                         deepest_um=float(change_um[valid].min()) if valid.any() else float("nan"))


def correction_layers(run, line=None) -> list[tuple]:
    """Layer-data tuples of a :class:`~napari_skinps.interreflection.workflow.CorrectionRun`: the corrected height,
    the difference corrected − red (symmetric limits, 0 = unchanged) and, given ``line`` ((2, 2) pixel ends),
    the profile's line as a Shapes line layer; all named by the method, with the pixel size as scale (mm)."""
    res = run.result
    method = res.params["method"]
    ps = res.params["pixel_size_mm"]
    d = res.difference_mm
    lim = float(np.nanpercentile(np.abs(d), 99.5)) or 1e-6
    base = {"unit": "mm", "pixel_size_mm": ps}
    out = [(res.height_mm, {"name": f"height corrected ({method})", "scale": (ps, ps), "colormap": HEIGHT_COLORMAP,
                            "metadata": {KIND_KEY: "height", CHANNEL_KEY: "corrected", "correction": res.params,
                                         **base}}, "image"),
           (d, {"name": difference_layer_name(method), "scale": (ps, ps), "colormap": "RdBu",
                "contrast_limits": (-lim, lim), "metadata": {KIND_KEY: "height_difference", "method": method,
                                                             **base}}, "image")]
    if line is not None:
        width = max(1.5, PROFILE_LINE_WIDTH_MM / ps)  # px (the layer's data units)
        out.append(([np.asarray(line, np.float64)], {
            "name": profile_layer_name(method), "shape_type": "line", "scale": (ps, ps), "edge_color": "yellow",
            "edge_width": width, "opacity": 1.0, "metadata": {KIND_KEY: "profile_line", "method": method, **base}}, "shapes"))
    return out


def correction_job(reconstruction, settings: CorrectionSettings, labels=None):
    """Correction, before/after profile across the most corrected wrinkle, layers.

    Returns ``(CorrectionRun, HeightProfile, layer_data)``.
    """
    from ..roughness.profiles import sample_profile

    run = run_correction(reconstruction, settings, labels=labels)
    res = run.result
    ps = res.params["pixel_size_mm"]
    red = res.diagnostics["height_red_mm"]
    line = profile_line_across_wrinkle(res.difference_mm, red, pixel_size_mm=ps)
    # after = the corrected height as shown (aligned to red outside the wrinkles)
    prof = sample_profile({"red": red, "corrected": res.height_mm}, line, pixel_size_mm=ps)
    return run, prof, correction_layers(run, line)


def calibration_job(reconstruction, reference: WeightReference, settings: CorrectionSettings, labels=None):
    """The segmentation weight against a reference height → ``(WeightCalibration, Registration)``."""
    return calibrate_reconstruction_weight(reconstruction, reference, settings=settings, labels=labels)
