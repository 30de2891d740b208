"""The rig as the CLI and the dock open it: a controller (real or simulated), a camera, and its calibration.

Public objects
--------------
Rig                       an open controller + camera (+ the simulator serving them); what a capture needs
open_rig                  open a rig from a port (or the simulator) and a camera spec
parse_camera_spec         ``"sim"``, ``"opencv:0"``, ``"replay:DIR"``, ``"<backend>:<device>"`` → (backend, options)
list_controller_ports     serial ports (``serial.tools.list_ports``) and ``"simulator"``
CaptureCalibration        light directions, intensities, exposures and pixel size a capture uses, and its reference
load_capture_calibration  read them from a rig calibration ``.json`` or an earlier ``.skinps.tif`` acquisition
SIMULATOR                 the port name of the simulated controller
RigGeometry               where the LEDs are (ring radius and height above the skin, mm): near point LEDs for the
                          simulated rig, recorded with its captures (``extra["near_light_leds"]``, ``<name>.leds.txt``)

Without a calibration the simulated rig uses its own (exact) light directions; a real rig falls back to the
nominal ring of the thesis rig (4 LEDs at 40° slant) and says so in the acquisition's metadata.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..acquisition import GroundTruth
from ..errors import InputNotFoundError
from .camera import Camera, CameraSettingError, camera_backends, create_camera
from .capture_records import CaptureSetupError
from .led_controller import LedController
from .sim_server import SimulatorServer
from .simulator import DeviceSimulator

__all__ = ["SIMULATOR", "CaptureCalibration", "Rig", "RigGeometry", "list_controller_ports", "load_capture_calibration",
           "open_rig", "parse_camera_spec"]

#: Port name that stands for the simulated controller (``--simulate`` on the CLI).
SIMULATOR = "simulator"
#: Nominal light ring of the rig when no calibration is given: (n, slant in degrees).
NOMINAL_SLANT_DEG = 40.0
#: Camera options of the simulated rig: 12 bits, full scale at 4 ms for a white surface (skin ≈ half scale
#: with the default exposures).
SIM_CAMERA_OPTIONS = {"bit_depth": 12, "full_scale_exposure_us": 4000}


@dataclass(frozen=True)
class RigGeometry:
    """The LED ring of the rig: ``n_leds`` LEDs at ``ring_radius_mm`` from the camera axis and ``height_mm``
    above the skin's working plane, the first at azimuth ``azimuth0_deg`` (x right, counter-clockwise), each
    aimed at the patch centre with emission anisotropy ``mu`` (1: a Lambertian emitter such as the LZC-A0MD40
    without optics). Intensity ``distance²``: every LED gives irradiance 1 at the centre, facing it."""

    ring_radius_mm: float
    height_mm: float
    n_leds: int = 4
    azimuth0_deg: float = 0.0
    mu: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.ring_radius_mm) and self.ring_radius_mm >= 0 and np.isfinite(self.height_mm)
                and self.height_mm > 0 and int(self.n_leds) >= 1):
            raise CaptureSetupError(f"rig geometry needs ring_radius_mm >= 0, height_mm > 0 and n_leds >= 1; got "
                                    f"{self.ring_radius_mm}, {self.height_mm}, {self.n_leds}")

    def leds(self) -> tuple:
        """The LEDs (:class:`~napari_skinps.reconstruction.near_light.LED`), camera frame, mm."""
        from ..reconstruction.near_light import led_ring

        distance = float(np.hypot(self.ring_radius_mm, self.height_mm))
        slant = float(np.degrees(np.arctan2(self.ring_radius_mm, self.height_mm)))
        return led_ring(int(self.n_leds), distance_mm=distance, slant_deg=slant, mu=self.mu,
                        azimuth0_deg=self.azimuth0_deg)


@dataclass(frozen=True, eq=False)
class CaptureCalibration:
    """What a capture takes from a calibration.

    ``reference``: the rig calibration file saved as ``metadata.calibration`` (so that
    ``calibration.file.ensure_calibrated`` applies its crosstalk, flat field, lights and pixel size to the raw
    images later), ``""`` when the values come from an earlier acquisition; ``source``: the file read;
    ``file_id``: its ``calibration_id``; ``light_dirs`` (K, 3) toward each LED, camera frame;
    ``light_intensities`` colour → (K,) relative intensities; ``exposures_us`` colour → µs; ``pixel_size_mm``.
    """

    source: str
    reference: str = ""
    file_id: str = ""
    light_dirs: np.ndarray | None = None
    light_intensities: dict = field(default_factory=dict)
    exposures_us: dict = field(default_factory=dict)
    pixel_size_mm: float | None = None

    def intensities_for(self, colours) -> np.ndarray | None:
        """(K, C) intensities for ``colours`` (1 where the calibration has none), or None if it has none."""
        if not self.light_intensities or self.light_dirs is None:
            return None
        ones = np.ones(len(self.light_dirs))
        return np.stack([np.asarray(self.light_intensities.get(c, ones), float) for c in colours], axis=1)

    def record(self) -> dict:
        """What goes into the acquisition's ``metadata.extra["capture_calibration"]``."""
        return {"source": self.source, "id": self.file_id, "exposures_us": dict(self.exposures_us),
                "lights": self.light_dirs is not None, "pixel_size_mm": self.pixel_size_mm}


