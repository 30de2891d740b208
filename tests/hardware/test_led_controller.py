"""The driver against the simulator over a real byte stream (pty on POSIX, else TCP), with injected faults."""

import os
import time
from types import SimpleNamespace

import pytest

from napari_skinps.hardware import (
    ConnectionLost,
    ControllerError,
    ControllerTimeout,
    DeviceError,
    DeviceSimulator,
    ErrorCode,
    LedController,
    ProtocolError,
    SimulatorServer,
)
from napari_skinps.hardware import led_controller as led_controller_module
from napari_skinps.hardware.protocol import crc8, decode_frame, encode_frame

import firmware_host  # tests/hardware/firmware_host.py

TRANSPORT = "pty" if os.name == "posix" else "socket"  # as conftest.py's server and controller fixtures
FAST = {"timeout_s": 0.1, "retries": 2, "reconnect_timeout_s": 1.0, "open_timeout_s": 1.0}
#: The thesis rig's sequence: 4 lights × red, green, blue (§4.5.1), exposures longer for red and green.
EXPOSURES_US = {"red": 3000, "green": 2500, "blue": 1500}
SEQUENCE = [(index, colour) for index in range(4) for colour in ("red", "green", "blue")]


def run_sequence(controller):
    """LED / EXPOSE / TRIGGER for every light × colour, as the capture sequence will."""
    results = []
    for colour, exposure_us in EXPOSURES_US.items():
        controller.set_exposure(colour, exposure_us)
    for index, colour in SEQUENCE:
        controller.set_led(index, colour, True)
        results.append(controller.trigger())
        controller.set_led(index, colour, False)
    controller.all_off()
    return results


def assert_sequence_log(device):
    assert [(t.index, t.colour) for t in device.triggers] == SEQUENCE
    assert [t.leds for t in device.triggers] == [frozenset({s}) for s in SEQUENCE]
    assert [t.exposure_us for t in device.triggers] == [EXPOSURES_US[c] for _, c in SEQUENCE]
    assert device.lit == frozenset()


# -- every command ---------------------------------------------------------------------------------------------
def test_identify(controller, server):
    info = controller.identify()
    assert (info.name, info.version, info.protocol, info.n_leds) == ("SKINPS-LED", "1.0.0-sim", 1, 4)
    assert info.port == server.url == controller.port
    assert "SKINPS-LED 1.0.0-sim" in repr(controller)


def test_led_on_off_and_alloff(controller, server):
    controller.set_led(0, "red")
    controller.set_led(3, "W")
    assert server.device.lit == {(0, "red"), (3, "white")} == controller.leds == controller.status().leds
    controller.set_led(0, "red", False)
    assert server.device.lit == {(3, "white")}
    controller.all_off()
    assert server.device.lit == frozenset() == controller.status().leds


def test_expose_and_status(controller, server):
    controller.set_exposure("green", 12345)
    status = controller.status()
    assert status.exposures_us["green"] == 12345 == server.device.exposures_us["green"]
    assert (status.temperature_c, status.triggers, status.over_temperature) == (25.0, 0, False)
    assert controller.exposures_us == {"green": 12345}


def test_trigger_forms(controller, server):
    controller.set_exposure("blue", 700)
    controller.set_led(1, "blue")
    lit = controller.trigger()
    assert (lit.count, lit.colour, lit.exposure_us, lit.leds) == (1, "blue", 700, {(1, "blue")})
    controller.all_off()
    dark = controller.trigger(colour="blue")  # dark frame: nothing lit, blue's exposure
    assert (dark.count, dark.leds) == (2, frozenset())
    pulse = controller.trigger(2, "red")  # lights only that die, then all off
    assert (pulse.colour, pulse.leds) == ("red", {(2, "red")})
    assert server.device.lit == frozenset() == controller.leds
    assert [t.count for t in server.device.triggers] == [1, 2, 3]


