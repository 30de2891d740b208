"""Rig hardware: the LED controller's protocol, its driver, a simulator of it (Qt-free, pyserial only).

Public objects
--------------
LedController, find_controllers      driver (:mod:`.led_controller`; its transactions and reconnection:
                                     :mod:`.led_link`)
ControllerError, ControllerTimeout, ProtocolError, DeviceError, ConnectionLost, ControllerArgumentError
                                     its errors (:mod:`.errors`)
ControllerInfo, ControllerStatus, TriggerResult   its records (:mod:`.records`)
DeviceSimulator, TriggerRecord       the firmware's behaviour in Python (:mod:`.simulator`)
SimulatorServer, FAULTS              serve a simulator on a socket or pty, with fault injection (:mod:`.sim_server`)
ErrorCode, COLOURS, DIE_WAVELENGTH_NM, N_LEDS   protocol constants (:mod:`.protocol`, ``docs/protocol.md``)
capture, read_capture                the capture sequence, and reading its files (:mod:`.sequence`)
CapturePlan, CaptureFrame, CaptureResult, CaptureError, CaptureAborted, CaptureSetupError,
IncompleteCaptureError, capture_metadata   its records, errors and metadata (:mod:`.capture_records`)
Rig, open_rig, RigGeometry           controller + camera + calibration as the CLI and the dock open them; the LED ring's
                                     geometry (near LEDs of the simulated rig) (:mod:`.rig`)

Cameras: :mod:`.camera` (interface re-exported from :mod:`.camera_base`, the backend registry), backends
:mod:`.camera_opencv`, :mod:`.camera_replay`, :mod:`.camera_sim` (its scene: :mod:`.sim_scene`, far or near LEDs,
still or moving skin). Spectral multiplexing (``MULTI``, ``CapturePlan(multiplexed=True)``):
:mod:`.sequence_multiplexed`; the rig's frame-time model: :mod:`.timing`; output paths: :mod:`.capture_paths`.

Thesis §4.5.1: four LedEngin LZC-A0MD40 RGBW emitters (red 625 nm, green 523 nm, blue 462 nm, white) whose dies a
microcontroller switches one by one while it sets the camera's integration time per colour.
"""

from .capture_records import (
    CaptureAborted,
    CaptureError,
    CaptureFrame,
    CapturePlan,
    CaptureResult,
    CaptureSetupError,
    IncompleteCaptureError,
    capture_metadata,
)
from .errors import ControllerArgumentError
from .led_controller import (
    ConnectionLost,
    ControllerError,
    ControllerInfo,
    ControllerStatus,
    ControllerTimeout,
    DeviceError,
    LedController,
    ProtocolError,
    TriggerResult,
    find_controllers,
)
from .protocol import COLOURS, DIE_WAVELENGTH_NM, N_LEDS, ErrorCode
from .rig import Rig, RigGeometry, open_rig
from .sequence import capture, read_capture
from .sim_server import FAULTS, SimulatorServer
from .simulator import DeviceSimulator, TriggerRecord

__all__ = [
    "COLOURS",
    "DIE_WAVELENGTH_NM",
    "FAULTS",
    "N_LEDS",
    "CaptureAborted",
    "CaptureError",
    "CaptureFrame",
    "CapturePlan",
    "CaptureResult",
    "CaptureSetupError",
    "ConnectionLost",
    "ControllerArgumentError",
    "ControllerError",
    "ControllerInfo",
    "ControllerStatus",
    "ControllerTimeout",
    "DeviceError",
    "DeviceSimulator",
    "ErrorCode",
    "IncompleteCaptureError",
    "LedController",
    "ProtocolError",
    "Rig",
    "RigGeometry",
    "SimulatorServer",
    "TriggerRecord",
    "TriggerResult",
    "capture",
    "capture_metadata",
    "find_controllers",
    "open_rig",
    "read_capture",
]
