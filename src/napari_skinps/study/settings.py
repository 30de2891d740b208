"""One settings file for the whole study: every stage's settings dataclass, read from and written to JSON.

The JSON mirrors :class:`StudySettings` field by field, generically: each section is the stage's own settings
dataclass (:class:`~napari_skinps.reconstruction.pipeline.ReconstructionSettings`,
:class:`~napari_skinps.interreflection.workflow.CorrectionSettings`,
:class:`~napari_skinps.roughness.settings.MeasurementSettings`) read from its fields, so a field a stage adds is a
study setting at once, with the stage's default and the stage's validation. A key that is no field is refused
(naming it and the valid ones); a missing key keeps the default. Lists become tuples (the settings are frozen).
``reconstruction.near_light`` may be the path of a ``leds.txt`` (relative to the settings file) or the LEDs.

Example (``skinps study run --settings study.json``)::

    {"reconstruction": {"ps_method": "robust"},
     "correction": {"method": "auto"},
     "measurement": {"cutoff_mm": 2.5, "segmentation": "watershed"},
     "roi_template": "zones.json"}

ROI template (``roi_template``): a JSON object ``{zone: [ROI, ...]}`` in the package's one ROI syntax
(:func:`napari_skinps.roi.parse_roi_spec`: ``"NAME=rect:r0,c0,r1,c1"`` in mm, row first, or a ROI JSON file
relative to the template); ``"*"`` applies to every zone not named; a zone without ROIs is measured whole.

Public objects
--------------
StudySettings       the settings of a study run (defaults: each stage's own, correction ``"auto"``)
ComparisonSettings  the before/after registration's bounds (``comparison``: rotation bound, poor-fit ratio)
RUNTIME_FIELDS      fields that change how the run is scheduled, not its results (not in the settings hash)
PAIR_FIELDS         fields only the pairs depend on (in the pairs' key, not the acquisitions')
read_settings       JSON file -> StudySettings (unknown keys are a :class:`~.errors.StudyError`)
write_settings      StudySettings -> JSON file (atomic, strict JSON)
settings_to_dict    StudySettings -> the JSON object (what study.json records)
settings_from_dict  the JSON object -> StudySettings
read_roi_template   the template file -> ``{zone: (spec, ...)}``, every spec checked
rois_for_zone       the ROI specs of a zone (None: the whole map)
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputNotFoundError, SkinpsError
from ..interreflection.workflow import CorrectionSettings
from ..reconstruction.pipeline import ReconstructionSettings
from ..roughness.settings import MeasurementSettings
from .errors import StudyError

__all__ = ["PAIR_FIELDS", "RUNTIME_FIELDS", "ComparisonSettings", "StudySettings", "read_roi_template",
           "read_settings", "rois_for_zone", "settings_from_dict", "settings_to_dict", "write_settings"]

SCHEMA = "napari-skinps/study-settings/1"
#: scheduling, not results: changing them does not redo finished acquisitions
RUNTIME_FIELDS = ("workers", "memory_limit")
#: what only the pairs depend on: changing it redoes the pairs (their key), not the acquisitions
PAIR_FIELDS = ("comparison",)
#: the height measured on the correction output (every other name is a reconstruction channel)
CORRECTED = "corrected"


@dataclass(frozen=True)
class ComparisonSettings:
    """How a follow-up is registered to its baseline (:func:`~napari_skinps.study.compare.compare_pair`).

    Parameters
    ----------
    max_rotation_deg : float or None
        A re-imaged zone is never turned by more than a few degrees: the coarse registration searches only
        rotations within ±this (default 10°), so the look-alike of skin texture at a half turn cannot win, and a
        fit whose rotation reaches 90 % of the bound is refused (the best match may lie outside the search).
        ``None``: every angle (and no bound to reach).
    max_rms_ratio : float
        A fit whose residual RMS exceeds this fraction of the baseline's plane-removed relief RMS is refused
        (:func:`~napari_skinps.validation.registration.register`); the residual of a true match is the relief's
        change, so 0.5 admits changes of the relief up to about 45 %.
    icp_highpass_mm : float or None
        The ICP aligns the visits' texture (both minus their Gaussian mean of σ this, mm, over the surface they
        share; tilt and piston fitted on the full heights after: ``register(icp_highpass_mm=...)``), so a change of
        the relief's form cannot move the fit laterally (default 0.5 mm; on the full heights, a follow-up 20 %
        shallower was fitted 12 % stretched, or not at all). ``None``: the ICP on the full heights.
    """

    max_rotation_deg: float | None = 10.0
    max_rms_ratio: float = 0.5
    icp_highpass_mm: float | None = 0.5

    def __post_init__(self):
        m = self.max_rotation_deg
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 < m <= 180):
            raise StudyError(f"max_rotation_deg must be a number of degrees in (0, 180] or null, got {m!r}")
        r = self.max_rms_ratio
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0:
            raise StudyError(f"max_rms_ratio must be a positive number, got {r!r}")
        h = self.icp_highpass_mm
        if h is not None and (isinstance(h, bool) or not isinstance(h, (int, float)) or not h > 0):
            raise StudyError(f"icp_highpass_mm must be a positive number of mm or null, got {h!r}")


@dataclass(frozen=True)
class StudySettings:
    """How every acquisition of a study is processed.

    Parameters
    ----------
    reconstruction : ReconstructionSettings
    correction : CorrectionSettings
        Default method ``"auto"``, the recommended correction (:mod:`napari_skinps.interreflection.auto`).
    measurement : MeasurementSettings
        Form, filters, wrinkle segmentation, parameter families (per ROI).
    comparison : ComparisonSettings
        The before/after registration's bounds (it does not change the acquisitions' results, only the pairs').
    heights : tuple of str
        Which heights are measured: ``"corrected"`` (the correction's; default) and/or reconstruction channels.
        Acquisitions without red, green and blue skip the correction and measure the recommended channel.
    roi_template : path, optional
        The ROI template (module docstring); default: every zone measured whole.
    pigmentation : bool
        Also run the pigmentation stage (when installed) into ``<visit>/pigmentation/``; its statistics join the
        measurements.
    figures : bool
        The reconstruction's PNG figures (off by default: thousands of acquisitions).
    workers : int
        Local dask workers (one process each, one thread) when no scheduler is given.
    memory_limit : str
        Memory bound per local worker (dask's syntax, ``"2GiB"``); a worker over it is restarted and its
        acquisition fails alone.
    """

    reconstruction: ReconstructionSettings = field(default_factory=ReconstructionSettings)
    correction: CorrectionSettings = field(default_factory=CorrectionSettings)
    measurement: MeasurementSettings = field(default_factory=MeasurementSettings)
    comparison: ComparisonSettings = field(default_factory=ComparisonSettings)
    heights: tuple = (CORRECTED,)
    roi_template: str | None = None
    pigmentation: bool = False
    figures: bool = False
    workers: int = 2
    memory_limit: str = "2GiB"

    def __post_init__(self):
        heights = (self.heights,) if isinstance(self.heights, str) else tuple(self.heights)
        if not heights or not all(isinstance(h, str) and h for h in heights):
            raise StudyError(f"heights must be a non-empty list of names ('{CORRECTED}' or channels), "
                             f"got {self.heights!r}")
        object.__setattr__(self, "heights", heights)
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise StudyError(f"workers must be a positive integer, got {self.workers!r}")
        for name in ("pigmentation", "figures"):
            if not isinstance(getattr(self, name), bool):
                raise StudyError(f"{name} must be true or false, got {getattr(self, name)!r}")


def _encode(value):
    """A settings value as JSON: dataclasses by their init fields, tuples as lists, paths as text."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.init and not f.name.startswith("_")}
    if isinstance(value, (tuple, list)):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def settings_to_dict(settings: StudySettings) -> dict:
    """The JSON object of ``settings`` (every field, so a file records the defaults it ran with)."""
    return {"schema": SCHEMA, **_encode(settings)}


def _decode(value, default):
    """JSON -> a field value: lists become tuples; a nested dataclass default reads a dict as that dataclass."""
    if dataclasses.is_dataclass(default) and isinstance(value, dict):
        return value  # built by _build with its own name in messages
    if isinstance(value, list):
        return tuple(_decode(v, None) for v in value)
    if isinstance(value, dict):
        return {k: _decode(v, None) for k, v in value.items()}
    return value


def _near_light(value, base: Path | None):
    """``reconstruction.near_light``: a ``leds.txt`` path or LED objects (JSON objects of LED's fields)."""
    from ..reconstruction.near_light import LED, read_leds_txt

    if isinstance(value, str):
        path = Path(value)
        return read_leds_txt(path if path.is_absolute() or base is None else base / path)
    if isinstance(value, (tuple, list)):
        return tuple(_build(LED, v, "reconstruction.near_light[]", None) if isinstance(v, dict) else v for v in value)
    return value


def _build(cls, d, where: str, base: Path | None):
    """``cls(**d)`` from its fields only; an unknown key or a value the class refuses names ``where``."""
    if not isinstance(d, dict):
        raise StudyError(f"settings {where}: expected a JSON object of {cls.__name__}'s fields, got "
                         f"{type(d).__name__}")
    known = [f.name for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")]
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise StudyError(f"settings {where or 'file'}: unknown setting(s) {', '.join(unknown)}; valid: {', '.join(known)}")
    defaults = {f.name: f.default if f.default is not dataclasses.MISSING else
                (f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
                for f in dataclasses.fields(cls) if f.name in d}
    kwargs = {}
    for k, v in d.items():
        if dataclasses.is_dataclass(defaults[k]) and isinstance(v, dict):
            kwargs[k] = _build(type(defaults[k]), v, f"{where}.{k}" if where else k, base)
        elif cls is ReconstructionSettings and k == "near_light" and v is not None:
            kwargs[k] = _near_light(v, base)
        else:
            kwargs[k] = _decode(v, defaults[k])
    if cls is StudySettings and isinstance(kwargs.get("roi_template"), str) and base is not None:
        path = Path(kwargs["roi_template"])
        kwargs["roi_template"] = str(path if path.is_absolute() else base / path)
    try:
        return cls(**kwargs)
    except StudyError:
        raise
    except (SkinpsError, TypeError, ValueError) as exc:
        raise StudyError(f"settings {where or 'file'}: {exc}") from None


def settings_from_dict(d: dict, *, base_dir: str | os.PathLike | None = None) -> StudySettings:
    """StudySettings from its JSON object; relative paths in it are relative to ``base_dir``.

    Raises
    ------
    StudyError
        An unknown key (naming it and the valid ones) or a value a stage refuses (the stage's message).
    """
    d = dict(d)
    schema = d.pop("schema", SCHEMA)
    if schema != SCHEMA:
        raise StudyError(f"settings schema {schema!r} is not {SCHEMA!r}")
    return _build(StudySettings, d, "", None if base_dir is None else Path(base_dir))


def _read_json_object(path: Path, where: str, what: str) -> dict:
    """The JSON object in ``path``; a missing file, bad JSON or another JSON value names ``where``."""
    if not path.is_file():
        raise InputNotFoundError(f"{where} no such {what}")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise StudyError(f"{where} not JSON ({exc})") from None
    if not isinstance(d, dict):
        raise StudyError(f"{where} expected a JSON object, got {type(d).__name__}")
    return d


def read_settings(path: str | os.PathLike) -> StudySettings:
    """Read a settings file (module docstring).

    Raises
    ------
    InputNotFoundError
        No such file.
    StudyError
        Not a JSON object, an unknown key, an invalid value; the message starts with the file.
    """
    path = Path(path)
    d = _read_json_object(path, f"{path}:", "settings file")
    try:
        return settings_from_dict(d, base_dir=path.resolve().parent)
    except StudyError as exc:
        raise StudyError(f"{path}: {exc}") from None


def write_settings(settings: StudySettings, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write ``settings`` as JSON (every field), atomically; returns the path."""
    from ..io.jsonio import write_json

    return write_json(path, settings_to_dict(settings), overwrite=overwrite)


def read_roi_template(path: str | os.PathLike) -> dict[str, tuple[str, ...]]:
    """``{zone: (ROI spec, ...)}`` of a template; a JSON-file spec is made relative to the template's folder.

    Raises
    ------
    InputNotFoundError, StudyError
        No such file; not ``{zone: [spec, ...]}``; a spec the ROI syntax refuses (naming zone and spec).
    """
    from ..roi import parse_roi_spec

    path = Path(path)
    doc = _read_json_object(path, f"ROI template {path}:", "ROI template")
    if not all(isinstance(v, list) and all(isinstance(s, str) for s in v)
                                            for v in doc.values()):
        raise StudyError(f"ROI template {path}: expected {{zone: [\"NAME=rect:r0,c0,r1,c1\", ...]}}")
    out = {}
    for zone, specs in doc.items():
        resolved = []
        for spec in specs:
            is_rect = "rect:" in spec.lower()
            spec = spec if is_rect or Path(spec).is_absolute() else str(path.resolve().parent / spec)
            try:
                parse_roi_spec(spec, pixel_size_mm=1.0)  # the syntax now; mm -> px per acquisition
            except SkinpsError as exc:
                raise StudyError(f"ROI template {path}, zone {zone!r}: {exc}") from None
            resolved.append(spec)
        out[str(zone)] = tuple(resolved)
    return out


def rois_for_zone(template: dict | None, zone: str) -> tuple[str, ...] | None:
    """The ROI specs of ``zone`` (its own, else ``"*"``'s); None = the whole map."""
    if not template:
        return None
    return template.get(zone, template.get("*")) or None