def test_trigger_waits_for_the_exposure():
    with SimulatorServer(DeviceSimulator(time_scale=1.0), transport=TRANSPORT) as srv:
        with LedController.open(srv.url, **FAST) as ctl:
            ctl.set_exposure("red", 40_000)
            result = ctl.trigger(0, "red")
    assert result.t_done_s - result.t_sent_s >= 0.040
    assert result.actual_us >= 40_000


def test_trigger_with_nothing_or_several_colours_lit_is_refused(controller):
    with pytest.raises(DeviceError, match=r"TRIGGER \(seq \d+\) refused: NAK 7 BAD_STATE no die lit") as info:
        controller.trigger()
    assert info.value.code == ErrorCode.BAD_STATE and info.value.command == "TRIGGER"
    controller.set_led(0, "red")
    controller.set_led(1, "green")
    with pytest.raises(DeviceError, match="several colours"):
        controller.trigger()


def test_host_side_arguments_are_checked_before_sending(controller, server):
    sent = len(server.device.log)
    for call, match in [(lambda: controller.set_led(4, "red"), "index"),
                        (lambda: controller.set_led(0, "purple"), "colour"),
                        (lambda: controller.set_exposure("red", 0), "exposure_us"),
                        (lambda: controller.trigger(1), "colour must be given")]:
        with pytest.raises(ValueError, match=match):
            call()
    assert len(server.device.log) == sent


@pytest.mark.parametrize("args, code", [(("LED", 9, "R", "ON"), ErrorCode.BAD_ARGUMENT),
                                        (("LED", 0, "X", "ON"), ErrorCode.BAD_ARGUMENT),
                                        (("EXPOSE", "R", 99_999_999), ErrorCode.BAD_ARGUMENT),
                                        (("ALLOFF", 1), ErrorCode.BAD_ARGUMENT),
                                        (("FLASH",), ErrorCode.UNKNOWN_COMMAND)])
def test_device_refusals_raise_device_error_naming_port_and_command(controller, server, args, code):
    with pytest.raises(DeviceError) as info:
        controller.command(*args)
    assert info.value.code == code
    message = str(info.value)
    assert server.url in message and " ".join(map(str, args)) in message and code.name in message


def test_over_temperature(controller, server):
    server.device.temperature_c = 80.0
    with pytest.raises(DeviceError, match="OVER_TEMPERATURE heat sink 80.0 C") as info:
        controller.set_led(0, "red")
    assert info.value.code == ErrorCode.OVER_TEMPERATURE
    server.device.temperature_c = 30.0
    controller.set_led(0, "red")
    server.device.temperature_c = 75.0  # heats up while lit: the firmware switches off and reports it
    assert controller.status().over_temperature
    assert server.device.lit == frozenset() == controller.leds
    assert controller.events[-1].args[:1] == ("OVERTEMP",)


def test_many_commands_wrap_the_sequence_number(controller, server):
    for _ in range(300):
        controller.status()
    assert len(server.device.log) >= 300


def test_closed_controller_says_so(server):
    ctl = LedController.open(server.url, **FAST)
    ctl.close()
    with pytest.raises(ControllerError, match="is closed; call LedController.open"):
        ctl.status()


def test_context_manager_switches_dies_off(server):
    with LedController.open(server.url, **FAST) as ctl:
        ctl.set_led(2, "green")
    assert server.device.lit == frozenset()


def test_on_trigger_sees_lit_dies_and_exposure():
    seen = []
    device = DeviceSimulator(time_scale=0, on_trigger=seen.append)
    with SimulatorServer(device, transport=TRANSPORT) as srv, LedController.open(srv.url, **FAST) as ctl:
        ctl.set_exposure("green", 2222)
        ctl.trigger(3, "green")
    assert [(r.index, r.colour, r.exposure_us, r.leds) for r in seen] == [(3, "green", 2222, {(3, "green")})]


