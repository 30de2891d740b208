"""Serve a :class:`~.simulator.DeviceSimulator` over a real byte stream, with fault injection.

Public objects
--------------
SimulatorServer   runs a simulator in a background thread behind a TCP socket (``socket://127.0.0.1:<port>``,
                  which ``serial.serial_for_url`` opens) or a pseudo-terminal (POSIX; a stable symlink to the
                  current pty's path, like ``/dev/serial/by-id/…``); ``inject`` switches faults on
FAULTS            fault names → what they do

The driver (:class:`~.led_controller.LedController`) talks to it exactly as to the hardware::

    with SimulatorServer(DeviceSimulator(time_scale=0)) as server:
        with LedController.open(server.url) as controller:
            controller.identify()
"""

from __future__ import annotations

import os
import random
import select
import socket
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .errors import ControllerArgumentError
from .protocol import MAX_LINE_BYTES, encode_frame
from .simulator import DeviceSimulator

__all__ = ["FAULTS", "SimulatorServer"]

#: Fault names accepted by :meth:`SimulatorServer.inject` and what each does to the request it hits.
FAULTS = {
    "no_reply": "execute the request but send no reply (reply lost)",
    "drop_request": "ignore the request: not executed, no reply (request lost)",
    "garbled_reply": "execute, then send the reply with one byte changed",
    "wrong_checksum": "execute, then send the reply with a wrong checksum",
    "nak_checksum": "answer NAK 1 CHECKSUM as if the request was corrupted in transit; not executed",
    "busy": "answer NAK 5 BUSY; not executed",
    "slow_reply": "execute, then send the reply only after delay_s seconds",
    "disconnect": "drop the link when the request arrives (not executed); the device resets on reconnection",
    "disconnect_after": "execute the request, then drop the link before replying (a TRIGGER has exposed); the "
                        "device resets on reconnection, so the host's resend executes it again",
    "reset": "the device restarts when the request arrives (a brown-out or watchdog reset: not executed, no "
             "reply) and announces it with EVT BOOT; the link stays open, exposures are back to their defaults",
    "reset_unannounced": "as reset, but the EVT BOOT is lost: only the next replies (trigger count back at 1, "
                         "default exposures) show it",
}


@dataclass
class _Fault:
    name: str
    remaining: int | None  # None: until clear_faults()
    after: int
    delay_s: float


