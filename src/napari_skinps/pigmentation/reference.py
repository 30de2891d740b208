"""What a pigmentation result's values are referred to, and which statistics compare across acquisitions.

The layered model's per-channel albedo gain is a density offset q (:mod:`.layered`). With a ColorChecker
calibration applied the albedo is the chart's linear-sRGB reflectance, the gain is 1 and q = 0: nothing is pinned
(``"calibrated"``) and the maps of different acquisitions are on one scale. Without one, q is set so that the
image's median maps are the reference skin (``"image median"``): the whole-map mean is then the reference by
construction, and a change of overall pigmentation between visits reads as no change. The linear methods are
never pinned; uncalibrated, their zero (albedo 1) moves with any per-channel gain (``"uncalibrated"``).
docs/pigmentation.md "Units and what compares across visits".

Public objects
--------------
REFERENCES             the three references.
choose_reference       the reference of an analysis of an :class:`~.density.AlbedoInput`.
comparable_statistics  per chromophore, the statistics that compare across acquisitions for a reference.
"""

from __future__ import annotations

import numpy as np

__all__ = ["REFERENCES", "choose_reference", "comparable_statistics"]

#: ``"calibrated"``: a colour-calibrated reflectance albedo (layered: q = 0; linear: the zero is albedo 1);
#: ``"image median"``: layered, uncalibrated, the median pinned at the reference skin; ``"uncalibrated"``: linear
#: methods without a calibration.
REFERENCES = ("calibrated", "image median", "uncalibrated")


def choose_reference(method: str, inp, notes: list) -> str:
    """The :data:`REFERENCES` entry for ``method`` on ``inp`` (an AlbedoInput); a colour-corrected albedo that
    cannot be a reflectance (a channel's median ≥ 1: the chart was not fitted in the albedo's units) counts as
    uncalibrated, with a note appended to ``notes``."""
    uncalibrated = "image median" if method == "layered" else "uncalibrated"
    if not inp.colour_corrected:
        return uncalibrated
    median = np.median(inp.albedo[inp.mask], axis=0)
    if not (median < 1).all():
        notes.append("the colour-corrected albedo is not a reflectance (median red, green, blue "
                     + ", ".join(f"{v:.3g}" for v in median) + " ≥ 1: the ColorChecker photograph was not in the "
                     f"albedo's units); reference {uncalibrated!r}: means do not compare across acquisitions")
        return uncalibrated
    return "calibrated"


def comparable_statistics(method: str, reference: str, fixed_thresholds=(), *,
                          chromophores=("melanin", "haemoglobin"),
                          statistics=("mean", "sd", "relative_variation", "area_above_threshold",
                                      "threshold")) -> dict:
    """Per chromophore, the statistics rows that compare across acquisitions (visits, subjects of one rig).

    Always ``"sd"`` (a spread does not move with an offset of the values). ``"area_above_threshold"`` when its
    threshold moves with the values: the whole map's mean + k·SD, or, pinned at the image median, any threshold
    (it is then relative to the median); a fixed threshold (``fixed_thresholds``: the chromophores given one) on a
    linear method's uncalibrated maps is not. ``"mean"``, ``"relative_variation"`` (SD/mean) and ``"threshold"``
    only ``"calibrated"`` with a fixed scale: ``"layered"`` (the model's volume fractions) and ``"fixed"`` (the
    published directions), not ``"ica"``, whose directions, hence units, are each image's own. Differences between
    ROIs of one result (ROI contrast) compare in every case.

    Returns
    -------
    dict
        ``{chromophore: tuple of str}`` in ``statistics`` order.
    """
    levels = reference == "calibrated" and method in ("layered", "fixed")
    out = {}
    for chrom in chromophores:
        ok = set(statistics) if levels else {"sd"}
        if chrom not in set(fixed_thresholds) or reference == "image median":
            ok.add("area_above_threshold")
        out[chrom] = tuple(s for s in statistics if s in ok)
    return out
