"""The camera interface of the rig: records, errors and the :class:`Camera` base every backend subclasses.

Public objects
--------------
Camera              abstract base: ``open``/``close``/context manager, ``info``, settable ``exposure_us``, ``grab``
CameraInfo          frozen record: backend, model, serial, shape, channels, dtype, bit depth
Frame               one grabbed image with its timestamp, exposure, colour, sequence number and backend details
CameraError         base of the camera errors (device missing, read failure, end of a replay, …)
CameraTimeout       no frame in time (also a ``TimeoutError``)
ReplayExhausted     a replay camera has returned every stored frame (also an ``EOFError``)
CameraSettingError  an argument is invalid (exposure, colours, backend name; also a ``ValueError``)

The backends (:mod:`.camera_opencv`, :mod:`.camera_replay`, :mod:`.camera_sim`) and their registry
(:mod:`.camera`) build on this module; import the public names from :mod:`.camera`.

Conventions: images are (H, W) for monochrome sensors (or one colour plane) and (H, W, 3) RGB otherwise, raw
counts (``uint8`` up to 8 bits, ``uint16`` above); exposures are in µs; timestamps are ``time.monotonic()`` s.
Argument errors (a negative exposure, an unknown colour) are :class:`CameraSettingError` (colours:
:class:`~.errors.ControllerArgumentError`, the protocol's check); failures of the device or the source are
:class:`CameraError`, whose message names the device.
"""

from __future__ import annotations

import abc
import math
import threading
from dataclasses import dataclass, field

import numpy as np

from ..errors import SkinpsError
from .protocol import check_colour

__all__ = ["DEFAULT_EXPOSURE_US", "Camera", "CameraError", "CameraInfo", "CameraSettingError", "CameraTimeout",
           "Frame", "ReplayExhausted"]

#: Exposure of a newly created camera, µs (the LED controller's power-up value).
DEFAULT_EXPOSURE_US = 10_000.0
RGB = ("red", "green", "blue")


# ------------------------------------------------------------------------------------------------- errors
class CameraError(SkinpsError):
    """A camera could not be opened or read; the message names the device. ``device`` attribute."""

    def __init__(self, message: str, *, device: str | None = None):
        super().__init__(message)
        self.device = device


class CameraTimeout(CameraError, TimeoutError):
    """No frame arrived within the timeout (e.g. a triggered camera that saw no trigger)."""


class ReplayExhausted(CameraError, EOFError):
    """A replay camera has returned all its frames (``rewind()`` starts again)."""



class CameraSettingError(CameraError, ValueError):
    """A camera argument is invalid (exposure, colours of a replay, backend name or factory); nothing was done."""


# ------------------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class CameraInfo:
    """What a camera is and what it returns.

    Parameters
    ----------
    backend : str
        Registry name (``"opencv"``, ``"replay"``, ``"simulated"``, …).
    model, serial : str
        As reported by the device (or a description of the source).
    shape : (int, int)
        Image height and width, px.
    channels : int
        1 (monochrome: images are (H, W)) or 3 (RGB: images are (H, W, 3)).
    dtype : str
        NumPy dtype of the images (``"uint8"``, ``"uint16"``, …).
    bit_depth : int
        Significant bits; the saturation value is ``2**bit_depth - 1``.
    device : str
        What was opened (index, path, URL), as used in error messages.
    """

    backend: str
    model: str
    serial: str
    shape: tuple[int, int]
    channels: int
    dtype: str
    bit_depth: int
    device: str = ""

    @property
    def saturation_level(self) -> int:
        """``2**bit_depth - 1``: the count at which the sensor (or the ADC) saturates."""
        return 2 ** self.bit_depth - 1


@dataclass(frozen=True, eq=False)
class Frame:
    """One grabbed image.

    Parameters
    ----------
    image : ndarray
        (H, W) or (H, W, 3) raw counts, read-only.
    timestamp_s : float
        ``time.monotonic()`` at the start of the exposure (or when the frame was read, if the backend does not
        know the start).
    exposure_us : float or None
        Integration time the frame was taken with (None if unknown).
    colour : str or None
        Colour the frame was asked for or lit with (``"red"``, …), None if none.
    sequence : int
        0, 1, 2, … per opened camera.
    meta : dict
        Backend details (simulated: lit dies and trigger count; replay: source index; opencv: exposure applied).
    """

    image: np.ndarray
    timestamp_s: float
    exposure_us: float | None
    colour: str | None
    sequence: int
    meta: dict = field(default_factory=dict)


def _check_exposure(exposure_us) -> float:
    try:
        value = float(exposure_us)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(exposure_us, bool) or not math.isfinite(value) or value <= 0:
        raise CameraSettingError(f"exposure_us must be a finite number of microseconds > 0; got {exposure_us!r}")
    return value