# -- the full sequence -----------------------------------------------------------------------------------------
def test_full_sequence_leaves_twelve_triggers_in_order_and_all_off(controller, server):
    results = run_sequence(controller)
    assert [(r.count, r.colour) for r in results] == [(n + 1, c) for n, (_, c) in enumerate(SEQUENCE)]
    assert_sequence_log(server.device)


def test_full_sequence_survives_lost_garbled_and_disconnect(controller, server):
    server.inject("no_reply", after=5)
    server.inject("garbled_reply", after=11)
    server.inject("wrong_checksum", after=14)
    server.inject("disconnect", after=20)
    server.inject("slow_reply", after=30, delay_s=0.15)
    run_sequence(controller)
    assert server.pending_faults == []  # every fault fired
    assert_sequence_log(server.device)  # exactly 12 triggers: retries are not executed twice
    assert controller.reconnect_count == 1 and server.device.resets >= 1


# -- faults ----------------------------------------------------------------------------------------------------
ONE_SHOT = ["no_reply", "drop_request", "garbled_reply", "wrong_checksum", "nak_checksum", "busy", "slow_reply"]


@pytest.mark.parametrize("fault", ONE_SHOT)
def test_one_shot_fault_is_retried_and_trigger_runs_once(controller, server, fault):
    controller.set_led(0, "blue")
    server.inject(fault, delay_s=0.15)
    result = controller.trigger()
    assert server.pending_faults == []
    assert result.count == 1 and len(server.device.triggers) == 1
    assert controller.status().triggers == 1  # and the next command is answered normally


@pytest.mark.parametrize("fault, error, match", [
    ("no_reply", ControllerTimeout, r"no valid reply after 3 attempts: no reply within 0.10 s"),
    ("drop_request", ControllerTimeout, r"check that the controller is powered"),
    ("garbled_reply", ProtocolError, r"no valid reply after 3 attempts: garbled reply"),
    ("wrong_checksum", ProtocolError, r"checksum mismatch"),
    ("nak_checksum", DeviceError, r"NAK 1 CHECKSUM .*after 3 attempts"),
    ("busy", DeviceError, r"NAK 5 BUSY"),
])
def test_persistent_fault_raises_clear_error_then_recovers(controller, server, fault, error, match):
    server.inject(fault, count=None)
    with pytest.raises(error, match=match) as info:  # how long giving up takes: benchmarks/bench_simulator.py
        controller.status()
    assert info.value.port == server.url and info.value.command == "STATUS"
    assert f"LED controller on {server.url}: STATUS (seq" in str(info.value)
    server.clear_faults()
    assert controller.status().triggers == 0


def test_timeout_is_a_timeout_error(controller, server):
    server.inject("no_reply", count=None)
    with pytest.raises(TimeoutError):
        controller.identify()


def test_disconnect_reconnects_and_restores_state(controller, server):
    controller.set_exposure("red", 4321)
    controller.set_led(1, "red")
    server.inject("disconnect")
    result = controller.trigger()  # link drops, the device restarts, the driver restores and resends
    assert (result.colour, result.exposure_us, result.leds) == ("red", 4321, {(1, "red")})
    assert controller.reconnect_count == 1 and server.device.resets >= 1
    assert server.device.exposures_us["red"] == 4321


def test_explicit_reconnect(controller, server):
    controller.set_led(0, "white")
    controller.reconnect()
    assert server.device.lit == {(0, "white")} and controller.status().leds == {(0, "white")}


def test_port_gone_for_good_raises_connection_lost():
    with SimulatorServer(DeviceSimulator(time_scale=0), transport=TRANSPORT, reconnectable=False) as srv:
        ctl = LedController.open(srv.url, **{**FAST, "reconnect_timeout_s": 0.3})
        srv.inject("disconnect")
        with pytest.raises(ConnectionLost, match=r"link lost during STATUS and not back within 0.3 s") as info:
            ctl.status()
        assert isinstance(info.value, ConnectionError) and srv.url in str(info.value)
        ctl.close()


