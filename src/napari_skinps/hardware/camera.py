"""Cameras of the rig: one small interface, backends chosen by name (Qt-free).

Public objects
--------------
Camera            abstract base: ``open``/``close``/context manager, ``info``, settable ``exposure_us``, ``grab``
CameraInfo        frozen record: backend, model, serial, shape, channels, dtype, bit depth
Frame             one grabbed image with its timestamp, exposure, colour, sequence number and backend details
CameraError       base of the camera errors (device missing, read failure, end of a replay, …)
CameraTimeout     no frame in time (also a ``TimeoutError``)
ReplayExhausted   a replay camera has returned every stored frame (also an ``EOFError``)
OpenCVCamera      ``"opencv"``: ``cv2.VideoCapture`` (UVC webcams and industrial UVC cameras, or a video file)
ReplayCamera      ``"replay"``: frames from disk (an image folder or a ``.skinps.tif`` acquisition) or memory
CAMERA_BACKENDS   backend name → factory; ``register_backend`` adds one, ``open_camera(name, **options)`` opens
SimulatedCamera   ``"simulated"``: the simulated rig (:mod:`.camera_sim`; imported lazily)

Adding a vendor SDK (e.g. Allied Vision Vimba X through ``vmbpy``) needs no change here: subclass
:class:`Camera` in its own module, importing the SDK inside ``_open``, and either call
``register_backend("vimba", VimbaCamera)`` or declare it as an entry point in the group
``napari_skinps.cameras`` of the package that provides it (loaded on the first unknown name).

Conventions: images are (H, W) for monochrome sensors (or one colour plane) and (H, W, 3) RGB otherwise, raw
counts (``uint8`` up to 8 bits, ``uint16`` above); exposures are in µs; timestamps are ``time.monotonic()`` s.
Argument errors (a negative exposure, an unknown colour) are ``ValueError``; failures of the device or the
source are :class:`CameraError`, whose message names the device.
"""

from __future__ import annotations

import abc
import math
import os
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SkinpsError
from .protocol import check_colour

__all__ = [
    "CAMERA_BACKENDS",
    "ENTRY_POINT_GROUP",
    "Camera",
    "CameraError",
    "CameraInfo",
    "CameraTimeout",
    "Frame",
    "OpenCVCamera",
    "ReplayCamera",
    "ReplayExhausted",
    "SimulatedCamera",
    "create_camera",
    "open_camera",
    "register_backend",
]

#: Entry-point group in which other packages can declare camera backends (name → Camera subclass/factory).
ENTRY_POINT_GROUP = "napari_skinps.cameras"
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
        raise ValueError(f"exposure_us must be a finite number of microseconds > 0; got {exposure_us!r}")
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


# ------------------------------------------------------------------------------------------------- OpenCV
def _opencv_api_name(cv2, api: int | None) -> str:
    if api is None:
        return "auto"
    for name in dir(cv2):
        if name.startswith("CAP_") and getattr(cv2, name) == api and not name.startswith("CAP_PROP"):
            return name[4:]
    return str(api)


