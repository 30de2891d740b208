"""Pigmentation: melanin and haemoglobin maps from the per-channel PS albedo, on the pixels of the relief.

Modules
-------
::

    density    The albedo the analysis starts from (colour-corrected when possible), its valid pixels, −ln ρ.
    errors     PigmentationError (a ValueError) raised by the modules below.
    layered    The default method "layered": a two-layer Kubelka–Munk skin model inverted per pixel.
    reference  What a result is referred to ("calibrated" / "image median") and what compares across visits.
    spectra    Published melanin and haemoglobin absorption spectra and the rig's LED bands (cited).
    vectors    The chromophore directions: VECTOR_METHODS "ica" (Tsumura et al. 1999/2003), "fixed" (and "layered").
    workflow   PigmentationSettings, run_pigmentation, write_pigmentation: the stage's one run (CLI and dock).

See ``docs/pigmentation.md`` for the method, the units (relative) and where it fails.
"""

from .errors import PigmentationError
from .workflow import PigmentationResult, PigmentationSettings, run_pigmentation, write_pigmentation

__all__ = ["PigmentationError", "PigmentationResult", "PigmentationSettings", "run_pigmentation",
           "write_pigmentation"]