def test_socket_transport_with_reconnection():
    with SimulatorServer(DeviceSimulator(time_scale=0), transport="socket") as srv:
        assert srv.url.startswith("socket://127.0.0.1:")
        with LedController.open(srv.url, **FAST) as ctl:
            ctl.set_exposure("blue", 999)
            srv.inject("disconnect")
            assert ctl.status().exposures_us["blue"] == 999
            assert ctl.reconnect_count == 1


# -- opening and auto-detection --------------------------------------------------------------------------------
def test_loopback_port_is_recognised():
    with pytest.raises(ProtocolError, match=r"loop://: ID \(seq 1\): the port echoes .* loopback"):
        LedController.open("loop://", timeout_s=0.05, open_timeout_s=0.2)


def test_missing_port_names_the_port():
    with pytest.raises(ControllerError, match=r"cannot open port '/nonexistent/ttyACM9'.*dialout"):
        LedController.open("/nonexistent/ttyACM9")


def test_silent_port_times_out_on_open(server):
    server.inject("no_reply", count=None)
    with pytest.raises(ControllerTimeout, match=r"no answer to ID within 0.3 s"):
        LedController.open(server.url, timeout_s=0.1, open_timeout_s=0.3)


def test_other_firmware_is_refused():
    device = DeviceSimulator(time_scale=0)
    device.name = "BLINKY"
    with SimulatorServer(device, transport=TRANSPORT) as srv:
        with pytest.raises(ControllerError, match="identifies as 'BLINKY'.*expected 'SKINPS-LED'"):
            LedController.open(srv.url, **FAST)


def fake_ports(*entries):
    return lambda: [SimpleNamespace(device=device, vid=vid) for device, vid in entries]


def test_autodetect_finds_the_controller(server, monkeypatch):
    monkeypatch.setattr(led_controller_module.list_ports, "comports",
                        fake_ports(("/nonexistent/ttyS0", None), (server.url, 0x2341)))
    with LedController.open(None, **FAST) as ctl:
        assert ctl.port == server.url and ctl.info.name == "SKINPS-LED"
    infos = led_controller_module.find_controllers(**FAST)
    assert [i.port for i in infos] == [server.url]


def test_autodetect_reports_what_it_tried(monkeypatch):
    monkeypatch.setattr(led_controller_module.list_ports, "comports", fake_ports(("/nonexistent/ttyS0", None)))
    with pytest.raises(ControllerError, match=r"no SKINPS-LED controller found on 1 port\(s\): /nonexistent/ttyS0"):
        LedController.open(**FAST)
    monkeypatch.setattr(led_controller_module.list_ports, "comports", fake_ports())
    with pytest.raises(ControllerError, match="no serial ports found"):
        LedController.open()


# -- the simulator's own handling of bad input -----------------------------------------------------------------
@pytest.mark.parametrize("line, expected", [
    (b"garbage\n", b"? NAK 2 FRAME"),
    (b"x" * 300 + b"\n", b"? NAK 2 FRAME"),
    (b"\n", b"? NAK 2 FRAME"),
    (b"\xff\xfe\n", b"? NAK 2 FRAME"),
    (b"7 ID*00\n", b"7 NAK 1 CHECKSUM"),
    (encode_frame(0, "ID"), b"? NAK 2 FRAME"),
])
def test_simulator_answers_bad_lines_with_decodable_naks(line, expected):
    replies = DeviceSimulator(time_scale=0).handle_line(line)
    assert replies[-1].startswith(expected)
    decode_frame(replies[-1])  # every reply is itself a valid frame


def test_simulator_does_not_execute_a_repeated_request():
    device = DeviceSimulator(time_scale=0)
    device.handle_line(encode_frame(1, "LED", 0, "G", "ON"))
    first = device.handle_line(encode_frame(2, "TRIGGER"))
    assert device.handle_line(encode_frame(2, "TRIGGER")) == first
    assert len(device.triggers) == 1
    device.handle_line(encode_frame(3, "TRIGGER"))
    assert len(device.triggers) == 2