class SimulatorServer:
    """Serve ``device`` over a socket or a pty in a daemon thread until :meth:`close`.

    Parameters
    ----------
    device : DeviceSimulator, optional
        The simulated controller (a fresh one by default).
    transport : {"socket", "pty"}
        ``"socket"``: TCP on localhost, :attr:`url` is ``socket://127.0.0.1:<port>``. ``"pty"`` (POSIX only):
        :attr:`url` is a symlink to the pty's slave, re-pointed to a new pty after a disconnect.
    reconnectable : bool
        After a disconnect, accept a new connection (as a USB device re-enumerates); if False the port is gone.
    reset_on_connect : bool
        Power-cycle the device on every new socket connection, as an Arduino resets when its port is opened.
    seed : int
        Seed of the RNG that chooses which byte ``garbled_reply`` changes.
    """

    def __init__(self, device: DeviceSimulator | None = None, *, transport: Literal["socket", "pty"] = "socket",
                 reconnectable: bool = True, reset_on_connect: bool = True, seed: int = 0):
        if transport not in ("socket", "pty"):
            raise ControllerArgumentError(f"transport must be 'socket' or 'pty'; got {transport!r}")
        self.device = device if device is not None else DeviceSimulator()
        self.transport = transport
        self.reconnectable = reconnectable
        self.reset_on_connect = reset_on_connect
        self.connections = 0
        self.disconnects = 0
        #: Exceptions raised by the simulator while answering (a healthy run leaves this empty).
        self.errors: list[Exception] = []
        self._rng = random.Random(seed)
        self._faults: list[_Fault] = []
        self._faults_lock = threading.Lock()
        self._stop = threading.Event()
        self._tmpdir: tempfile.TemporaryDirectory | None = None
        self._fds: tuple[int, int] | None = None
        if transport == "socket":
            self._listener: socket.socket | None = socket.create_server(("127.0.0.1", 0))
            self._listener.settimeout(0.05)
            self.url = f"socket://127.0.0.1:{self._listener.getsockname()[1]}"
        else:
            self._listener = None
            self._tmpdir = tempfile.TemporaryDirectory(prefix="skinps-sim-")
            self.url = str(Path(self._tmpdir.name) / "ttySKINPS0")
            self._new_pty()
        self._thread = threading.Thread(target=self._run, name=f"skinps-sim {self.url}", daemon=True)
        self._thread.start()

    # -- public ----------------------------------------------------------------------------------------------
    def inject(self, fault: str, *, count: int | None = 1, after: int = 0, delay_s: float = 0.5) -> None:
        """Switch a fault on for the next ``count`` requests (``None``: every request until cleared), after
        letting ``after`` requests pass. Faults fire one per request, in the order they were injected."""
        if fault not in FAULTS:
            raise ControllerArgumentError(f"fault must be one of {sorted(FAULTS)}; got {fault!r}")
        if count is not None and count < 1:
            raise ControllerArgumentError(f"count must be >= 1 or None (until clear_faults()); got {count!r}")
        with self._faults_lock:
            self._faults.append(_Fault(fault, count, int(after), float(delay_s)))

    @property
    def pending_faults(self) -> list[str]:
        """Names of the injected faults that have not fired their ``count`` yet."""
        with self._faults_lock:
            return [fault.name for fault in self._faults]

    def clear_faults(self) -> None:
        """Switch every injected fault off."""
        with self._faults_lock:
            self._faults.clear()

    def close(self) -> None:
        """Stop serving, close the port and wait for the thread (at most 2 s)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self._listener is not None:
            self._listener.close()
        self._close_pty()
        if self._tmpdir is not None:
            self._tmpdir.cleanup()

    def __enter__(self) -> SimulatorServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- faults ----------------------------------------------------------------------------------------------
    def _next_fault(self) -> _Fault | None:
        with self._faults_lock:
            fired = None
            for fault in self._faults:
                if fault.after > 0:
                    fault.after -= 1
                elif fired is None:
                    fired = fault
            if fired is not None and fired.remaining is not None:
                fired.remaining -= 1
                if fired.remaining == 0:
                    self._faults.remove(fired)
            return fired

    def _garble(self, line: bytes) -> bytes:
        body = bytearray(line)
        pos = self._rng.randrange(len(body) - 1)  # never the final newline
        body[pos] = self._rng.choice([c for c in range(0x21, 0x7F) if c not in (body[pos], 0x2A)])
        return bytes(body)

    def _answer(self, line: bytes) -> tuple[list[bytes], bool]:
        """Lines to send for one request, and whether to drop the link."""
        fault = self._next_fault()
        name = fault.name if fault else None
        if name == "disconnect":
            return [], True
        if name == "drop_request":
            return [], False
        if name in ("reset", "reset_unannounced"):
            boot = self.device.reset()
            return (boot if name == "reset" else []), False
        if name in ("nak_checksum", "busy"):
            token = line.split(b" ", 1)[0]
            seq = int(token) if token.isdigit() and int(token) < 256 else None
            code = "1 CHECKSUM request checksum mismatch" if name == "nak_checksum" else "5 BUSY trigger running"
            return [encode_frame(seq, "NAK", *code.split())], False
        out = self.device.handle_line(line)
        if name == "disconnect_after":
            return [], True
        if name == "no_reply":
            return out[:-1], False
        if name == "garbled_reply":
            out[-1] = self._garble(out[-1])
        elif name == "wrong_checksum":
            crc = int(out[-1][-3:-1], 16)
            out[-1] = out[-1][:-3] + b"%02X\n" % ((crc + 1) % 256)
        elif name == "slow_reply" and self._stop.wait(fault.delay_s):
            return [], False
        return out, False

    # -- serving ---------------------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            link = self._accept()
            if link is None:
                continue
            recv, send, close = link
            self.connections += 1
            dropped = self._serve(recv, send)
            if self.transport == "pty" and os.path.lexists(self.url):
                os.unlink(self.url)  # first, so the host cannot reopen the old pty's path (pts numbers are reused)
            close()
            if dropped:
                self.disconnects += 1
            if not self.reconnectable:
                self._stop.set()
                if self._listener is not None:
                    self._listener.close()  # the port is gone: connections are refused
            elif self.transport == "pty" and not self._stop.is_set():
                self.device.reset()
                self._new_pty()

    def _serve(self, recv, send) -> bool:
        buffer = b""
        while not self._stop.is_set():
            chunk = recv()
            if chunk is None:
                continue
            if chunk == b"":
                return False  # host closed the port
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                try:
                    replies, drop = self._answer(line + b"\n")
                except Exception as exc:  # a simulator bug must not kill the port silently
                    self.errors.append(exc)
                    replies, drop = [], False
                if drop:
                    return True
                for reply in replies:
                    send(reply)
            if len(buffer) > 4 * MAX_LINE_BYTES:  # noise without newlines
                buffer = b""
        return False

    def _accept(self):
        if self.transport == "pty":
            if self._fds is None:
                self._stop.wait(0.05)
                return None
            master = self._fds[0]

            def recv_pty():
                if not select.select([master], [], [], 0.05)[0]:
                    return None
                try:
                    return os.read(master, 4096) or None
                except OSError:
                    return None

            def send_pty(data: bytes) -> None:
                os.write(master, data)

            return recv_pty, send_pty, self._close_pty
        try:
            conn, _ = self._listener.accept()
        except (TimeoutError, OSError):
            return None
        conn.settimeout(None)
        if self.reset_on_connect:
            for event in self.device.reset():
                conn.sendall(event)

        def recv_sock():
            if not select.select([conn], [], [], 0.05)[0]:
                return None
            try:
                return conn.recv(4096)
            except OSError:
                return b""

        def close_sock() -> None:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            conn.close()

        return recv_sock, conn.sendall, close_sock

    def _new_pty(self) -> None:
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)
        tmp = self.url + ".new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.url)
        self._fds = (master, slave)

    def _close_pty(self) -> None:
        if self._fds is not None:
            for fd in self._fds:
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._fds = None
