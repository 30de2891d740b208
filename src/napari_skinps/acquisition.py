"""The acquisition record: images of one skin patch under K lights × colour channels.

Public objects
--------------
Acquisition          images (K, H, W, C), lights, intensities, exposures, pixel size, mask, metadata.
AcquisitionMetadata  subject ID, body site, date, device, notes (never a personal name).
SUBJECT_ID_RULE      what a subject ID may be: a pseudonymous code such as ``S017``, checked by AcquisitionMetadata.
GroundTruth          optional true normals / height that come with renders and benchmarks.
CHANNELS             channel names the project knows; ``"grey"`` is derived from red, green, blue.
AcquisitionError     raised for invalid acquisitions (a ``ValueError``).
AcquisitionWarning   a stored file breaks a rule that is enforced now (read as stored, with this warning).

Conventions (whole project): images are H×W with channels last; normals and light vectors are in the camera
frame x right, y up, z toward the camera; light vectors point from the surface toward the light; physical
sizes are in mm.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import SkinpsError

__all__ = [
    "CHANNELS",
    "POLARISER_STATES",
    "Acquisition",
    "AcquisitionError",
    "AcquisitionMetadata",
    "AcquisitionWarning",
    "GroundTruth",
    "SUBJECT_ID_RULE",
]

#: Channels an acquisition may hold, in their canonical order.
CHANNELS = ("red", "green", "blue", "white")
#: Channel that is computed from red, green and blue when the acquisition has no such image of its own.
DERIVED_GREY = "grey"
#: Rec. ITU-R BT.709 luma weights, used to derive "grey" from linear R, G, B.
GREY_WEIGHTS = {"red": 0.2126, "green": 0.7152, "blue": 0.0722}
#: Polariser state of the analyser relative to the LED polariser (Chapter 5 of the thesis).
POLARISER_STATES = ("none", "parallel", "crossed")

_SUPPORTED_DTYPES = (np.uint8, np.uint16, np.float32, np.float64)
#: The pseudonymous subject-ID rule, as error messages state it (empty = no subject, e.g. imported benchmarks).
SUBJECT_ID_RULE = ("a pseudonymous code of letters, digits, '_', '.' and '-' that starts with a letter or digit, "
                   "at most 32 characters (e.g. S017), never a name")
# no spaces, commas or apostrophes: "Jane Doe", "Doe, J." and "O'Brien" are refused (a code never needs them)
_SUBJECT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,31}")


class AcquisitionError(SkinpsError, ValueError):
    """An acquisition (or a file holding one) is invalid; the message names the field and the problem."""


class AcquisitionWarning(UserWarning):
    """A stored acquisition breaks a rule enforced since it was written; it is read as stored."""


def _subject_id_problem(subject_id) -> str | None:
    """Why ``subject_id`` breaks :data:`SUBJECT_ID_RULE` (None when it is valid or empty)."""
    if not isinstance(subject_id, str):
        return f"subject_id must be a str, got {type(subject_id).__name__}"
    if subject_id and not _SUBJECT_ID.fullmatch(subject_id):
        return f"subject_id {subject_id!r} is not allowed: it must be {SUBJECT_ID_RULE}"
    return None


@dataclass(frozen=True)
class AcquisitionMetadata:
    """Who and what was captured. Files carry subject IDs, never names.

    The subject ID is checked on construction (and by :func:`dataclasses.replace`): it must follow
    :data:`SUBJECT_ID_RULE` or be empty, else :class:`AcquisitionError`. So every path that makes metadata (the
    capture command and dock, ``skinps convert --subject-id``, the importers, the renderer) refuses a name.
    The one exception is an ID read as stored from an old file (:meth:`from_dict` with ``stored_in``): copies
    made with :func:`dataclasses.replace` keep it (derived results of an old file stay computable), while any
    other new ID is checked; :meth:`subject_id_problem` tells whether the ID breaks the rule.

    Parameters
    ----------
    subject_id : str
        Pseudonymous subject identifier (e.g. ``"S017"``), see :data:`SUBJECT_ID_RULE`; ``""`` for none.
    body_site : str
        Anatomical site, e.g. ``"forehead"``, ``"left cheek"``.
    date : str
        ISO 8601 date or date-time of capture.
    device : str
        Capture device / rig identifier.
    notes : str
        Free text. Do not put personal names here.
    source : str
        Where the acquisition came from (file, importer, renderer settings).
    calibration : str
        Reference (path or ID) of the calibration that applies to this acquisition, if any.
    extra : dict
        JSON-serialisable extra fields.
    """

    subject_id: str = ""
    body_site: str = ""
    date: str = ""
    device: str = ""
    notes: str = ""
    source: str = ""
    calibration: str = ""
    extra: dict = field(default_factory=dict)
    # the subject ID as read from an old file that breaks the rule (set by from_dict only); replace() carries
    # it, so a copy keeping that ID passes while a changed ID is checked
    _stored_subject_id: str = field(default="", repr=False, compare=False)

    def __post_init__(self):
        if self.subject_id != self._stored_subject_id:  # a new ID: the old one is no longer as stored
            object.__setattr__(self, "_stored_subject_id", "")
        problem = _subject_id_problem(self.subject_id)
        if problem and not self._stored_subject_id:
            raise AcquisitionError(problem)

    def subject_id_problem(self) -> str | None:
        """Why the subject ID breaks :data:`SUBJECT_ID_RULE`, or None (only an ID read as stored can)."""
        return _subject_id_problem(self.subject_id)

    def to_dict(self) -> dict:
        """The stored fields (the file format; the read-as-stored state is not one of them)."""
        d = dataclasses.asdict(self)
        del d["_stored_subject_id"]
        return d

    @classmethod
    def from_dict(cls, d: dict | None, *, stored_in: str | os.PathLike | None = None) -> "AcquisitionMetadata":
        """Metadata from a dict; unknown keys go to ``extra``.

        Parameters
        ----------
        d : dict or None
        stored_in : path, optional
            The file ``d`` was read from. New metadata (``None``, the default) must follow
            :data:`SUBJECT_ID_RULE` (:class:`AcquisitionError` otherwise). Metadata read from a file written
            before the rule was enforced keeps its subject ID, with an :class:`AcquisitionWarning` naming the file
            (the data stay readable, and copies by :func:`dataclasses.replace` keep it); ``skinps convert FILE
            -o NEW --subject-id CODE`` replaces the ID (convert refuses to copy the old one), as does
            ``dataclasses.replace(meta, subject_id=CODE)``.
        """
        if d is not None and not isinstance(d, dict):
            raise AcquisitionError(f"metadata must be a JSON object, got {type(d).__name__}")
        d = dict(d or {})
        known = {f.name for f in dataclasses.fields(cls)}
        extra = d.pop("extra", {}) or {}
        if not isinstance(extra, dict):
            raise AcquisitionError(f"metadata.extra must be a JSON object, got {type(extra).__name__}")
        extra = dict(extra)
        extra.update({k: d.pop(k) for k in list(d) if k not in known or k.startswith("_")})
        values = {k: ("" if v is None else str(v)) for k, v in d.items()}
        problem = _subject_id_problem(values.get("subject_id", ""))
        if problem is None or stored_in is None:
            return cls(**values, extra=extra)
        warnings.warn(f"{os.fspath(stored_in)}: {problem}; read as stored (written before the rule was enforced); "
                      "replace it with: skinps convert FILE -o NEW --subject-id CODE", AcquisitionWarning,
                      stacklevel=2)
        return cls(**values, extra=extra, _stored_subject_id=values["subject_id"])


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """True surface, where known (renders, benchmarks).

    Parameters
    ----------
    normals : (H, W, 3) float32 ndarray or None
        Unit normals, camera frame (x right, y up, z toward camera).
    height_mm : (H, W) float32 ndarray or None
        Height in mm (in pixels if the acquisition has no pixel size).
    mask : (H, W) bool ndarray or None
        Where the ground truth is valid.
    """

    normals: np.ndarray | None = None
    height_mm: np.ndarray | None = None
    mask: np.ndarray | None = None

    def __post_init__(self):
        if self.normals is not None:
            n = _as_float32(self.normals, "ground_truth.normals")
            if n.ndim != 3 or n.shape[2] != 3:
                raise AcquisitionError(f"ground_truth.normals must be (H, W, 3), got shape {n.shape}")
            object.__setattr__(self, "normals", _readonly(n))
        if self.height_mm is not None:
            h = _as_float32(self.height_mm, "ground_truth.height_mm")
            if h.ndim != 2:
                raise AcquisitionError(f"ground_truth.height_mm must be (H, W), got shape {h.shape}")
            object.__setattr__(self, "height_mm", _readonly(h))
        if self.mask is not None:
            object.__setattr__(self, "mask", _readonly(np.asarray(self.mask, dtype=bool)))

    @property
    def shape(self) -> tuple[int, int] | None:
        for a in (self.normals, self.height_mm, self.mask):
            if a is not None:
                return a.shape[:2]
        return None


@dataclass(frozen=True, eq=False)
class Acquisition:
    """Images of one patch under ``K`` lights in ``C`` colour channels, with everything needed for PS.

    Parameters
    ----------
    images : (K, H, W, C) ndarray, uint8, uint16 or float
        Image of light ``k`` in channel ``c``. Integer images are raw camera counts; float images are linear.
    channels : sequence of str
        Names of the ``C`` channels, a subset of :data:`CHANNELS` in any order, without repeats.
    light_dirs : (K, 3) array_like
        Direction from the surface toward each light, camera frame. Normalised on construction.
    light_intensities : (K, C) array_like, optional
        Relative radiant intensity of light ``k`` in channel ``c`` (> 0). Images are divided by it.
        A (K,) array applies to every channel.
    exposure_times_s : dict or (C,) array_like, optional
        Exposure time per channel in seconds (> 0). Images are divided by it, so channels captured with
        different exposures become comparable.
    pixel_size_mm : float, optional
        Side of one pixel on the skin, mm. Heights are in mm when it is given, else in pixels.
    mask : (H, W) bool ndarray, optional
        Pixels to reconstruct.
    polariser : sequence of str, optional
        Polariser state per light image, each one of :data:`POLARISER_STATES`.
    metadata : AcquisitionMetadata, optional
    ground_truth : GroundTruth, optional
    saturation_level : float, optional
        Raw value at which the sensor saturates. Default: the dtype maximum for integer images, none for float.
    """

    images: np.ndarray
    channels: tuple[str, ...]
    light_dirs: np.ndarray
    light_intensities: np.ndarray | None = None
    exposure_times_s: dict | None = None
    pixel_size_mm: float | None = None
    mask: np.ndarray | None = None
    polariser: tuple[str, ...] | None = None
    metadata: AcquisitionMetadata = field(default_factory=AcquisitionMetadata)
    ground_truth: GroundTruth | None = None
    saturation_level: float | None = None

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen dataclass)
        images = np.asarray(self.images)
        if images.ndim == 3:  # (K, H, W): a single channel
            images = images[..., None]
        if images.ndim != 4:
            raise AcquisitionError(
                f"images must be (K lights, H, W, C channels), got an array of shape {images.shape}")
        if not any(images.dtype == d for d in _SUPPORTED_DTYPES):
            raise AcquisitionError(
                f"images dtype {images.dtype} is not supported; use uint8, uint16 or float32")
        if images.dtype.kind == "f" and not np.all(np.isfinite(images)):
            raise AcquisitionError("images contain NaN or inf values; replace them or mask those pixels")
        k, h, w, c = images.shape
        if min(h, w) < 2:
            raise AcquisitionError(f"images are {h}×{w} pixels; need at least 2×2")
        set_("images", _readonly(images))

        channels = (self.channels,) if isinstance(self.channels, str) else tuple(self.channels)
        if len(channels) != c:
            raise AcquisitionError(f"channels lists {len(channels)} names {channels} but images have {c} channels")
        bad = [ch for ch in channels if ch not in CHANNELS]
        if bad:
            raise AcquisitionError(f"unknown channel name(s) {bad}; valid names are {CHANNELS}")
        if len(set(channels)) != len(channels):
            raise AcquisitionError(f"channels has repeated names: {channels}")
        set_("channels", channels)

        light_dirs = np.asarray(self.light_dirs, dtype=np.float64)
        if light_dirs.shape != (k, 3):
            raise AcquisitionError(f"light_dirs must be ({k}, 3) for {k} images, got shape {light_dirs.shape}")
        if not np.all(np.isfinite(light_dirs)):
            raise AcquisitionError("light_dirs contain NaN or inf")
        norms = np.linalg.norm(light_dirs, axis=1)
        if np.any(norms < 1e-9):
            raise AcquisitionError(f"light_dirs rows {np.flatnonzero(norms < 1e-9).tolist()} are zero vectors")
        set_("light_dirs", _readonly(light_dirs / norms[:, None]))

        if self.light_intensities is not None:
            li = np.asarray(self.light_intensities, dtype=np.float64)
            if li.shape == (k,):
                li = np.repeat(li[:, None], c, axis=1)
            if li.shape != (k, c):
                raise AcquisitionError(f"light_intensities must be ({k},) or ({k}, {c}), got shape {li.shape}")
            if not np.all(np.isfinite(li)) or np.any(li <= 0):
                raise AcquisitionError("light_intensities must be finite and > 0")
            set_("light_intensities", _readonly(li))

        if self.exposure_times_s is not None:
            ex = self.exposure_times_s
            if not isinstance(ex, dict):
                ex = np.asarray(ex, dtype=np.float64).ravel()
                if ex.shape != (c,):
                    raise AcquisitionError(f"exposure_times_s must have one value per channel ({c}), got {ex.shape}")
                ex = dict(zip(channels, ex.tolist()))
            unknown = set(ex) - set(channels)
            if unknown:
                raise AcquisitionError(f"exposure_times_s names channels {sorted(unknown)} not in {channels}")
            for ch, t in ex.items():
                if not np.isfinite(t) or t <= 0:
                    raise AcquisitionError(f"exposure_times_s[{ch!r}] = {t} must be finite and > 0")
            set_("exposure_times_s", {ch: float(ex[ch]) for ch in channels if ch in ex})

        if self.pixel_size_mm is not None:
            ps = float(self.pixel_size_mm)
            if not np.isfinite(ps) or ps <= 0:
                raise AcquisitionError(f"pixel_size_mm = {self.pixel_size_mm} must be finite and > 0")
            set_("pixel_size_mm", ps)

        if self.mask is not None:
            m = np.asarray(self.mask)
            if m.shape != (h, w):
                raise AcquisitionError(f"mask must be ({h}, {w}) like the images, got shape {m.shape}")
            m = m.astype(bool)
            if not m.any():
                raise AcquisitionError("mask selects no pixel")
            set_("mask", _readonly(m))

        if self.polariser is not None:
            pol = (self.polariser,) * k if isinstance(self.polariser, str) else tuple(self.polariser)
            if len(pol) != k:
                raise AcquisitionError(f"polariser must give one state per light image ({k}), got {len(pol)}")
            bad = sorted({s for s in pol if s not in POLARISER_STATES})
            if bad:
                raise AcquisitionError(f"unknown polariser state(s) {bad}; valid are {POLARISER_STATES}")
            set_("polariser", pol)

        if not isinstance(self.metadata, AcquisitionMetadata):
            set_("metadata", AcquisitionMetadata.from_dict(self.metadata))
        if self.ground_truth is not None:
            gshape = self.ground_truth.shape
            if gshape is not None and gshape != (h, w):
                raise AcquisitionError(f"ground_truth is {gshape} but images are {(h, w)}")

        if self.saturation_level is None and images.dtype.kind == "u":
            set_("saturation_level", float(np.iinfo(images.dtype).max))
        elif self.saturation_level is not None:
            set_("saturation_level", float(self.saturation_level))

    # ------------------------------------------------------------------ views
    @property
    def n_lights(self) -> int:
        return self.images.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of every image."""
        return self.images.shape[1:3]

    @property
    def available_channels(self) -> tuple[str, ...]:
        """Channels that can be reconstructed: the stored ones plus ``"grey"`` when red, green, blue exist."""
        extra = (DERIVED_GREY,) if all(c in self.channels for c in GREY_WEIGHTS) else ()
        return self.channels + extra

    def resolve_channels(self, channels: str | list[str] | tuple[str, ...] = "all") -> tuple[str, ...]:
        """Validate a channel request. ``"all"`` means every stored channel (not the derived grey)."""
        if isinstance(channels, str):
            channels = self.channels if channels == "all" else (channels,)
        out = tuple(channels)
        bad = [c for c in out if c not in self.available_channels]
        if bad or not out:
            raise AcquisitionError(
                f"channel(s) {bad or out} not in this acquisition; available: {self.available_channels} or 'all'")
        return out

    def raw_stack(self, channel: str) -> np.ndarray:
        """Raw images of one stored channel, (K, H, W), in the stored dtype."""
        if channel not in self.channels:
            raise AcquisitionError(f"channel {channel!r} not stored; stored channels: {self.channels}")
        return self.images[..., self.channels.index(channel)]

    def normalised_stack(self, channel: str) -> np.ndarray:
        """Linear images of one channel divided by light intensity and exposure time.

        Returns
        -------
        (K, H, W) float32 ndarray
            For ``"grey"``, the BT.709-weighted sum of the normalised red, green and blue stacks.
        """
        if channel == DERIVED_GREY and channel not in self.channels:
            self.resolve_channels(channel)
            return sum(w * self.normalised_stack(c) for c, w in GREY_WEIGHTS.items()).astype(np.float32)
        stack = self.raw_stack(channel).astype(np.float32)
        scale = np.ones(self.n_lights, dtype=np.float64)
        if self.light_intensities is not None:
            scale = scale * self.light_intensities[:, self.channels.index(channel)]
        if self.exposure_times_s and channel in self.exposure_times_s:
            scale = scale * self.exposure_times_s[channel]
        if not np.all(scale == 1.0):
            stack /= scale.astype(np.float32)[:, None, None]
        return stack

    def saturated(self, channel: str, *, fraction: float = 0.98) -> np.ndarray | None:
        """(K, H, W) bool: raw value ≥ ``fraction`` × saturation level, or None if no level is known."""
        if self.saturation_level is None:
            return None
        if channel == DERIVED_GREY and channel not in self.channels:
            return np.any([self.saturated(c, fraction=fraction) for c in GREY_WEIGHTS], axis=0)
        raw = self.raw_stack(channel)
        level = fraction * self.saturation_level
        if raw.dtype.kind == "u":  # compare in the image's own integer type: no float copy of the stack
            level = min(int(np.ceil(level)), np.iinfo(raw.dtype).max)
        return raw >= raw.dtype.type(level)

    def with_pixel_size(self, pixel_size_mm: float) -> "Acquisition":
        """A copy with another pixel size; a true height is rescaled with it (slopes stay the same).

        The true height is in the acquisition's unit: mm with a pixel size, pixels without; so it is
        multiplied by ``new / old`` (or by ``new`` when there was none).
        """
        gt = self.ground_truth
        if gt is not None and gt.height_mm is not None:
            factor = float(pixel_size_mm) / (self.pixel_size_mm or 1.0)
            gt = dataclasses.replace(gt, height_mm=gt.height_mm * np.float32(factor))
        return self.replace(pixel_size_mm=pixel_size_mm, ground_truth=gt)

    def replace(self, **changes: Any) -> "Acquisition":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view (the caller's array keeps its own flags; no copy)."""
    v = np.asarray(a).view()
    v.flags.writeable = False
    return v


def _as_float32(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a)):
        raise AcquisitionError(f"{name} contains NaN or inf")
    return a
