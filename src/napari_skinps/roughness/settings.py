"""How a height map is measured: the settings of :func:`napari_skinps.roughness.measurement.measure` and its error.

Public objects
--------------
MeasurementSettings   frozen record: form removal, λs / λc cut-offs (mm), segmentation method + parameters,
                      parameter families, fractal methods, wrinkle-to-ROI membership rule.
DEFAULT_CUTOFF_MM     the λc default, 8 mm (ISO 4288 Table 1 for skin's Ra of 10-80 µm).
FORM_CHOICES          ``"none"``, ``"plane"``, ``"polynomial"`` (F-operator, :func:`napari_skinps.roughness.filters.remove_form`).
SEGMENTATION_CHOICES  the names of :data:`napari_skinps.wrinkles.segmentation.SEGMENTATION_METHODS`, and ``"none"``.
MeasurementError      raised for invalid inputs (a ``ValueError``).
opt_positive          a positive number of mm or None (the check of every length here and in ``measure``).

The CLI's argparse choices and the dock's combos are these tuples and registries; their defaults are the
dataclass defaults.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

from ..errors import SkinpsError
from ..wrinkles.membership import MEMBERSHIP_RULES
from .areal import AREAL_FAMILIES
from .fractal import FRACTAL_METHODS

__all__ = ["DEFAULT_CUTOFF_MM", "FORM_CHOICES", "SEGMENTATION_CHOICES", "MeasurementError", "MeasurementSettings",
           "opt_positive"]

#: λc default (mm): ISO 4288:1996 Table 1, non-periodic profiles with 10 µm < Ra ≤ 80 µm, as skin's microrelief.
DEFAULT_CUTOFF_MM = 8.0

#: F-operator choices; ``"none"`` keeps the heights as they are.
FORM_CHOICES = ("none", "plane", "polynomial")
#: ``MeasurementSettings.segmentation`` choices: the segmentation registry's names, or ``"none"`` (no wrinkle
#: numbers). Spelled here so that settings, the CLI parser and the dock need not import scikit-image (the
#: registry's module); tests/test_cli.py checks that they are the registry's names.
SEGMENTATION_CHOICES = ("watershed", "sato", "frangi", "meijering", "none")


class MeasurementError(SkinpsError, ValueError):
    """Invalid input to :func:`~napari_skinps.roughness.measurement.measure`; the message names the argument / ROI
    and the problem."""


def opt_positive(name, v):
    """``float(v)``, or None for None; anything but a positive finite number raises :class:`MeasurementError`."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v <= 0:
        raise MeasurementError(f"{name} must be a positive number of mm or None, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class MeasurementSettings:
    """How :func:`~napari_skinps.roughness.measurement.measure` turns a height map into numbers.

    Parameters
    ----------
    form : {"none", "plane", "polynomial"}
        F-operator fitted per ROI (default ``"plane"``).
    form_degree : int
        Total degree for ``form="polynomial"`` (1..6, default 2).
    short_cutoff_mm : float or None
        λs (S-filter nesting index, mm): Gaussian low-pass removing wavelengths shorter than λs (noise).
    cutoff_mm : float or None
        λc (L-filter nesting index, mm): Gaussian high-pass removing wavelengths longer than λc (form, waviness).
        Must not exceed the shorter side of any ROI; ``None`` = no L-filter. Default :data:`DEFAULT_CUTOFF_MM`
        = 8 mm, ISO 4288:1996 Table 1 for skin: non-periodic profiles with 10 µm < Ra ≤ 80 µm take λc = 8 mm
        (skin microrelief Ra ~ 10-40 µm); on the bundled forehead sample the ISO 4288 clause 7 iteration
        (:func:`napari_skinps.roughness.profile.select_cutoff_iso4288`, Ra) settles at 8 mm on 15 of 15 rows of
        the blue and 13 of 15 of the green height. Without it Sa is mostly the forehead's curvature.
    segmentation : str
        ``"none"`` or a method of :data:`napari_skinps.wrinkles.segmentation.SEGMENTATION_METHODS` (default "watershed").
    segmentation_params : SegmentationParams or dict or None
        Parameters of the segmentation (mm); ``None`` = its defaults.
    families : tuple of str or None
        Areal parameter families (:data:`napari_skinps.roughness.areal.AREAL_FAMILIES`); ``None`` = all.
    fractal_methods : tuple of str
        Fractal estimators (:data:`napari_skinps.roughness.fractal.FRACTAL_METHODS`); ``()`` = none.
    membership : {"centroid", "overlap"}
        Wrinkle-to-ROI rule (:data:`MEMBERSHIP_RULES`, module docstring).
    wrinkle_reference_cutoff_mm : float or None
        Cut-off of the reference surface for wrinkle depths; ``None`` = the default of
        :func:`napari_skinps.wrinkles.metrics.measure_wrinkles` (2.5 mm: closer-fitting than the segmentation's 5 mm
        high-pass, whose wider reference made depths up to 6 % too deep on rendered skin).

    Raises
    ------
    MeasurementError
        Any invalid value (names the field and lists the valid choices).
    """

    form: str = "plane"
    form_degree: int = 2
    short_cutoff_mm: float | None = None
    cutoff_mm: float | None = DEFAULT_CUTOFF_MM
    segmentation: str = "watershed"
    segmentation_params: object = None
    families: tuple | None = None
    fractal_methods: tuple = tuple(FRACTAL_METHODS)
    membership: str = "centroid"
    wrinkle_reference_cutoff_mm: float | None = None

    def __post_init__(self):
        if self.form not in FORM_CHOICES:
            raise MeasurementError(f"form must be one of {', '.join(FORM_CHOICES)}, got {self.form!r}")
        d = self.form_degree
        if isinstance(d, bool) or not isinstance(d, numbers.Integral) or not 1 <= d <= 6:
            raise MeasurementError(f"form_degree must be an integer in 1..6, got {d!r}")
        ls = opt_positive("short_cutoff_mm (λs)", self.short_cutoff_mm)
        lc = opt_positive("cutoff_mm (λc)", self.cutoff_mm)
        opt_positive("wrinkle_reference_cutoff_mm", self.wrinkle_reference_cutoff_mm)
        if ls is not None and lc is not None and not ls < lc:
            raise MeasurementError(f"short_cutoff_mm (λs) = {ls:g} mm must be smaller than cutoff_mm (λc) = {lc:g} mm")
        if self.segmentation not in SEGMENTATION_CHOICES:
            raise MeasurementError(f"segmentation must be one of {', '.join(SEGMENTATION_CHOICES)}, "
                                   f"got {self.segmentation!r}")
        if self.families is not None:
            fams = tuple(self.families)
            bad = [f for f in fams if f not in AREAL_FAMILIES]
            if bad or not fams:
                raise MeasurementError(f"families {list(fams)!r} invalid; choose from {', '.join(AREAL_FAMILIES)}")
            object.__setattr__(self, "families", fams)
        fm = tuple(self.fractal_methods)
        bad = [m for m in fm if m not in FRACTAL_METHODS]
        if bad:
            raise MeasurementError(f"unknown fractal method(s) {bad}; valid: {', '.join(FRACTAL_METHODS)}")
        object.__setattr__(self, "fractal_methods", fm)
        if self.membership not in MEMBERSHIP_RULES:
            raise MeasurementError(f"membership must be one of {', '.join(MEMBERSHIP_RULES)}, "
                                   f"got {self.membership!r}")
        p = self.segmentation_params
        if p is not None and not isinstance(p, dict) and not dataclasses.is_dataclass(p):
            raise MeasurementError(f"segmentation_params must be a SegmentationParams, a dict or None, "
                                   f"got {type(p).__name__}")

    def to_dict(self) -> dict:
        """JSON-ready description, with the filter terminology of ISO 25178-3."""
        p = self.segmentation_params
        params = dataclasses.asdict(p) if dataclasses.is_dataclass(p) else (dict(p) if p else None)
        surface = {(True, True): "S-L (band-pass λs-λc)", (False, True): "S-L (high-pass λc, no S-filter)",
                   (True, False): "S-F (low-pass λs)", (False, False): "F (form removed only)"}
        return {"form": self.form, "form_degree": self.form_degree if self.form == "polynomial" else None,
                "S_filter_short_cutoff_mm": self.short_cutoff_mm, "L_filter_cutoff_mm": self.cutoff_mm,
                "surface": surface[(self.short_cutoff_mm is not None, self.cutoff_mm is not None)],
                "filter": "ISO 16610-61 areal Gaussian, masked normalised convolution",
                "segmentation": self.segmentation, "segmentation_params": params,
                "families": list(self.families or AREAL_FAMILIES), "fractal_methods": list(self.fractal_methods),
                "membership": self.membership, "wrinkle_reference_cutoff_mm": self.wrinkle_reference_cutoff_mm}