class OpenCVCamera(Camera):
    """A UVC camera (or a video file) through ``cv2.VideoCapture``.

    Parameters
    ----------
    device : int or str
        Camera index (``0`` = ``/dev/video0`` on Linux), a device path, or a video file / URL.
    api : int, optional
        OpenCV backend (``cv2.CAP_V4L2``, ``cv2.CAP_DSHOW``, ``cv2.CAP_MSMF``, …); default: OpenCV chooses.
    shape : (int, int), optional
        Requested (height, width).
    exposure_us : float
        Initial exposure.
    grey : bool
        Return (H, W) luminance instead of (H, W, 3) RGB.
    warmup_frames : int
        Frames read and discarded after opening (auto-adjusting cameras deliver dark first frames).
    capture_factory : callable, optional
        ``(device, api) -> VideoCapture-like`` (tests; default ``cv2.VideoCapture``).

    Notes
    -----
    Opening reads one frame to learn the image size (the first frame of a video file is therefore skipped).
    Exposure goes through ``CAP_PROP_EXPOSURE``, whose unit depends on the OpenCV backend: V4L2 takes
    ``exposure_absolute`` in units of 100 µs; DirectShow and Media Foundation take log2(seconds) (rounded to an
    integer by most drivers). Auto exposure is switched off first. Cameras (and files) that refuse it give a
    one-time warning, and ``frame.meta["exposure_applied"]`` is False. The timestamp is taken when the frame is
    read (``VideoCapture`` does not report the exposure start).
    """

    backend = "opencv"

    def __init__(self, device: int | str = 0, *, api: int | None = None, shape: tuple[int, int] | None = None,
                 exposure_us: float = DEFAULT_EXPOSURE_US, grey: bool = False, warmup_frames: int = 0,
                 capture_factory: Callable[[Any, int | None], Any] | None = None):
        super().__init__(exposure_us=exposure_us)
        self.device = device
        self.api, self.shape, self.grey, self.warmup_frames = api, shape, bool(grey), int(warmup_frames)
        self._factory = capture_factory
        self._cap = None
        self._exposure_applied = False
        self._warned = False
        self._cv2 = None

    def _device_name(self) -> str:
        dev = self.device
        if isinstance(dev, int) and os.name == "posix":
            return f"OpenCV camera {dev} (/dev/video{dev})"
        return f"OpenCV camera {dev!r}"

    def _open(self) -> CameraInfo:
        import cv2

        self._cv2 = cv2
        name = self._device_name()
        factory = self._factory or (lambda dev, api: cv2.VideoCapture(dev) if api is None
                                    else cv2.VideoCapture(dev, api))
        try:
            cap = factory(self.device, self.api)
        except Exception as exc:  # cv2.error, OSError from a custom factory
            raise CameraError(f"{name}: cannot open ({exc})", device=name) from exc
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            raise CameraError(f"{name}: no such camera or it cannot be opened (backend "
                              f"{_opencv_api_name(cv2, self.api)}); check that it is plugged in, that no other "
                              "program uses it and (Linux) that you are in the 'video' group", device=name)
        self._cap = cap
        try:
            if self.shape is not None:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(self.shape[0]))
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(self.shape[1]))
            for _ in range(self.warmup_frames):
                cap.read()
            image = self._read(name)
        except BaseException:
            cap.release()
            self._cap = None
            raise
        backend = cap.getBackendName() if hasattr(cap, "getBackendName") else "?"
        bits = 8 if image.dtype == np.uint8 else 16
        return CameraInfo(self.backend, f"UVC camera via OpenCV {backend}", str(self.device),
                          tuple(image.shape[:2]), 1 if image.ndim == 2 else 3, str(image.dtype), bits, name)

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _apply_exposure(self, exposure_us: float) -> None:
        cv2 = self._cv2
        api = self._cap.getBackendName().upper() if hasattr(self._cap, "getBackendName") else ""
        if api in ("DSHOW", "MSMF"):
            auto, value = 0.25, float(round(math.log2(exposure_us * 1e-6)))
        else:  # V4L2 (and others that follow it): manual mode = 1, exposure_absolute in 100 µs
            auto, value = 1.0, max(1.0, round(exposure_us / 100.0))
        self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, auto)
        self._exposure_applied = bool(self._cap.set(cv2.CAP_PROP_EXPOSURE, value))
        if not self._exposure_applied and not self._warned:
            self._warned = True
            warnings.warn(f"{self._device_name()}: the camera does not accept CAP_PROP_EXPOSURE; frames are taken "
                          "with its own exposure", RuntimeWarning, stacklevel=3)

    def _read(self, name: str) -> np.ndarray:
        ok, image = self._cap.read()
        if not ok or image is None:
            raise CameraError(f"{name}: no frame (camera unplugged, stream ended or read timed out)", device=name)
        image = np.asarray(image)
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[..., 0]
        if image.ndim == 3:
            if self.grey:
                image = self._cv2.cvtColor(image, self._cv2.COLOR_BGR2GRAY if image.shape[2] == 3
                                           else self._cv2.COLOR_BGRA2GRAY)
            else:
                image = image[..., 2::-1]  # BGR(A) → RGB
        return np.ascontiguousarray(image)

    def _grab(self, colour):
        name = self._device_name()
        image = self._read(name)
        t = time.monotonic()
        return (self._select(image, colour, name), t, self._exposure_us, colour,
                {"exposure_applied": self._exposure_applied})


