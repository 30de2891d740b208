"""Fixtures of the hardware tests: the simulated controller behind a real byte stream, and the driver on it."""

import os

import pytest

from napari_skinps.hardware import DeviceSimulator, LedController, SimulatorServer

#: A pty where there is one (the link a USB CDC device gives), else TCP.
TRANSPORT = "pty" if os.name == "posix" else "socket"
#: Short timeouts: the simulator answers at once.
FAST = {"timeout_s": 0.1, "retries": 2, "reconnect_timeout_s": 1.0, "open_timeout_s": 1.0}


@pytest.fixture
def server():
    with SimulatorServer(DeviceSimulator(time_scale=0), transport=TRANSPORT) as srv:
        yield srv
    assert srv.errors == []


@pytest.fixture
def controller(server):
    with LedController.open(server.url, **FAST) as ctl:
        yield ctl
