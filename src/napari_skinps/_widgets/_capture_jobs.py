"""What the Capture dock runs off the GUI thread (Qt-free; no napari import either).

Public objects
--------------
connect_job        open the rig (controller + camera + calibration)
preview_frames     generator of live-preview images until a stop event is set
capture_job        run the capture and build the acquisition's layer-data tuples
operator_polariser a ``set_polariser`` that turns the motorised analyser, or asks the operator and waits for
                   "Continue" (or abort)
camera_spec        backend + device text of the dock → a camera spec for :func:`~..hardware.rig.open_rig`
"""

from __future__ import annotations

import threading

import numpy as np

from ..hardware.capture_records import CaptureAborted
from ..hardware.rig import open_rig
from ..hardware.sequence import grab_preview
from .._napari.layers import acquisition_layers

__all__ = ["camera_spec", "capture_job", "connect_job", "operator_polariser", "preview_frames"]


def camera_spec(backend: str, device: str) -> str:
    """``("simulated", "")`` → ``"sim"``; ``("opencv", "0")`` → ``"opencv:0"``; ``("replay", DIR)`` → …"""
    return "sim" if backend == "simulated" else f"{backend}:{device.strip()}"


def connect_job(port: str, camera: str, *, calibration=None, sim_settings=None, controller_options=None,
                sim_analyser: bool = True, camera_options=None):
    """Open the rig (may take seconds: boards reset when their port opens); the simulated rig has a motorised
    analyser unless ``sim_analyser=False``; ``camera_options`` e.g. ``{"sensor": "rgb"}`` (multiplexing)."""
    return open_rig(port, camera=camera, calibration=calibration, sim_settings=sim_settings,
                    controller_options=controller_options, sim_analyser=sim_analyser, camera_options=camera_options)


def preview_frames(rig, *, colour: str, exposure_us: int, stop: threading.Event, interval_s: float = 0.1):
    """Yield (H, W) preview images (every LED's ``colour`` die lit) until ``stop`` is set."""
    while not stop.is_set():
        yield np.asarray(grab_preview(rig.controller, rig.camera, colour=colour, exposure_us=exposure_us).image)
        stop.wait(interval_s)


def operator_polariser(notify, proceed: threading.Event, abort: threading.Event, *, camera=None):
    """``set_polariser(state)`` for the dock when the operator turns the analyser: ``notify(state)`` asks them,
    then it waits until ``proceed`` is set (the Continue button) or ``abort`` (raises :class:`CaptureAborted`).
    A camera that turns its own analyser (the simulated rig's ``set_polariser``) is not waited for. A controller
    with a motorised analyser never calls it: the capture turns the motor itself
    (:func:`napari_skinps.hardware.sequence.analyser_control`, ``analyser="auto"``)."""
    turn = getattr(camera, "set_polariser", None)

    def set_polariser(state: str) -> None:
        if callable(turn):
            turn(state)
            return
        proceed.clear()
        notify(state)
        while not proceed.wait(0.05):
            if abort.is_set():
                raise CaptureAborted("capture aborted while waiting for the polariser")

    return set_polariser


def capture_job(rig, plan, **options):
    """:meth:`Rig.capture <napari_skinps.hardware.rig.Rig.capture>`, then the layers: ``(result, layer_data)``."""
    result = rig.capture(plan, **options)
    acq = result.acquisition
    return result, acquisition_layers(acq, name=acq.metadata.subject_id or "capture")