# -- the reference firmware, compiled for the host, against the driver and the simulator ------------------------
def _build_firmware(directory, *defines):
    if firmware_host.compiler() is None:
        msg = "needs a POSIX host with g++ to build firmware/skinps_led for the host (scripts/install.sh installs g++)"
        if os.name == "posix" and os.environ.get("CI") == "true":
            pytest.fail(msg)  # a CI machine must run the firmware tests, not skip them
        pytest.skip(msg)
    return firmware_host.build(directory, *defines)


@pytest.fixture(scope="module")
def firmware_binary(tmp_path_factory):
    return _build_firmware(tmp_path_factory.mktemp("firmware"))


#: The analyser build of the firmware: a servo on pin 44, 0° parallel, 90° crossed, 80 ms to settle.
FIRMWARE_SETTLE_S = 0.08


@pytest.fixture(scope="module")
def analyser_firmware(tmp_path_factory):
    return _build_firmware(tmp_path_factory.mktemp("firmware_pol"), "HAVE_ANALYSER=1",
                           f"ANALYSER_SETTLE_MS={round(FIRMWARE_SETTLE_S * 1000)}")


start_firmware, stop_firmware = firmware_host.start, firmware_host.stop


def test_firmware_runs_the_full_sequence_with_the_driver(firmware_binary):
    proc, master, slave = start_firmware(firmware_binary)
    try:
        with LedController.open(os.ttyname(slave), **FAST) as ctl:
            assert (ctl.info.name, ctl.info.version, ctl.info.n_leds) == ("SKINPS-LED", "1.0.0", 4)
            results = run_sequence(ctl)
            status = ctl.status()
    finally:
        stderr = stop_firmware(proc, master, slave)
    assert [(r.count, r.colour, r.exposure_us) for r in results] == [
        (n + 1, c, EXPOSURES_US[c]) for n, (_, c) in enumerate(SEQUENCE)]
    assert all(r.leds == {s} for r, s in zip(results, SEQUENCE))
    # the pulse lasts at least the exposure (how much longer: benchmarks/bench_firmware.py, not a test)
    assert all(r.actual_us >= r.exposure_us for r in results)
    assert status.leds == frozenset() and status.triggers == 12
    # the trigger pin went high 12 times, each time with exactly the sequence's die pin lit
    pins = {(i, c): pin for i, row in enumerate([[2, 3, 4, 5], [6, 7, 8, 9], [10, 11, 12, 13], [14, 15, 16, 17]])
            for c, pin in zip(("red", "green", "blue", "white"), row)}
    highs = [line.split()[2:] for line in stderr.splitlines() if line.startswith("TRIGGER 1")]
    assert highs == [[str(pins[s])] for s in SEQUENCE]


def _raw_exchange(fd, line, timeout_s=1.0):
    import select

    os.write(fd, line)
    buffer, deadline = b"", time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            buffer += os.read(fd, 4096)
        lines = [x + b"\n" for x in buffer.split(b"\n")[:-1]]
        replies = [x for x in lines if not x.startswith(b"0 EVT")]
        if replies:
            return replies[0]
    raise AssertionError(f"no reply to {line!r}")


CONFORMANCE = [encode_frame(1, "ID"), encode_frame(2, "EXPOSE", "R", 3000), encode_frame(3, "LED", 0, "R", "ON"),
               encode_frame(4, "TRIGGER"), encode_frame(4, "TRIGGER"), encode_frame(5, "STATUS"),
               encode_frame(6, "LED", 0, "R", "OFF"), encode_frame(7, "TRIGGER"), encode_frame(8, "TRIGGER", 1, "G"),
               encode_frame(9, "TRIGGER", "W"), encode_frame(10, "LED", 9, "R", "ON"),
               encode_frame(11, "LED", 0, "Q", "ON"), encode_frame(12, "LED", 0, "R", "DIM"),
               encode_frame(13, "EXPOSE", "R", 0), encode_frame(14, "EXPOSE", "B", 3000000),
               encode_frame(15, "FOO"), encode_frame(16, "ALLOFF", 1), encode_frame(17, "TRIGGER", 1, 2, 3),
               b"18 STATUS*00\n", b"garbage\n", encode_frame(0, "ID"),
               b"19  STATUS*%02X\n" % crc8(b"19  STATUS"), b"19 STATUS *%02X\n" % crc8(b"19 STATUS "),
               encode_frame(20, "LED", 3, "W", "ON"), encode_frame(21, "LED", 3, "R", "ON"),
               encode_frame(22, "TRIGGER"), encode_frame(23, "ALLOFF"), encode_frame(24, "STATUS")]


