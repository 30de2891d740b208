"""One versioned calibration file for a rig, and applying it to acquisitions.

Public objects
--------------
CALIBRATION_VERSION   format version written (a file of a newer version is refused).
Calibration           colour correction, exposures, crosstalk, lights, flat field, pixel size; date, device, sources.
write_calibration     JSON (small arrays embedded as lists) + the flat field in a ``.npz`` beside it, atomically.
read_calibration      read it back, checking the format, the version and the flat field's checksum.
calibration_id        short SHA-256 of a calibration file: which calibration exactly.
apply_calibration     an :class:`~napari_skinps.acquisition.Acquisition` corrected by a calibration, recording it.
check_compatible      refuse a calibration made for another number of lights or another framing.
ensure_calibrated     apply the calibration an acquisition refers to (``metadata.calibration``), once.
CALIBRATION_STEPS     the correction steps :func:`apply_calibration` knows, in the order it applies them.

File layout
-----------
``cal.json``::

    {"format": "napari-skinps calibration", "version": 1, "date": "...", "device": "...",
     "sources": {"<step>": {"from": "...", "date": "...", ...}},
     "colour_correction": {...}, "exposure": {...}, "crosstalk": {...},
     "lights": {"light_dirs": [[x, y, z], ...], "light_intensities": [[...], ...], "channels": [...]},
     "flat_field": {"file": "cal.flatfield-<sha>.npz", "sha256": "...", "shape": [K, H, W, C], ...},
     "pixel_scale": {"pixel_size_mm": ..., ...}, "channels": ["red", "green", "blue"],
     "leds": {"version": 1, "columns": [...], "rows": [[x, y, z, dx, dy, dz, mu, Φr, Φg, Φb], ...]}}

``leds`` (optional, versioned; older files read as before): ``skinps calibrate leds``; applied, they go to
``metadata.extra["calibration_leds"]`` and ``reconstruct`` uses near-light PS with them.

The flat field's file name carries the checksum of its gain maps, so updating a calibration never replaces a
flat field an older calibration still refers to.

Order of the corrections
------------------------
Crosstalk unmixing first (it mixes channels of raw linear signals), then the flat field (a per light and
channel gain measured on unmixed-equivalent images of a white target), then optionally the colour-correction
matrix (for colour reproduction only: photometric stereo runs per channel and a CCM would mix the channels'
shading, so it is off by default), then lights, intensities and pixel size replace the acquisition's own.
Saturated observations stay recognisable: they are set to the new saturation level, which lies above every
corrected unsaturated value / 0.98 (:meth:`Acquisition.saturated`'s threshold); after unmixing, an observation
saturated in one mixed channel counts as saturated in all of them.

Flat-field gains have mean 1 over the target per light and channel, so light intensities (e.g. from a matte
sphere, :func:`~napari_skinps.calibration.intensities.light_intensities_from_matte_sphere`) refer to the mean
irradiance over the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError, OutputExistsError
from ..acquisition import Acquisition
from ..reconstruction.near_light import LEDS_EXTRA_KEY, leds_from_json, leds_to_json
from .exposure import Crosstalk, ExposureBalance, unmix
from .flatfield import FlatField, correct_flat_field
from .errors import CalibrationError
from .scale import PixelScale
from .colour_correction import ColourCorrection, apply_colour_correction

__all__ = [
    "CALIBRATION_STEPS",
    "CALIBRATION_VERSION",
    "Calibration",
    "apply_calibration",
    "calibration_id",
    "check_compatible",
    "ensure_calibrated",
    "read_calibration",
    "write_calibration",
]

CALIBRATION_VERSION = 1
FORMAT_NAME = "napari-skinps calibration"
#: Corrections of :func:`apply_calibration`, in the order applied.
CALIBRATION_STEPS = ("crosstalk", "flat_field", "colour_correction", "lights", "pixel_size")
DEFAULT_STEPS = ("crosstalk", "flat_field", "lights", "pixel_size")
_APPLIED_KEY = "calibration_applied"


@dataclass(frozen=True, eq=False)
class Calibration:
    """Everything a rig's calibration produced; every part optional.

    Parameters
    ----------
    device : str
        Rig identifier (as in :class:`~napari_skinps.acquisition.AcquisitionMetadata`).
    date : str
        ISO 8601 date-time of the last update.
    sources : dict
        Per step, what it was computed from (files, parameters) and when.
    channels : tuple of str or None
        Channel order of the light intensities and flat field (C).
    colour_correction : ColourCorrection or None
    exposure : ExposureBalance or None
    crosstalk : Crosstalk or None
    light_dirs : (K, 3) float64 ndarray or None
        Unit vectors toward the lights, camera frame.
    light_intensities : (K, C) float64 ndarray or None
    flat_field : FlatField or None
        Gain maps (K, H, W, C).
    pixel_scale : PixelScale or None
    leds : tuple of LED or None
        Near LEDs (:mod:`~napari_skinps.calibration.leds`), one per image.
    version : int
    """

    device: str = ""
    date: str = ""
    sources: dict = field(default_factory=dict)
    channels: tuple | None = None
    colour_correction: ColourCorrection | None = None
    exposure: ExposureBalance | None = None
    crosstalk: Crosstalk | None = None
    light_dirs: np.ndarray | None = None
    light_intensities: np.ndarray | None = None
    flat_field: FlatField | None = None
    pixel_scale: PixelScale | None = None
    leds: tuple | None = None
    version: int = CALIBRATION_VERSION

    @property
    def pixel_size_mm(self) -> float | None:
        return None if self.pixel_scale is None else self.pixel_scale.pixel_size_mm

    @property
    def steps(self) -> tuple[str, ...]:
        """Parts present, by :data:`CALIBRATION_STEPS` name (plus ``"exposure"``)."""
        have = {"crosstalk": self.crosstalk, "flat_field": self.flat_field,
                "colour_correction": self.colour_correction, "lights": self.light_dirs,
                "pixel_size": self.pixel_scale, "exposure": self.exposure, "leds": self.leds}
        return tuple(k for k, v in have.items() if v is not None)

    def updated(self, step: str, source: dict | str, **parts) -> "Calibration":
        """A copy with ``parts`` replaced, ``sources[step]`` recorded and the date set to now."""
        now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        src = {"from": source} if isinstance(source, str) else dict(source)
        src.setdefault("date", now)
        return dataclasses.replace(self, date=now, sources={**self.sources, step: src}, **parts)

    def merged_with(self, other: "Calibration", *, device: str = "") -> "Calibration":
        """A copy of this (e.g. the file on disk) with every step ``other`` computed replacing ours.

        Steps ``other`` has not computed (``None``) are kept; ``sources`` are merged (other's win), the date is
        other's when it has one, the device ``device`` if given, else other's, else ours. New light directions
        bring their intensities, even none: ours were fitted with our directions.
        """
        keep = ("device", "date", "sources", "version")
        parts = {f.name: getattr(other, f.name) for f in dataclasses.fields(Calibration)
                 if f.name not in keep and getattr(other, f.name) is not None}
        if other.light_dirs is not None:
            parts["light_intensities"] = other.light_intensities
        return dataclasses.replace(self, **parts, sources={**self.sources, **other.sources},
                                   date=other.date or self.date, device=device or other.device or self.device)

    def summary(self) -> str:
        """Human-readable lines: device, date, and one line per part."""
        lines = [f"calibration v{self.version}, device {self.device or '?'}, {self.date or 'undated'}"]
        if self.colour_correction is not None:
            s = self.colour_correction.summary()
            lines.append(f"colour correction ({self.colour_correction.method}): ΔE2000 mean "
                         f"{s['delta_e_before_mean']:.2f} → {s['delta_e_after_mean']:.2f}, max "
                         f"{s['delta_e_before_max']:.2f} → {s['delta_e_after_max']:.2f}")
        if self.exposure is not None:
            ex = ", ".join(f"{c} {1e3 * t:.3g} ms" for c, t in self.exposure.exposure_times_s.items())
            lines.append(f"exposures: {ex} (reference {self.exposure.reference_channel})")
        if self.crosstalk is not None:
            lines.append(f"crosstalk: condition number {self.crosstalk.condition:.2f}")
        if self.light_dirs is not None:
            lines.append(f"lights: {len(self.light_dirs)} directions"
                         + ("" if self.light_intensities is None else " + intensities"))
        if self.flat_field is not None:
            lines.append(f"flat field: {self.flat_field.method}, {tuple(self.flat_field.shape)}")
        if self.pixel_scale is not None:
            lines.append(f"pixel size: {self.pixel_scale.pixel_size_mm:.5g} mm ({self.pixel_scale.method})")
        if self.leds is not None:
            d = [float(np.linalg.norm(led.position_mm)) for led in self.leds]
            lines.append(f"LEDs: {len(self.leds)} near LEDs, {min(d):.1f}–{max(d):.1f} mm from the centre")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- file
def _gain_sha(gain: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(gain, dtype=np.float32).tobytes()).hexdigest()


def _to_json(cal: Calibration, flat_name: str | None) -> dict:
    d = {"format": FORMAT_NAME, "version": CALIBRATION_VERSION, "date": cal.date, "device": cal.device,
         "sources": cal.sources, "channels": None if cal.channels is None else list(cal.channels)}
    for key in ("colour_correction", "exposure", "crosstalk", "pixel_scale"):
        part = getattr(cal, key)
        d[key] = None if part is None else part.to_dict()
    d["lights"] = None if cal.light_dirs is None else {
        "light_dirs": np.asarray(cal.light_dirs).tolist(),
        "light_intensities": None if cal.light_intensities is None else np.asarray(cal.light_intensities).tolist()}
    if cal.flat_field is not None:
        ff = cal.flat_field
        d["flat_field"] = {"file": flat_name, "sha256": _gain_sha(ff.gain), "shape": list(ff.gain.shape),
                           "method": ff.method, "options": ff.options, "residual": ff.residual.tolist()}
    else:
        d["flat_field"] = None
    d["leds"] = None if cal.leds is None else leds_to_json(cal.leds)
    return d


def write_calibration(cal: Calibration, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write a calibration as JSON, with the flat field (if any) in a ``.npz`` beside it.

    Parameters
    ----------
    cal : Calibration
    path : path-like
        The ``.json`` file.
    overwrite : bool
        Replace an existing file (atomically: readers see the old or the new one, never a mix).

    Returns
    -------
    Path
    """
    from ..io.jsonio import json_text
    from ..io.native import atomic_write

    path = Path(path)
    if path.suffix.lower() != ".json":
        raise CalibrationError(f"calibration file {path} must end in .json")
    if path.exists() and not overwrite:  # before the flat field is written: a refusal leaves nothing behind
        raise OutputExistsError(f"{path} exists; refusing to overwrite it (pass overwrite=True / --overwrite)")
    flat_name = None
    if cal.flat_field is not None:
        flat_name = f"{path.stem}.flatfield-{_gain_sha(cal.flat_field.gain)[:12]}.npz"
        flat_path = path.with_name(flat_name)
        if not flat_path.exists():  # content-addressed: an existing file holds the same gain maps
            with atomic_write(flat_path) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez_compressed(fh, gain=cal.flat_field.gain.astype(np.float32))
    text = json_text(_to_json(cal, flat_name), indent=1)  # strict JSON: a NaN (e.g. a flat-field residual) is null
    with atomic_write(path, overwrite=overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def read_calibration(path: str | os.PathLike) -> Calibration:
    """Read a calibration written by :func:`write_calibration`.

    Raises
    ------
    CalibrationError
        Not a calibration file, a newer format version, a missing or altered flat-field file.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputNotFoundError(f"{path}: calibration file not found") from None
    except ValueError as exc:
        raise CalibrationError(f"{path}: not a JSON calibration file ({exc})") from exc
    if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
        raise CalibrationError(f"{path}: not a napari-skinps calibration file (no format {FORMAT_NAME!r})")
    version = d.get("version")
    if not isinstance(version, int) or version > CALIBRATION_VERSION or version < 1:
        raise CalibrationError(f"{path}: calibration format version {version!r} is not supported (this "
                               f"napari-skinps reads versions 1..{CALIBRATION_VERSION}); update napari-skinps")
    try:
        return _calibration_from(d, path, version)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:  # a field of the wrong type or shape
        raise CalibrationError(f"{path}: damaged calibration file ({type(exc).__name__}: {exc})") from None


def _calibration_from(d: dict, path: Path, version: int) -> Calibration:
    """The :class:`Calibration` of a parsed file (:func:`read_calibration` reports any field that breaks it)."""
    flat = None
    if d.get("flat_field"):
        f = d["flat_field"]
        fpath = path.with_name(f["file"])
        if not fpath.is_file():
            raise CalibrationError(f"{path}: its flat field {fpath.name} is missing beside it")
        with np.load(fpath) as z:
            gain = z["gain"].astype(np.float32)
        if _gain_sha(gain) != f["sha256"] or list(gain.shape) != f["shape"]:
            raise CalibrationError(f"{path}: flat field {fpath.name} does not match its checksum (altered file)")
        # null (a NaN written as strict JSON) becomes NaN again in a float array
        flat = FlatField(gain, f["method"], dict(f.get("options", {})), np.asarray(f["residual"], dtype=np.float64))
    lights = d.get("lights") or {}
    opt = lambda key, cls: None if not d.get(key) else cls.from_dict(_nan_for_null(d[key]))  # noqa: E731
    ps = d.get("pixel_scale")
    return Calibration(
        device=d.get("device", ""), date=d.get("date", ""), sources=dict(d.get("sources") or {}),
        channels=None if d.get("channels") is None else tuple(d["channels"]),
        colour_correction=opt("colour_correction", ColourCorrection), exposure=opt("exposure", ExposureBalance),
        crosstalk=opt("crosstalk", Crosstalk),
        light_dirs=None if not lights.get("light_dirs") else np.asarray(lights["light_dirs"], dtype=np.float64),
        light_intensities=None if lights.get("light_intensities") is None else np.asarray(
            lights["light_intensities"], dtype=np.float64),
        flat_field=flat, pixel_scale=None if not ps else PixelScale(**ps), version=version,
        leds=None if not d.get("leds") else leds_from_json(d["leds"], str(path)))


def _nan_for_null(part: dict) -> dict:
    """``part`` with NaN for a null number field (how strict JSON stores a NaN residual or condition number)."""
    return {k: (float("nan") if v is None and k in ("residual", "condition") else v) for k, v in part.items()}


def calibration_id(path: str | os.PathLike) -> str:
    """First 12 hex digits of the SHA-256 of the calibration file's bytes: which calibration, exactly."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


# ---------------------------------------------------------------------------------------------- apply
def _channel_index(acq_channels, cal_channels, what: str) -> list[int]:
    missing = [c for c in cal_channels if c not in acq_channels]
    if missing:
        raise CalibrationError(f"{what} is for channels {tuple(cal_channels)} but the acquisition has "
                               f"{tuple(acq_channels)} (missing {missing})")
    return [list(acq_channels).index(c) for c in cal_channels]


def check_compatible(acq: Acquisition, cal: Calibration, *, what: str = "the calibration") -> None:
    """Refuse a calibration that cannot apply to ``acq`` (its light directions or flat field are for another
    number of lights or another framing), before anything refers to it.

    Raises
    ------
    CalibrationError
        The message names both counts or shapes.
    """
    if cal.light_dirs is not None and len(cal.light_dirs) != acq.n_lights:
        raise CalibrationError(f"{what} has {len(cal.light_dirs)} light directions but the acquisition has "
                               f"{acq.n_lights} images per channel; calibrate the lights of this rig")
    if cal.leds is not None and len(cal.leds) != acq.n_lights:
        raise CalibrationError(f"{what} has {len(cal.leds)} LEDs but the acquisition has {acq.n_lights} images "
                               "per channel; calibrate the LEDs of this rig")
    if cal.flat_field is not None and cal.flat_field.gain.shape[:3] != acq.images.shape[:3]:
        raise CalibrationError(f"{what}'s flat field is {cal.flat_field.gain.shape[:3]} (K, H, W) but the "
                               f"acquisition is {acq.images.shape[:3]}: it must come from the same lights and framing")


def apply_calibration(acq: Acquisition, cal: Calibration, *, steps=DEFAULT_STEPS, reference: str = "",
                      file_id: str = "") -> Acquisition:
    """Correct an acquisition with a calibration and record it in its metadata.

    Parameters
    ----------
    acq : Acquisition
        Raw acquisition (not calibrated yet).
    cal : Calibration
    steps : sequence of str
        Subset of :data:`CALIBRATION_STEPS`; steps the calibration lacks are skipped. Default: all but
        ``"colour_correction"`` (see module: a CCM mixes the channels photometric stereo keeps apart).
    reference : str
        Path of the calibration file; stored in ``metadata.calibration`` when that is empty.
    file_id : str
        :func:`calibration_id` of the file, recorded with it.

    Returns
    -------
    Acquisition
        Float32 images when an image correction ran; lights, intensities, pixel size from the calibration;
        ``metadata.extra["calibration_applied"]`` = {``reference``, ``id``, ``device``, ``date``, ``version``,
        ``steps``} (the steps actually applied).

    Raises
    ------
    CalibrationError
        Unknown step, an acquisition already calibrated, channels or shapes that do not match the calibration
        (the message names both).
    """
    bad = [s for s in steps if s not in CALIBRATION_STEPS]
    if bad:
        raise CalibrationError(f"unknown calibration step(s) {bad}; valid are {list(CALIBRATION_STEPS)}")
    if _APPLIED_KEY in acq.metadata.extra:
        raise CalibrationError(f"acquisition is already calibrated ({acq.metadata.extra[_APPLIED_KEY]}); apply a "
                               "calibration to the raw acquisition only")
    applied: list[str] = []
    images = None
    sat = {ch: acq.saturated(ch) for ch in acq.channels} if acq.saturation_level is not None else None

    def imgs():
        return acq.images.astype(np.float32) if images is None else images

    if "crosstalk" in steps and cal.crosstalk is not None:
        idx = _channel_index(acq.channels, cal.crosstalk.channels, "the crosstalk matrix")
        images = imgs()
        images[..., idx] = unmix(images[..., idx], cal.crosstalk)
        if sat is not None:  # unmixing spreads a clipped channel into the others: saturated in all of them
            anysat = np.any([sat[acq.channels[i]] for i in idx], axis=0)
            sat.update({acq.channels[i]: anysat for i in idx})
        applied.append("crosstalk")
    if "flat_field" in steps and cal.flat_field is not None:
        g = cal.flat_field.gain
        if g.shape[:3] != acq.images.shape[:3]:
            raise CalibrationError(f"flat field is {g.shape[:3]} (K, H, W) but the acquisition is "
                                   f"{acq.images.shape[:3]}: it must come from the same lights and framing")
        chans = cal.channels or acq.channels[:g.shape[3]]
        if len(chans) != g.shape[3]:
            raise CalibrationError(f"flat field has {g.shape[3]} channels but the calibration names {len(chans)} "
                                   f"{tuple(chans)}; recompute the flat field")
        idx = _channel_index(acq.channels, chans, "the flat field")
        images = imgs()
        images[..., idx] = correct_flat_field(images[..., idx], cal.flat_field, mask=acq.mask)
        applied.append("flat_field")
    if "colour_correction" in steps and cal.colour_correction is not None:
        idx = _channel_index(acq.channels, ("red", "green", "blue"), "the colour correction")
        images = imgs()
        images[..., idx] = apply_colour_correction(images[..., idx], cal.colour_correction).astype(np.float32)
        applied.append("colour_correction")
    changes: dict = {}
    if images is not None:
        level = None
        if sat is not None:
            stack = np.stack([sat[ch] for ch in acq.channels], axis=-1)
            unsat_max = float(images[~stack].max()) if (~stack).any() else 1.0
            level = max(unsat_max, 1e-12) / 0.97
            images[stack] = level
        changes.update(images=images, saturation_level=level)
    if "lights" in steps and cal.light_dirs is not None:
        if cal.light_dirs.shape != (acq.n_lights, 3):
            raise CalibrationError(f"calibration has {len(cal.light_dirs)} light directions but the acquisition "
                                   f"has {acq.n_lights} images")
        changes["light_dirs"] = cal.light_dirs
        if cal.light_intensities is not None:
            li = np.asarray(cal.light_intensities, dtype=np.float64)
            if li.ndim == 2 and cal.channels is not None:
                if li.shape[1] != len(cal.channels):
                    raise CalibrationError(f"light_intensities are {li.shape} but the calibration names "
                                           f"{len(cal.channels)} channels {tuple(cal.channels)}")
                full = np.ones((acq.n_lights, len(acq.channels)))
                for j, ch in enumerate(cal.channels):
                    if ch in acq.channels:
                        full[:, acq.channels.index(ch)] = li[:, j]
                li = full
            changes["light_intensities"] = li
        applied.append("lights")
    leds = {}
    if "lights" in steps and cal.leds is not None:
        check_compatible(acq, dataclasses.replace(cal, light_dirs=None, flat_field=None))
        leds = {LEDS_EXTRA_KEY: leds_to_json(cal.leds)}
        applied.append("leds")
    set_pixel_size = "pixel_size" in steps and cal.pixel_scale is not None
    if set_pixel_size:
        applied.append("pixel_size")
    record = {"reference": reference, "id": file_id, "device": cal.device, "date": cal.date,
              "version": cal.version, "steps": applied}
    meta = dataclasses.replace(acq.metadata, calibration=acq.metadata.calibration or reference,
                               extra={**acq.metadata.extra, **leds, _APPLIED_KEY: record})
    out = acq.replace(metadata=meta, **changes)
    return out.with_pixel_size(cal.pixel_scale.pixel_size_mm) if set_pixel_size else out


def ensure_calibrated(acq: Acquisition, *, base_dir: str | os.PathLike | None = None) -> Acquisition:
    """Apply the calibration ``acq.metadata.calibration`` names, unless already applied or none is named.

    Parameters
    ----------
    acq : Acquisition
    base_dir : path-like, optional
        Folder a relative calibration path is relative to (default: the working folder).

    Returns
    -------
    Acquisition
        ``acq`` itself when it names no calibration or is already calibrated, else the calibrated copy with
        ``metadata.extra["calibration_applied"]`` (``reference``: the resolved path, ``id``: the file's ID).

    Raises
    ------
    FileNotFoundError, CalibrationError
        The named calibration file is missing or invalid.
    """
    ref = acq.metadata.calibration
    if not ref or _APPLIED_KEY in acq.metadata.extra:
        return acq
    path = Path(ref)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    if not path.is_file():
        raise InputNotFoundError(f"the acquisition's calibration {path} was not found; pass its folder or fix "
                                "metadata.calibration")
    file_id = calibration_id(path)
    # the ID recorded when the calibration was attached (skinps calibrate attach) or used for the capture
    extra = acq.metadata.extra
    recorded = (extra.get("attached_calibration") or extra.get("capture_calibration") or {}).get("id")
    if recorded and recorded != file_id:  # the file changed (or another one has that name) since the capture
        raise CalibrationError(f"the acquisition was captured with calibration {recorded} but {path} is now "
                               f"{file_id}; restore that file, or re-attach one on purpose with "
                               "`skinps calibrate attach`")
    return apply_calibration(acq, read_calibration(path), reference=str(path), file_id=file_id)
