"""The ``"opencv"`` camera backend: ``cv2.VideoCapture`` (UVC webcams and industrial UVC cameras, or a video file).

Public objects
--------------
OpenCVCamera   a :class:`~.camera_base.Camera` over ``cv2.VideoCapture`` (cv2 imported when it opens)
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from .camera_base import DEFAULT_EXPOSURE_US, Camera, CameraError, CameraInfo

__all__ = ["OpenCVCamera"]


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
        if isinstance(self.device, str):
            try:  # OpenCV takes the name as UTF-8 and crashes (signal 11) on one that is not: refuse it first
                self.device.encode("utf-8")
            except UnicodeEncodeError:
                raise CameraError(f"{name}: OpenCV cannot open a file whose name is not valid UTF-8; rename it",
                                  device=name) from None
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