def _normalise(reply):
    frame = decode_frame(reply)
    if frame.verb == "NAK":
        return frame.seq, "NAK", frame.args[:2]
    args = tuple(a for a in frame.args if not a.startswith(("ACT=", "TEMP=")))  # measured values differ
    if args[:1] == ("ID",):
        args = args[:2] + args[3:]  # and so do the version strings
    return frame.seq, frame.verb, args


def test_firmware_and_simulator_answer_alike(firmware_binary):
    device = DeviceSimulator(time_scale=0)
    proc, master, slave = start_firmware(firmware_binary)
    try:
        firmware = [_raw_exchange(slave, line) for line in CONFORMANCE]
    finally:
        stop_firmware(proc, master, slave)
    simulated = [device.handle_line(line)[-1] for line in CONFORMANCE]
    assert [_normalise(r) for r in firmware] == [_normalise(r) for r in simulated]


def test_firmware_refuses_light_when_hot(firmware_binary):
    proc, master, slave = start_firmware(firmware_binary, SKINPS_ADC="100")  # NTC ≈ 1 kΩ: about 90 °C
    try:
        time.sleep(0.15)  # the firmware samples the sensor every 100 ms
        reply = _raw_exchange(slave, encode_frame(1, "LED", 0, "R", "ON"))
        status = decode_frame(_raw_exchange(slave, encode_frame(2, "STATUS")))
    finally:
        stop_firmware(proc, master, slave)
    assert reply.startswith(b"1 NAK 6 OVER_TEMPERATURE")
    assert "OT=1" in status.args and float(dict(a.split("=") for a in status.args[1:])["TEMP"]) > 70


# -- the motorised analyser (POL, issue 7 §5) ------------------------------------------------------------------
@pytest.fixture
def pol_server():
    with SimulatorServer(DeviceSimulator(time_scale=0, analyser=True), transport=TRANSPORT) as srv:
        yield srv
    assert srv.errors == []


def _pol_requests(device):
    return [e.request for e in device.log if decode_frame(e.request).verb == "POL"]


def test_analyser_turns_and_status_reports_it(pol_server):
    device = pol_server.device
    with LedController.open(pol_server.url, **FAST) as ctl:
        assert ctl.has_analyser and ctl.info.analyser and ctl.analyser is None
        assert ctl.status().analyser == "none"  # not turned since power-up
        ctl.set_analyser("parallel")
        assert ctl.status().analyser == "parallel" == device.analyser_state
        ctl.set_analyser("CROSS")
        ctl.set_analyser("crossed")  # already there: acknowledged at once, the motor does not move
        assert ctl.status().analyser == "crossed" == ctl.analyser
        with pytest.raises(ValueError, match="analyser state must be one of"):
            ctl.set_analyser("none")
    assert device.analyser_moves == 2 and len(_pol_requests(device)) == 3


def test_driver_waits_for_the_analyser_to_settle():
    device = DeviceSimulator(time_scale=1, analyser=True, analyser_settle_us=250_000)
    with SimulatorServer(device, transport=TRANSPORT) as srv, LedController.open(srv.url, **FAST) as ctl:
        t0 = time.monotonic()
        ctl.set_analyser("crossed")  # 0.25 s, longer than the 0.1 s reply timeout: no resend, no timeout
        took = time.monotonic() - t0
    assert took >= 0.25, took  # acknowledged only once settled (how much later: benchmarks/bench_simulator.py)
    assert len(_pol_requests(device)) == 1 and device.analyser_moves == 1


