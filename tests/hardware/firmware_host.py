"""The reference firmware built for the host and run on a pty: shared by the hardware tests and
``benchmarks/bench_firmware.py``.

::

    FIRMWARE        the firmware/ folder (sketch + host shims)
    compiler        path of g++, or None where the firmware cannot be built (no g++, not POSIX)
    build           compile firmware/skinps_led for the host with optional -D defines
    start, stop     run a built binary on a raw pty; stop returns its stderr (the pin log)
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def compiler() -> str | None:
    """g++ on a POSIX host, else None."""
    return shutil.which("g++") if os.name == "posix" else None


def build(directory: Path, *defines: str) -> Path:
    """Compile the sketch with the host shims into ``directory/skinps_led``; raises if it does not compile."""
    cxx = compiler()
    if cxx is None:
        raise RuntimeError("building firmware/skinps_led for the host needs a POSIX host with g++")
    binary = Path(directory) / "skinps_led"
    cmd = [cxx, "-std=c++17", "-Wall", "-Werror", "-O1", *(f"-D{d}" for d in defines), "-I",
           str(FIRMWARE / "host"), "-x", "c++", str(FIRMWARE / "skinps_led" / "skinps_led.ino"), "-x", "none",
           str(FIRMWARE / "host" / "main.cpp"), "-o", str(binary), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        raise RuntimeError(f"g++ failed to build the host firmware:\n{res.stderr}")
    return binary


def start(binary: Path, **env: str):
    """Run ``binary`` on a raw pty; returns ``(process, master_fd, slave_fd)`` (the driver opens the slave)."""
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    proc = subprocess.Popen([str(binary)], stdin=master, stdout=master, stderr=subprocess.PIPE,
                            env={**os.environ, **env})
    return proc, master, slave


def stop(proc, master: int, slave: int) -> str:
    """Terminate the firmware process, close the pty and return what it wrote to stderr."""
    proc.terminate()
    stderr = proc.communicate(timeout=5)[1].decode()
    os.close(master)
    os.close(slave)
    return stderr