def _per_channel(intensities, channels) -> dict:
    if intensities is None or channels is None:
        return {}
    li = np.asarray(intensities, dtype=np.float64)
    return {c: li[:, i] for i, c in enumerate(channels)} if li.ndim == 2 else dict.fromkeys(channels, li)


def load_capture_calibration(path: str | os.PathLike) -> CaptureCalibration:
    """Read light directions, intensities, exposures and pixel size for a capture.

    Parameters
    ----------
    path : path-like
        A rig calibration ``.json`` (``skinps calibrate``, :mod:`napari_skinps.calibration.file`: its lights,
        exposure balance and pixel scale; it becomes the acquisition's ``metadata.calibration``), or an earlier
        ``.skinps.tif`` acquisition whose ``light_dirs``, ``light_intensities``, ``exposure_times_s`` and
        ``pixel_size_mm`` are reused (recorded as the source; ``metadata.calibration`` stays empty).
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"calibration {path}: no such file")
    if path.suffix.lower() == ".json":
        from ..calibration.file import calibration_id, read_calibration

        cal = read_calibration(path)
        exposures = {} if cal.exposure is None else {c: int(round(t * 1e6))
                                                     for c, t in cal.exposure.exposure_times_s.items()}
        ref = str(path.resolve())  # absolute: the acquisition must find it from any working folder
        return CaptureCalibration(ref, ref, calibration_id(path), cal.light_dirs,
                                  _per_channel(cal.light_intensities, cal.channels), exposures, cal.pixel_size_mm)
    if not path.name.lower().endswith((".skinps.tif", ".skinps.tiff")):
        raise CaptureSetupError(f"calibration {path}: expected a rig calibration .json (skinps calibrate) or an "
                                "earlier .skinps.tif acquisition")
    from ..io.native import read_acquisition

    acq = read_acquisition(path)
    ex = {c: int(round(t * 1e6)) for c, t in (acq.exposure_times_s or {}).items()}
    return CaptureCalibration(str(path), "", "", np.asarray(acq.light_dirs),
                              _per_channel(acq.light_intensities, acq.channels), ex, acq.pixel_size_mm)


def parse_camera_spec(spec: str) -> tuple[str, dict]:
    """``"sim"``/``"simulated"`` → ``("simulated", {})``; ``"opencv:0"`` → ``("opencv", {"device": 0})``;
    ``"replay:DIR"`` → ``("replay", {"source": "DIR"})``; ``"<backend>:<device>"`` for other registered
    backends (e.g. a vendor SDK) → ``(backend, {"device": …})``."""
    if not isinstance(spec, str) or not spec.strip():
        raise CameraSettingError(f"camera must be 'sim', 'opencv:<index or path>' or 'replay:<folder or file>'; "
                                 f"got {spec!r}")
    name, _, arg = spec.strip().partition(":")
    name = "simulated" if name in ("sim", "simulated") else name
    if name not in camera_backends():
        raise CameraSettingError(f"camera {spec!r}: backend must be one of {sorted([*camera_backends(), 'sim'])}; "
                                 "e.g. 'sim', 'opencv:0', 'replay:captures/'")
    if name == "simulated":
        return name, {}
    if name == "replay":
        if not arg:
            raise CameraSettingError(f"camera {spec!r}: give the folder or .skinps.tif to replay, e.g. 'replay:DIR'")
        return name, {"source": arg}
    device: int | str = int(arg) if arg.isdigit() else (arg or 0)
    return name, {"device": device}


def list_controller_ports() -> list[str]:
    """Serial device names (``/dev/ttyACM0``, ``COM3``, …) and, last, :data:`SIMULATOR`."""
    from serial.tools import list_ports

    return [p.device for p in sorted(list_ports.comports(), key=lambda p: p.device)] + [SIMULATOR]


@dataclass(eq=False)
class Rig:
    """An open controller and camera; close it (or use it as a context manager).

    ``server``: the simulator serving the controller (None for hardware); ``light_dirs`` (K, 3) and
    ``pixel_size_mm`` the capture records; ``calibration`` the :class:`CaptureCalibration` used (or None);
    ``ground_truth``: the simulated rig's surface (None for hardware); ``leds``: near LEDs
    (:meth:`RigGeometry.leds`) the captures record, or None.
    """

    controller: LedController
    camera: Camera
    server: SimulatorServer | None = None
    light_dirs: np.ndarray | None = None
    pixel_size_mm: float | None = None
    calibration: CaptureCalibration | None = None
    ground_truth: GroundTruth | None = None
    leds: tuple | None = None

    @property
    def exposures_us(self) -> dict:
        """Exposures per colour from the calibration (empty without one), µs."""
        return {} if self.calibration is None else dict(self.calibration.exposures_us)

    def capture(self, plan=None, **options):
        """:func:`~.sequence.capture` with this rig's controller, camera, lights, pixel size, calibration
        reference and ground truth; ``options`` are the other keyword arguments (``output``, ``metadata``,
        ``abort``, ``progress``, ``set_polariser``, ``analyser``)."""
        from .capture_records import CapturePlan
        from .sequence import capture

        from ..acquisition import AcquisitionMetadata

        plan = plan or CapturePlan()
        dirs = self.light_dirs[list(plan.lights)]
        cal = self.calibration
        li = None if cal is None else cal.intensities_for(plan.colours)
        meta = options.pop("metadata", None) or AcquisitionMetadata()
        if cal is not None:
            meta = dataclasses.replace(meta, extra={**meta.extra, "capture_calibration": cal.record()})
        if self.leds is not None:  # where the near LEDs are, for near-light reconstruction (leds.txt rows)
            from ..reconstruction.near_light import leds_rows

            rows = leds_rows([self.leds[i] for i in plan.lights])
            meta = dataclasses.replace(meta, extra={**meta.extra, "near_light_leds": rows})
        motion = getattr(getattr(self.camera, "scene", None), "motion", None)
        if motion is not None:  # the simulated skin's pose at each frame's modelled mid-exposure: the true motion
            meta = dataclasses.replace(meta, extra={**meta.extra, "simulated_motion": _true_motion(
                plan, motion, self.camera.timing)})
        reset = getattr(self.camera, "reset_clock", None)  # the simulated skin's motion starts with the capture
        if callable(reset):
            reset()
        turn = getattr(self.camera, "set_polariser", None)  # a camera turning its own analyser (simulated rig)
        if callable(turn):
            turn("none")  # an unpolarised plan never sees a state left over from an earlier capture
        try:
            result = capture(self.controller, self.camera, plan, light_dirs=dirs,
                             light_intensities=None if li is None else li[list(plan.lights)],
                             pixel_size_mm=self.pixel_size_mm, ground_truth=self.ground_truth, metadata=meta,
                             calibration="" if cal is None else cal.reference, **options)
            if self.leds is not None and result.path is not None:
                from ..reconstruction.near_light import write_leds_txt

                write_leds_txt(leds_txt_for(result.path), [self.leds[i] for i in plan.lights])
            return result
        finally:
            if callable(turn):
                turn("none")  # previews and later captures without polarisers

    @property
    def description(self) -> str:
        info = self.controller.info
        return (f"{info.name} {info.version} ({info.n_leds} LEDs{', motorised analyser' * info.analyser}) on "
                f"{self.controller.port}"
                f"{' [simulated]' if self.server is not None else ''}; camera {self.camera.info.model} "
                f"{self.camera.info.shape[1]}×{self.camera.info.shape[0]} {self.camera.info.bit_depth}-bit")

    def close(self) -> None:
        """Switch the LEDs off and close camera, controller and simulator (each even if another fails)."""
        for step in (lambda: self.controller.__exit__(None, None, None), self.camera.close,
                     (self.server.close if self.server is not None else lambda: None)):
            try:
                step()
            except Exception:  # noqa: BLE001 (closing must go on: a dead port must not keep the camera open)
                pass

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _true_motion(plan, motion, timing) -> dict:
    """``extra["simulated_motion"]``: the model and the pose ``(dx_px, dy_px, rotation_deg)`` of every frame relative
    to the capture's start (the ground truth's pose), at its modelled mid-exposure time."""
    from ..synthetic.motion import motion_track, relative_motion
    from .timing import modelled_frames

    times = [start + exposure / 2 for start, exposure, _ in modelled_frames(plan, timing)]
    track = relative_motion(motion_track([0.0, *times], motion), 0)[1:]
    return {"model": dataclasses.asdict(motion), "times_s": [round(t, 6) for t in times],
            "track_dx_dy_rot": track.round(6).tolist(), "reference": "capture start (the ground truth's pose)"}


def leds_txt_for(path: str | os.PathLike) -> Path:
    """``<name>.leds.txt`` beside the capture ``<name>.skinps.tif`` (``skinps reconstruct --near-light`` reads it)."""
    path = Path(path)
    name = path.name[: -len(".skinps.tif")] if path.name.endswith(".skinps.tif") else path.stem
    return path.with_name(name + ".leds.txt")


def open_rig(port: str | None, *, camera: str = "sim", calibration: str | os.PathLike | None = None,
             sim_settings=None, time_scale: float = 1.0, controller_options: dict | None = None,
             camera_options: dict | None = None, sim_analyser: bool = False,
             sim_geometry: RigGeometry | None = None) -> Rig:
    """Open the controller on ``port`` (:data:`SIMULATOR` for the simulated one, None to auto-detect) and the
    camera ``camera`` (:func:`parse_camera_spec`); ``calibration`` (:func:`load_capture_calibration`) gives
    light directions, intensities, exposures and pixel size. ``sim_settings`` (``SkinSampleSettings``) and
    ``time_scale`` (1: exposures take real time) configure the simulated rig; ``sim_analyser`` gives its
    controller a motorised analyser (``POL``; default False: the firmware's default build without one, where
    the simulated camera turns its own analyser when the operator is asked to). ``sim_geometry``: the simulated
    rig's LEDs are near point LEDs at these positions (the camera renders them with 1/r² falloff; captures record
    them); without it they are far lights on the settings' ring."""
    backend, options = parse_camera_spec(camera)
    simulate = port == SIMULATOR
    if backend == "simulated" and not simulate:
        raise CaptureSetupError("camera 'sim' (the simulated rig) needs the simulated controller: pass --simulate "
                                "(port 'simulator'), or choose a real camera such as 'opencv:0'")
    cal = None if calibration is None else load_capture_calibration(calibration)
    server = SimulatorServer(DeviceSimulator(time_scale=time_scale, analyser=sim_analyser)) if simulate else None
    cam = ctl = None
    try:
        ctl = LedController.open(server.url if simulate else port, **(controller_options or {}))
        if cal is not None and cal.light_dirs is not None and len(cal.light_dirs) != ctl.info.n_leds:
            raise CaptureSetupError(f"calibration {calibration} has {len(cal.light_dirs)} light directions but the LED "
                                    f"controller has {ctl.info.n_leds} LEDs; calibrate the lights of this rig")
        if backend == "simulated":
            options = {**SIM_CAMERA_OPTIONS, "settings": sim_settings, "device": server, **(camera_options or {})}
            if sim_geometry is not None:
                options["leds"] = sim_geometry.leds()
            if cal is not None and cal.light_dirs is not None:
                options["light_dirs"] = cal.light_dirs  # the scene follows the calibration too
        else:
            options = {**options, **(camera_options or {})}
        cam = create_camera(backend, **options).open()
        dirs = cal.light_dirs if cal is not None and cal.light_dirs is not None else None
        truth = None
        if backend == "simulated":
            dirs = cam.light_dirs if dirs is None else dirs
            truth = cam.ground_truth
        if dirs is None:
            from ..synthetic.rendering import light_ring  # the nominal ring of the thesis rig

            dirs = light_ring(ctl.info.n_leds, NOMINAL_SLANT_DEG)
        px = cal.pixel_size_mm if cal is not None and cal.pixel_size_mm else getattr(cam, "pixel_size_mm", None)
        leds = getattr(getattr(cam, "scene", None), "leds", None)
        return Rig(ctl, cam, server, np.asarray(dirs, float), px, cal, truth, leds)
    except BaseException:
        for closer in ((cam.close if cam is not None else None), (ctl.close if ctl is not None else None),
                       (server.close if server is not None else None)):
            if closer is not None:
                closer()
        raise
