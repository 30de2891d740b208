"""Cameras of the rig: one small interface, backends chosen by name (Qt-free).

Public objects
--------------
Camera, CameraInfo, Frame            the interface and its records (:mod:`.camera_base`)
CameraError, CameraTimeout, ReplayExhausted, CameraSettingError   its errors (:mod:`.camera_base`)
OpenCVCamera      ``"opencv"``: ``cv2.VideoCapture`` (UVC webcams and industrial UVC cameras, or a video file;
                  :mod:`.camera_opencv`)
ReplayCamera      ``"replay"``: frames from disk (an image folder or a ``.skinps.tif`` acquisition) or memory
                  (:mod:`.camera_replay`)
SimulatedCamera   ``"simulated"``: the simulated rig (:mod:`.camera_sim`; imported lazily)
CAMERA_BACKENDS   backend name → factory; ``register_backend`` adds one, ``camera_backends()`` lists them (with
                  the entry-point plug-ins), ``create_camera`` / ``open_camera(name, **options)`` build one

Adding a vendor SDK (e.g. Allied Vision Vimba X through ``vmbpy``) needs no change here: subclass
:class:`Camera` in its own module, importing the SDK inside ``_open``, and either call
``register_backend("vimba", VimbaCamera)`` or declare it as an entry point in the group
``napari_skinps.cameras`` of the package that provides it (loaded on the first unknown name, or by
:func:`camera_backends`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

from .camera_base import (
    DEFAULT_EXPOSURE_US,
    Camera,
    CameraError,
    CameraInfo,
    CameraSettingError,
    CameraTimeout,
    Frame,
    ReplayExhausted,
)
from .camera_opencv import OpenCVCamera
from .camera_replay import ReplayCamera

__all__ = [
    "CAMERA_BACKENDS",
    "DEFAULT_BACKEND",
    "DEFAULT_EXPOSURE_US",
    "ENTRY_POINT_GROUP",
    "Camera",
    "CameraError",
    "CameraInfo",
    "CameraSettingError",
    "CameraTimeout",
    "Frame",
    "OpenCVCamera",
    "ReplayCamera",
    "ReplayExhausted",
    "SimulatedCamera",
    "camera_backends",
    "create_camera",
    "open_camera",
    "register_backend",
]

#: Entry-point group in which other packages can declare camera backends (name → Camera subclass/factory).
ENTRY_POINT_GROUP = "napari_skinps.cameras"


def _simulated(**options) -> Camera:
    from .camera_sim import SimulatedCamera  # lazy: the renderer comes with it

    return SimulatedCamera(**options)


#: The backend a new capture dock starts with: the simulated rig, which needs no hardware.
DEFAULT_BACKEND = "simulated"
#: Backend name → factory (a Camera subclass or a callable returning a Camera), see :func:`register_backend`.
CAMERA_BACKENDS: dict[str, Callable[..., Camera]] = {
    "opencv": OpenCVCamera,
    "replay": ReplayCamera,
    DEFAULT_BACKEND: _simulated,
}
_entry_points_loaded = False


def register_backend(name: str, factory: Callable[..., Camera], *, replace: bool = False) -> None:
    """Add a camera backend (e.g. a vendor SDK) under ``name``; ``replace=True`` to redefine one."""
    if not isinstance(name, str) or not name:
        raise CameraSettingError(f"backend name must be a non-empty string; got {name!r}")
    if not callable(factory):
        raise CameraSettingError(f"factory must be a Camera subclass or a callable; got {factory!r}")
    if name in CAMERA_BACKENDS and not replace:
        raise CameraSettingError(f"camera backend {name!r} is already registered; pass replace=True to redefine it")
    CAMERA_BACKENDS[name] = factory


def _load_entry_points() -> None:
    global _entry_points_loaded
    from importlib.metadata import entry_points

    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in CAMERA_BACKENDS:
            try:
                CAMERA_BACKENDS[ep.name] = ep.load()
            except Exception as exc:  # a broken plug-in must not break the built-in backends
                warnings.warn(f"camera backend {ep.name!r} ({ep.value}) failed to load: {exc}", RuntimeWarning,
                              stacklevel=3)


def camera_backends() -> list[str]:
    """Sorted names of every backend, the plug-ins declared as entry points included (the CLI's and the dock's
    choices)."""
    if not _entry_points_loaded:
        _load_entry_points()
    return sorted(CAMERA_BACKENDS)


def create_camera(backend: str, **options) -> Camera:
    """A closed camera of ``backend`` built with ``options``; an unknown name lists the valid ones."""
    if backend not in CAMERA_BACKENDS:
        _load_entry_points()
    if backend not in CAMERA_BACKENDS:
        raise CameraSettingError(f"camera backend must be one of {sorted(CAMERA_BACKENDS)}; got {backend!r}")
    return CAMERA_BACKENDS[backend](**options)


def open_camera(backend: str, **options) -> Camera:
    """:func:`create_camera` and :meth:`Camera.open`: ``with open_camera("opencv", device=0) as cam: …``."""
    return create_camera(backend, **options).open()


def __getattr__(name: str):
    if name == "SimulatedCamera":
        from .camera_sim import SimulatedCamera

        return SimulatedCamera
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