# ------------------------------------------------------------------------------------------------- replay
class ReplayCamera(Camera):
    """Frames from disk (or memory) in their stored order, to re-run a capture.

    Parameters
    ----------
    source : path or sequence of arrays
        An image folder (every ``.png``/``.tif``/… file sorted by name with numbers in natural order, files
        named ``*mask*`` skipped), a ``.skinps.tif`` acquisition (frames light by light, channel by channel:
        (0, red), (0, green), …, each an (H, W) plane labelled with its colour and exposure), or arrays.
    colours : sequence of str, optional
        Colour of each frame of a folder or array list (checked by ``grab(colour=…)``).
    loop : bool
        Start again after the last frame instead of raising :class:`ReplayExhausted`.
    bit_depth : int, optional
        Significant bits reported in :attr:`info` (e.g. 12 for a 12-bit camera's uint16 files); default: from
        an acquisition's ``saturation_level``, else the dtype's size.
    """

    backend = "replay"

    def __init__(self, source: str | os.PathLike | Sequence[np.ndarray], *, colours: Sequence[str] | None = None,
                 loop: bool = False, bit_depth: int | None = None, exposure_us: float = DEFAULT_EXPOSURE_US):
        super().__init__(exposure_us=exposure_us)
        self.source, self.loop, self.bit_depth = source, bool(loop), bit_depth
        self._saturation_level: float | None = None
        self._colours = None if colours is None else [None if c is None else check_colour(c) for c in colours]
        self._frames: list[tuple[np.ndarray, str | None, float | None]] = []
        self._position = 0

    def _device_name(self) -> str:
        if isinstance(self.source, (str, os.PathLike)):
            return f"replay of {os.fspath(self.source)}"
        return f"replay of {len(self.source)} in-memory frames"

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    @property
    def position(self) -> int:
        """Index of the next frame to be returned."""
        return self._position

    def rewind(self) -> None:
        self._position = 0

    def _load(self, name: str) -> tuple[list, str]:
        src = self.source
        if not isinstance(src, (str, os.PathLike)):
            return [(np.asarray(a), None, None) for a in src], "in-memory frames"
        from ..io import native as io  # lazy: tifffile / cv2 only when replaying from disk

        path = Path(src)
        if path.is_dir():
            files = sorted((p for p in path.iterdir() if p.suffix.lower() in io._IMAGE_EXTS
                            and "mask" not in p.name.lower()), key=io._natural_key)
            return [(io.read_image(f), None, None) for f in files], f"image folder {path.name}"
        if path.is_file() and path.name.endswith((".tif", ".tiff")):
            acq = io.read_acquisition(path)
            self._saturation_level = acq.saturation_level
            ex = acq.exposure_times_s or {}
            frames = [(acq.images[k, ..., c], ch, ex[ch] * 1e6 if ch in ex else None)
                      for k in range(acq.n_lights) for c, ch in enumerate(acq.channels)]
            return frames, f"acquisition {path.name}"
        raise CameraError(f"{name}: not an image folder or a .skinps.tif acquisition (no such folder or file?)",
                          device=name)

    def _open(self) -> CameraInfo:
        name = self._device_name()
        try:
            frames, model = self._load(name)
        except CameraError:
            raise
        except Exception as exc:  # AcquisitionError, OSError, decoding errors
            raise CameraError(f"{name}: cannot read ({exc})", device=name) from exc
        if not frames:
            raise CameraError(f"{name}: no frames to replay", device=name)
        shapes = {f[0].shape for f in frames}
        dtypes = {f[0].dtype for f in frames}
        if len(shapes) != 1 or len(dtypes) != 1 or frames[0][0].ndim not in (2, 3):
            raise CameraError(f"{name}: frames differ in shape or dtype or are not images "
                              f"(shapes {sorted(shapes)}, dtypes {sorted(map(str, dtypes))})", device=name)
        if self._colours is not None:
            if len(self._colours) != len(frames):
                raise ValueError(f"colours lists {len(self._colours)} names for {len(frames)} frames of {name}")
            frames = [(a, c, e) for (a, _, e), c in zip(frames, self._colours)]
        self._frames, self._position = frames, 0
        first = frames[0][0]
        bits = first.dtype.itemsize * 8 if first.dtype.kind in "ui" else 32
        if self._saturation_level:
            bits = max(1, math.ceil(math.log2(float(self._saturation_level) + 1)))
        if self.bit_depth is not None:
            bits = int(self.bit_depth)
        return CameraInfo(self.backend, f"replay of {model}", "", tuple(first.shape[:2]),
                          1 if first.ndim == 2 else first.shape[2], str(first.dtype), bits, name)

    def _grab(self, colour):
        name = self._device_name()
        if self._position >= len(self._frames):
            if not self.loop:
                raise ReplayExhausted(f"{name}: all {len(self._frames)} frames have been returned "
                                      "(rewind() to start again)", device=name)
            self._position = 0
        index = self._position
        image, stored_colour, exposure = self._frames[index]
        if colour is not None and stored_colour is not None and colour != stored_colour:
            raise CameraError(f"{name}: frame {index} was taken in {stored_colour}, not {colour}; the replayed "
                              "sequence differs from the recorded one", device=name)
        self._position += 1
        image = self._select(image, colour if stored_colour is None else None, name)
        return (image, time.monotonic(), exposure if exposure is not None else self._exposure_us,
                stored_colour or colour, {"source_index": index})