@pytest.mark.parametrize("fault, seen", [("no_reply", 2), ("garbled_reply", 2), ("wrong_checksum", 2),
                                         ("busy", 1), ("drop_request", 1)])
def test_a_resent_pol_turns_the_analyser_once(pol_server, fault, seen):
    """Reply lost or corrupted after the device turned: the resend (same seq) is answered from its cache."""
    with LedController.open(pol_server.url, **FAST) as ctl:
        pol_server.inject(fault)
        ctl.set_analyser("parallel")
        assert pol_server.pending_faults == []
        requests = _pol_requests(pol_server.device)  # what reached the device (busy/drop: the server ate one)
        assert len(requests) == seen and len(set(requests)) == 1  # resent with the same sequence number
        assert pol_server.device.analyser_moves == 1 and ctl.status().analyser == "parallel"


@pytest.mark.parametrize("fault, turns", [("disconnect", 1), ("disconnect_after", 2)])
def test_a_reconnection_during_pol_turns_to_the_new_state_once(pol_server, fault, turns):
    """The target is recorded before sending: the restore after the reconnection goes to the new state, never
    back to the old one first (measured 2 and 3 turns when the state was recorded only after the ACK).
    disconnect_after: the device turned, then restarted (forgetting its state), so the restore turns once more."""
    with LedController.open(pol_server.url, **FAST) as ctl:
        ctl.set_analyser("crossed")
        before = pol_server.device.analyser_moves
        pol_server.inject(fault)
        ctl.set_analyser("parallel")
        assert ctl.reconnect_count == 1 and ctl.status().analyser == "parallel"
        assert pol_server.device.analyser_moves - before == turns


def test_reconnection_restores_the_analyser(pol_server):
    with LedController.open(pol_server.url, **FAST) as ctl:
        ctl.set_analyser("crossed")
        pol_server.inject("disconnect")  # the device restarts: its analyser state is lost
        assert ctl.status().analyser == "crossed"
        assert ctl.reconnect_count == 1 and pol_server.device.resets >= 1


def test_no_analyser_is_a_clear_error_and_the_device_refuses_pol(controller, server):
    assert not controller.has_analyser and controller.status().analyser == "none"
    with pytest.raises(ControllerError, match=r"on .* \(SKINPS-LED 1.0.0-sim\) has no motorised analyser") as info:
        controller.set_analyser("parallel")
    assert not isinstance(info.value, DeviceError) and info.value.command == "POL PAR"
    assert _pol_requests(server.device) == []  # refused before anything was sent
    with pytest.raises(DeviceError, match="NAK 8 NOPOL no analyser fitted") as info:
        controller.command("POL", "PAR")  # a device without one says so
    assert info.value.code == ErrorCode.NOPOL
    reply = DeviceSimulator(time_scale=0, analyser=True).handle_line(encode_frame(5, "POL", "HALF"))[-1]
    assert reply.startswith(b"5 NAK 4 BAD_ARGUMENT state HALF not PAR or CROSS")


