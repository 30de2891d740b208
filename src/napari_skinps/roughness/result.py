"""Shared record, error and validators of the roughness modules.

Public objects
--------------
RoughnessResult    frozen record ``values`` (name -> float) + ``units`` (name -> unit) + ``settings``.
RoughnessError     raised for invalid inputs (a ``ValueError``).
display            ``(value, unit)`` of a number in the units a researcher reads (µm heights, µm³/mm² volumes,
                   mm², 1/cm²); what the dock's tables and the report CSVs show.
display_name       a column name without its unit suffix (``length_mm`` -> ``length``) for table headers.

The parameters live beside this module: :mod:`napari_skinps.roughness.profile` (ISO 4287 / ISO 4288: Ra, Rq,
..., Rdq and the ISO 4288 cut-off table), :mod:`napari_skinps.roughness.areal` (ISO 25178-2: Sa ... Vvv) and
:mod:`napari_skinps.roughness.fractal` (cube counting, power spectrum). Names are exactly those of the standards; units
are in :attr:`RoughnessResult.units` (heights and lengths mm, ratios %, angles degrees, volumes mm³/mm²),
ASCII-spelt (``"mm3/mm2"``, ``"1/cm2"``) and unchanged in the report JSON (schema
``napari-skinps/measurement-report/1``). Tables and CSVs show them with :func:`display`: heights (the
height-axis parameters Sa ... Svk, Ra ... Rt, wrinkle depths) in µm and volumes per area in µm³/mm², as surfalize,
MountainsMap and Gwyddion show them; lateral lengths (Sal, wrinkle lengths and widths) stay in mm.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..errors import SkinpsError, UnknownNameError

__all__ = ["HEIGHT_AXIS", "RoughnessError", "RoughnessResult", "display", "display_name"]

#: numbers measured along the height axis (mm internally, µm when displayed): ISO 25178-2 height and
#: functional heights, ISO 4287 amplitudes, ISO 25178-2 Smc, and the wrinkle depths.
HEIGHT_AXIS = frozenset({"Sa", "Sq", "Sp", "Sv", "Sz", "Sk", "Spk", "Svk", "Smc", "Ra", "Rq", "Rp", "Rv", "Rz",
                         "Rt", "Rc", "mean_depth_mm", "max_depth_mm"})
#: machine unit -> (factor, unit shown) for every number whatever its name (1 mm³ = 10⁹ µm³).
_SHOWN = {"mm3/mm2": (1e9, "µm³/mm²"), "mm2": (1.0, "mm²"), "mm3": (1.0, "mm³"), "1/cm2": (1.0, "1/cm²"),
          "mm²": (1.0, "mm²"), "mm³": (1.0, "mm³")}
_UNIT_SUFFIXES = ("_mm3", "_mm2", "_mm", "_deg")


def display(name: str, value: float, unit: str) -> tuple[float, str]:
    """``(value, unit)`` of parameter ``name`` in the units a researcher reads.

    Parameters
    ----------
    name : str
        Parameter or wrinkle-column name (``"Sa"``, ``"Vmp"``, ``"mean_depth_mm"``).
    value : float
        The value in the machine ``unit``.
    unit : str
        Its unit as the library reports it (``"mm"``, ``"mm3/mm2"``, ``"1/cm2"``, ...).

    Returns
    -------
    (float, str)
        Height-axis numbers (:data:`HEIGHT_AXIS`) in mm become µm; volumes per area mm³/mm² become µm³/mm²;
        ``mm2``, ``mm3``, ``1/cm2`` are written ``mm²``, ``mm³``, ``1/cm²``; anything else is unchanged.
    """
    if unit == "mm" and name in HEIGHT_AXIS:
        return value * 1000.0, "µm"
    factor, shown = _SHOWN.get(unit, (1.0, unit))
    return value * factor, shown


def display_name(name: str) -> str:
    """``name`` without a unit suffix (``length_mm`` -> ``length``, ``volume_mm3`` -> ``volume``): a header
    followed by the unit in brackets need not repeat it."""
    for suffix in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


class RoughnessError(SkinpsError, ValueError):
    """Invalid input to a roughness parameter; the message names the argument and the problem."""


@dataclass(frozen=True)
class RoughnessResult:
    """Parameter values with their units.

    Attributes
    ----------
    values : Mapping[str, float]
        Parameter name (exactly as the standard, e.g. ``"Sa"``, ``"Sdr"``) -> value.
    units : Mapping[str, str]
        Parameter name -> unit (``"mm"``, ``"%"``, ``"deg"``, ``"1"``, ``"mm3/mm2"``, ...).
    settings : Mapping[str, object]
        How the values were computed (pixel size, sampling length, thresholds, ...).
    """

    values: Mapping[str, float]
    units: Mapping[str, str]
    settings: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
        object.__setattr__(self, "units", MappingProxyType(dict(self.units)))
        object.__setattr__(self, "settings", MappingProxyType(dict(self.settings)))

    def __getitem__(self, name: str) -> float:
        try:
            return self.values[name]
        except KeyError:
            raise UnknownNameError(f"no parameter {name!r}; available: {', '.join(self.values)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def as_rows(self) -> list[tuple[str, float, str]]:
        """``[(name, value, unit), ...]`` in computation order (for tables and CSV)."""
        return [(k, v, self.units[k]) for k, v in self.values.items()]


def positive(name: str, value) -> float:
    """Validate a positive finite real and return it as float (the error names ``name``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise RoughnessError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def valid_data(name: str, z, ndim: int, mask=None, *, min_valid: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(z float64, valid bool)`` with ``valid`` = finite & mask; errors name ``name`` / ``mask``."""
    z = np.asarray(z)
    if z.ndim != ndim or z.size == 0:
        raise RoughnessError(f"{name} must be a non-empty {ndim}-D array, got shape {z.shape}")
    if not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
        raise RoughnessError(f"{name} must be a real numeric array, got dtype {z.dtype}")
    z = z.astype(np.float64)
    valid = np.isfinite(z)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != z.shape:
            raise RoughnessError(f"mask must have {name}'s shape {z.shape}, got {mask.shape}")
        valid &= mask.astype(bool, copy=False)
    n = int(np.count_nonzero(valid))
    if n < min_valid:
        raise RoughnessError(f"{name} has {n} valid sample(s) inside the mask, need at least {min_valid}; "
                             f"check the mask / ROI and NaN heights")
    return z, valid