# ------------------------------------------------------------------------------------------------- registry
def _simulated(**options) -> Camera:
    from .camera_sim import SimulatedCamera

    return SimulatedCamera(**options)


#: Backend name → factory (a Camera subclass or a callable returning a Camera), see :func:`register_backend`.
CAMERA_BACKENDS: dict[str, Callable[..., Camera]] = {
    "opencv": OpenCVCamera,
    "replay": ReplayCamera,
    "simulated": _simulated,
}


def register_backend(name: str, factory: Callable[..., Camera], *, replace: bool = False) -> None:
    """Add a camera backend (e.g. a vendor SDK) under ``name``; ``replace=True`` to redefine one."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"backend name must be a non-empty string; got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory must be a Camera subclass or a callable; got {factory!r}")
    if name in CAMERA_BACKENDS and not replace:
        raise ValueError(f"camera backend {name!r} is already registered; pass replace=True to redefine it")
    CAMERA_BACKENDS[name] = factory


def _load_entry_points() -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in CAMERA_BACKENDS:
            try:
                CAMERA_BACKENDS[ep.name] = ep.load()
            except Exception as exc:  # a broken plug-in must not break the built-in backends
                warnings.warn(f"camera backend {ep.name!r} ({ep.value}) failed to load: {exc}", RuntimeWarning,
                              stacklevel=3)


def create_camera(backend: str, **options) -> Camera:
    """A closed camera of ``backend`` built with ``options``; an unknown name lists the valid ones."""
    if backend not in CAMERA_BACKENDS:
        _load_entry_points()
    if backend not in CAMERA_BACKENDS:
        raise ValueError(f"camera backend must be one of {sorted(CAMERA_BACKENDS)}; got {backend!r}")
    return CAMERA_BACKENDS[backend](**options)


def open_camera(backend: str, **options) -> Camera:
    """:func:`create_camera` and :meth:`Camera.open`: ``with open_camera("opencv", device=0) as cam: …``."""
    return create_camera(backend, **options).open()


def __getattr__(name: str):
    if name == "SimulatedCamera":
        from .camera_sim import SimulatedCamera

        return SimulatedCamera
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