def test_firmware_turns_the_servo_once_per_change(analyser_firmware):
    proc, master, slave = start_firmware(analyser_firmware)
    times = []
    try:
        with LedController.open(os.ttyname(slave), **FAST) as ctl:
            assert ctl.has_analyser and ctl.status().analyser == "none"
            for state in ("parallel", "parallel", "crossed", "parallel"):
                t0 = time.monotonic()
                ctl.set_analyser(state)
                times.append(time.monotonic() - t0)
            assert ctl.status().analyser == "parallel"
        # raw: a repeated frame is answered from the retry cache; a bad state and a wrong count are refused
        first = _raw_exchange(slave, encode_frame(40, "POL", "CROSS"))
        again = _raw_exchange(slave, encode_frame(40, "POL", "CROSS"))
        bad = _raw_exchange(slave, encode_frame(41, "POL", "NONE"))
        many = _raw_exchange(slave, encode_frame(42, "POL", "PAR", "CROSS"))
    finally:
        stderr = stop_firmware(proc, master, slave)
    assert first == again and first.startswith(b"40 ACK POL CROSS*")
    assert bad.startswith(b"41 NAK 4 BAD_ARGUMENT") and many.startswith(b"42 NAK 4 BAD_ARGUMENT")
    servo = [line for line in stderr.splitlines() if line.startswith("SERVO")]
    assert servo == ["SERVO 44 0", "SERVO 44 90", "SERVO 44 0", "SERVO 44 90"]  # the repeats did not move it
    moved = [times[0], times[2], times[3]]
    # each change is acknowledged only after the settle time (millis(): ±1 ms); the repeat did not move the servo
    # (log above). How long the replies take: benchmarks/bench_firmware.py, not a test.
    assert all(t >= FIRMWARE_SETTLE_S - 0.002 for t in moved), times


POL_CONFORMANCE = [encode_frame(1, "ID"), encode_frame(2, "STATUS"), encode_frame(3, "POL", "PAR"),
                   encode_frame(3, "POL", "PAR"), encode_frame(4, "POL", "CROSS"), encode_frame(5, "POL", "CROSS"),
                   encode_frame(6, "STATUS"), encode_frame(7, "POL"), encode_frame(8, "POL", "par"),
                   encode_frame(9, "POL", "NONE")]


@pytest.mark.parametrize("fitted", [True, False], ids=["analyser", "none"])
def test_firmware_and_simulator_answer_pol_alike(analyser_firmware, firmware_binary, fitted):
    device = DeviceSimulator(time_scale=0, analyser=fitted)
    proc, master, slave = start_firmware(analyser_firmware if fitted else firmware_binary)
    try:
        firmware = [_raw_exchange(slave, line) for line in POL_CONFORMANCE]
    finally:
        stop_firmware(proc, master, slave)
    simulated = [device.handle_line(line)[-1] for line in POL_CONFORMANCE]
    assert [_normalise(r) for r in firmware] == [_normalise(r) for r in simulated]
    ident = decode_frame(firmware[0])
    assert ("POL=1" in ident.args) == fitted
    assert "POL=CROSS" in decode_frame(firmware[6]).args if fitted else \
        [decode_frame(r).args[:2] for r in firmware[2:6]] == [("8", "NOPOL")] * 4


# -- a device restart (brown-out, watchdog) with the link kept: issue 15 item 3 ----------------------------------
def test_a_restart_during_a_command_restores_and_verifies_the_state_before_the_resend(controller, server):
    for colour, us in EXPOSURES_US.items():
        controller.set_exposure(colour, us)
    controller.set_led(2, "green", True)
    server.inject("reset")  # the TRIGGER arrives, the device restarts (defaults) and says EVT BOOT
    result = controller.trigger()
    device = server.device
    assert controller.restart_count == 1 and controller.recoveries == controller.reconnect_count + 1
    assert (result.colour, result.exposure_us, result.count) == ("green", 2500, 1)  # not the default 10 ms
    assert device.exposures_us == {**device.exposures_us, **EXPOSURES_US} and device.lit == {(2, "green")}
    assert [t.exposure_us for t in device.triggers] == [2500]  # the restart's lost request never exposed


def test_a_restore_the_device_does_not_take_is_an_error(controller, server, monkeypatch):
    controller.set_exposure("red", 3000)
    monkeypatch.setitem(server.device._handlers, "EXPOSE", lambda frame: list(frame.args))  # ACKs, ignores
    server.device.reset()  # unannounced: the host learns it only from a reply
    with pytest.raises(ControllerError, match=r"state not re-established .*red exposure 10000 µs \(commanded 3000\)"):
        controller.restore_state()