def _dtype_for(bit_depth: int) -> np.dtype:
    return np.dtype(np.uint8 if bit_depth <= 8 else np.uint16)


# ------------------------------------------------------------------------------------------------- base
class Camera(abc.ABC):
    """A camera; use it as a context manager (``with open_camera("replay", source=p) as cam: cam.grab()``).

    Subclasses implement ``_open`` (returning a :class:`CameraInfo`), ``_close``, ``_grab`` and optionally
    ``_apply_exposure``. The base class keeps the state, validates arguments and numbers the frames.
    """

    backend: str = "?"

    def __init__(self, *, exposure_us: float = DEFAULT_EXPOSURE_US):
        self._exposure_us = _check_exposure(exposure_us)
        self._info: CameraInfo | None = None
        self._sequence = 0
        self._lock = threading.RLock()

    # -- lifecycle -------------------------------------------------------------------------------------------
    def open(self) -> Camera:
        """Connect (idempotent); returns ``self``. Raises :class:`CameraError` if the device is unavailable."""
        with self._lock:
            if self._info is None:
                self._info = self._open()
                self._sequence = 0
                try:
                    self._apply_exposure(self._exposure_us)
                except BaseException:
                    self.close()
                    raise
            return self

    def close(self) -> None:
        """Release the device (idempotent)."""
        with self._lock:
            if self._info is not None:
                try:
                    self._close()
                finally:
                    self._info = None

    @property
    def is_open(self) -> bool:
        return self._info is not None

    def __enter__(self) -> Camera:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = f"{self._info.model} {self._info.shape}" if self._info else "closed"
        return f"<{type(self).__name__} {self.backend}: {state}>"

    @property
    def info(self) -> CameraInfo:
        """Model, serial, shape, dtype and bit depth (the camera must be open)."""
        self._require_open()
        return self._info

    # -- exposure --------------------------------------------------------------------------------------------
    @property
    def exposure_us(self) -> float:
        """Integration time, µs; setting it applies it to the device when open."""
        return self._exposure_us

    @exposure_us.setter
    def exposure_us(self, value: float) -> None:
        value = _check_exposure(value)
        with self._lock:
            if self._info is not None:
                self._apply_exposure(value)
            self._exposure_us = value

    # -- grabbing --------------------------------------------------------------------------------------------
    def grab(self, exposure_us: float | None = None, colour: str | None = None) -> Frame:
        """Take one frame.

        Parameters
        ----------
        exposure_us : float, optional
            Set this exposure first (it stays set); default: the current :attr:`exposure_us`.
        colour : str, optional
            ``"red"``, ``"green"``, ``"blue"``, ``"white"`` (or ``"R"`` …): on an RGB camera return that plane
            only ((H, W)); on a monochrome camera it labels the frame (the simulated rig checks it against the
            lit die), a replay checks it against the stored frame's colour.

        Returns
        -------
        Frame
            ``frame.image`` and ``frame.timestamp_s`` (+ exposure, colour, sequence, backend details).
        """
        colour = None if colour is None else check_colour(colour)
        with self._lock:
            self._require_open()
            if exposure_us is not None:
                self.exposure_us = exposure_us
            image, timestamp_s, exposure, colour, meta = self._grab(colour)
            image = np.asarray(image)
            image.flags.writeable = False
            frame = Frame(image, timestamp_s, exposure, colour, self._sequence, meta)
            self._sequence += 1
            return frame

    # -- for subclasses --------------------------------------------------------------------------------------
    @abc.abstractmethod
    def _open(self) -> CameraInfo:
        """Connect and describe the camera; raise :class:`CameraError` naming the device on failure."""

    def _close(self) -> None:
        """Release the device."""

    def _apply_exposure(self, exposure_us: float) -> None:
        """Send the exposure to the device (the default: nothing to send)."""

    @abc.abstractmethod
    def _grab(self, colour: str | None) -> tuple[np.ndarray, float, float | None, str | None, dict]:
        """``(image, timestamp_s, exposure_us, colour, meta)`` of one frame."""

    def _require_open(self) -> Camera:
        if self._info is None:
            raise CameraError(f"{self.backend} camera is not open; call open() or use it in a 'with' block",
                              device=self._device_name())
        return self

    def _device_name(self) -> str:
        return self.backend

    @staticmethod
    def _select(image: np.ndarray, colour: str | None, device: str) -> np.ndarray:
        """The plane of ``colour`` of an RGB image (monochrome images pass through)."""
        if colour is None or image.ndim == 2:
            return image
        if colour not in RGB:
            raise CameraError(f"{device}: an RGB image has no {colour!r} plane; ask for one of {RGB} or None",
                              device=device)
        return image[..., RGB.index(colour)]
