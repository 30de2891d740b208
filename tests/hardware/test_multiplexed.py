"""MULTI (several dies at their own drive in one exposure): firmware, simulator and driver agree; the driver and
the capture sequence verify what each multiplexed frame lit."""

import os

import pytest

from napari_skinps.hardware import (
    CaptureSetupError,
    ControllerArgumentError,
    ControllerError,
    DeviceError,
    DeviceSimulator,
    ErrorCode,
    ProtocolError,
)
from napari_skinps.hardware.capture_records import CapturePlan, multi_problem
from napari_skinps.hardware.protocol import decode_frame, encode_frame
from napari_skinps.hardware.records import TriggerResult
from napari_skinps.hardware.rig import SIMULATOR, open_rig
from napari_skinps.synthetic.rendering import SkinSampleSettings

import firmware_host
from test_led_controller import FAST, _build_firmware, _normalise, _raw_exchange

DIES = {(0, "red"): 600, (1, "green"): 800, (2, "blue"): 1000}
#: MULTI and every refusal the protocol lists for it (docs/protocol.md), then a plain TRIGGER after it.
MULTI_CONFORMANCE = [
    encode_frame(1, "ID"), encode_frame(2, "MULTI", 3000, "0:R:600", "1:G:800", "2:B:1000"),
    encode_frame(2, "MULTI", 3000, "0:R:600", "1:G:800", "2:B:1000"),  # a retry: answered from the cache
    encode_frame(3, "STATUS"), encode_frame(4, "MULTI", 2000, "3:W:1"),
    encode_frame(5, "MULTI", 3000), encode_frame(6, "MULTI", 0, "0:R:5"), encode_frame(7, "MULTI", 3000000, "0:R:5"),
    encode_frame(8, "MULTI", 3000, "0:R:0"), encode_frame(9, "MULTI", 3000, "0:R:1001"),
    encode_frame(10, "MULTI", 3000, "4:R:10"), encode_frame(11, "MULTI", 3000, "0:Q:10"),
    encode_frame(12, "MULTI", 3000, "0R10"), encode_frame(13, "MULTI", 3000, "0:R:"),
    encode_frame(14, "MULTI", 3000, "0:R:10", "0:R:20"),
    encode_frame(15, "MULTI", 3000, *[f"{i}:{c}:10" for i in range(2) for c in "RGBW"[:4]][:7]),
    encode_frame(16, "MULTI", "x", "0:R:10"), encode_frame(17, "TRIGGER", 1, "G"), encode_frame(18, "STATUS")]


@pytest.fixture(scope="module")
def firmware_binary(tmp_path_factory):
    return _build_firmware(tmp_path_factory.mktemp("firmware_multi"))


def test_firmware_and_simulator_answer_multi_alike(firmware_binary):
    device = DeviceSimulator(time_scale=0)
    proc, master, slave = firmware_host.start(firmware_binary)
    try:
        firmware = [_raw_exchange(slave, line) for line in MULTI_CONFORMANCE]
    finally:
        firmware_host.stop(proc, master, slave)
    simulated = [device.handle_line(line)[-1] for line in MULTI_CONFORMANCE]
    assert [_normalise(r) for r in firmware] == [_normalise(r) for r in simulated]
    # the documented reply: counter, exposure, the dies lit and their drive echoed; the refusals are BAD_ARGUMENT
    ok = decode_frame(firmware[1])
    assert ok.args[:3] == ("MULTI", "N=1", "US=3000") and "LEDS=1240" in ok.args and "D=0:R:600,1:G:800,2:B:1000" \
        in ok.args
    assert "MULTI=1" in decode_frame(firmware[0]).args
    codes = [decode_frame(r).args[0] for r in firmware[5:17]]
    assert codes == [str(int(ErrorCode.BAD_ARGUMENT))] * 12
    assert "LEDS=0000" in decode_frame(firmware[3]).args  # every die off again after MULTI


def test_firmware_dims_a_die_by_its_on_time_within_the_exposure(firmware_binary):
    """A die at 500 ‰ is lit for about half of the exposure, centred; a die at full drive for all of it."""
    # the host build's virtual clock (100 us per reading): the measured on-times do not depend on the host's load
    proc, master, slave = firmware_host.start(firmware_binary, SKINPS_CLOCK_STEP_US="100")
    try:
        reply = decode_frame(_raw_exchange(slave, encode_frame(1, "MULTI", 60000, "0:R:1000", "1:G:500"),
                                           timeout_s=3.0))
    finally:
        log = firmware_host.stop(proc, master, slave)
    assert reply.verb == "ACK"
    trig = [int(line.split()[2]) for line in log.splitlines() if line.startswith("TRIGGER_US")]
    t_on, t_off = trig[-2], trig[-1]
    events = [tuple(int(v) for v in line.split()[1:]) for line in log.splitlines() if line.startswith("DIE")]
    red = [t for pin, level, t in events if pin == 2]   # LED 0 red: pin 2; LED 1 green: pin 7 (firmware/README)
    green = [(level, t) for pin, level, t in events if pin == 7]
    assert red[-2] <= t_on and red[-1] >= t_off  # full drive: lit before the trigger until after it
    (on_level, g_on), (off_level, g_off) = green[-2], green[-1]
    assert (on_level, off_level) == (1, 0) and t_on < g_on < g_off <= t_off
    exposure = t_off - t_on
    assert (g_off - g_on) / exposure == pytest.approx(0.5, abs=0.02)  # 500 ‰, to a few clock steps
    middle = (g_on + g_off) / 2 - t_on
    assert middle / exposure == pytest.approx(0.5, abs=0.02)  # centred


def test_driver_multi_records_dies_and_drive(controller, server):
    assert controller.has_multi
    result = controller.multi(4000, DIES)
    assert result.colour == "multi" and result.exposure_us == 4000 and result.leds == frozenset(DIES)
    assert result.drive == DIES
    record = server.device.triggers[-1]
    assert record.leds == frozenset(DIES) and dict(record.drive) == DIES and record.exposure_us == 4000
    assert record.drive_of((0, "red")) == pytest.approx(0.6)
    assert controller.status().leds == frozenset()


@pytest.mark.parametrize("dies, match", [({}, "1…6"), ({(0, "red"): 0}, "1…1000"), ({(4, "red"): 10}, "index"),
                                         ({(0, "purple"): 10}, "colour"), ({(0, "red"): 1.5}, "1…1000")])
def test_driver_checks_multi_arguments_before_sending(controller, server, dies, match):
    sent = len(server.device.log)
    with pytest.raises(ControllerArgumentError, match=match):
        controller.multi(4000, dies)
    assert len(server.device.log) == sent


def test_driver_catches_a_device_lighting_the_wrong_led(controller, server, monkeypatch):
    honest = server.device._cmd_multi

    def wrong_led(frame):  # a firmware bug: LED 3 instead of LED 2 for blue
        return honest(frame.__class__(frame.seq, frame.verb, tuple(a.replace("2:B", "3:B") for a in frame.args)))

    monkeypatch.setitem(server.device._handlers, "MULTI", wrong_led)
    with pytest.raises(ProtocolError, match=r"MULTI reply reports lit dies .*\(3, 'blue'\)"):
        controller.multi(4000, DIES)


def test_sequence_check_catches_a_wrong_led_or_a_restarted_counter():
    asked = TriggerResult(5, "multi", 4000, 4001, frozenset(DIES), 0.0, 0.0, dict(DIES))
    assert multi_problem(asked, DIES, 4000, 4) is None
    wrong = TriggerResult(5, "multi", 4000, 4001, frozenset({(0, "red"), (1, "green"), (3, "blue")}), 0.0, 0.0,
                          None)
    assert "(3, 'blue')" in multi_problem(wrong, DIES, 4000, 4)
    assert "trigger count 1 after 4" in multi_problem(TriggerResult(1, "multi", 4000, 4001, frozenset(DIES),
                                                                    0.0, 0.0, dict(DIES)), DIES, 4000, 4)


def test_multiplexed_capture_retakes_the_frame_after_an_unannounced_restart():
    with open_rig(SIMULATOR, time_scale=0, sim_settings=SkinSampleSettings(shape=(32, 32)),
                  camera_options={"sensor": "rgb"}, controller_options=FAST) as rig:
        rig.server.inject("reset_unannounced", count=1, after=3)
        result = rig.capture(CapturePlan(multiplexed=True))
    assert len(result.frames) == 4 and any("frame" in w and "retaken" in w for w in result.warnings), result.warnings
    # the device exposed the plan's frames in order, one of them twice (the discarded one and its retake)
    lit = [frozenset(d for d, _ in t.drive) for t in rig.server.device.triggers if t.colour == "multi"]
    planned = [frozenset(f) for f in CapturePlan(multiplexed=True).multiplex_frames]
    assert len(lit) == 5 and [d for i, d in enumerate(lit) if i == 0 or d != lit[i - 1]] == planned


def test_controller_without_multi_is_refused_before_any_frame(monkeypatch):
    honest = DeviceSimulator._cmd_id
    monkeypatch.setattr(DeviceSimulator, "_cmd_id", lambda self, frame: [a for a in honest(self, frame)
                                                                         if a != "MULTI=1"])
    with open_rig(SIMULATOR, time_scale=0, sim_settings=SkinSampleSettings(shape=(32, 32)),
                  camera_options={"sensor": "rgb"}) as rig:
        assert not rig.controller.has_multi
        with pytest.raises(ControllerError, match="no MULTI command"):
            rig.controller.multi(4000, DIES)
        with pytest.raises(CaptureSetupError, match="no MULTI command"):
            rig.capture(CapturePlan(multiplexed=True))
        assert rig.server.device.triggers == []


def test_monochrome_camera_is_refused_for_a_multiplexed_capture():
    with open_rig(SIMULATOR, time_scale=0, sim_settings=SkinSampleSettings(shape=(32, 32))) as rig:
        with pytest.raises(CaptureSetupError, match="needs an RGB camera"):
            rig.capture(CapturePlan(multiplexed=True))


def test_over_temperature_refuses_multi(controller, server):
    server.device.temperature_c = 75.0
    with pytest.raises(DeviceError) as info:
        controller.multi(4000, DIES)
    assert info.value.code == ErrorCode.OVER_TEMPERATURE


@pytest.mark.parametrize("changes, match", [({"colours": ("red", "green")}, "red, green, blue"),
                                            ({"lights": (0, 1)}, ">= 3 lights"),
                                            ({"polariser_states": ("parallel", "crossed")}, "polariser")])
def test_multiplexed_plan_needs_three_colours_three_lights_no_polariser(changes, match):
    with pytest.raises(CaptureSetupError, match=match):
        CapturePlan(multiplexed=True, **changes)


def test_multiplexed_plan_balances_drive_by_exposure_ratio():
    plan = CapturePlan(exposures_us={"red": 6000, "green": 8000, "blue": 10000}, multiplexed=True)
    assert plan.frame_exposure_us == 10000 and plan.drive_permille == {"red": 600, "green": 800, "blue": 1000}
    frames = plan.multiplex_frames
    assert len(frames) == plan.n_frames == 4
    assert frames[3] == {(3, "red"): 600, (0, "green"): 800, (1, "blue"): 1000}  # k, k+1, k+2 mod 4
    # every LED is seen once in every colour
    assert sorted(d for f in frames for d in f) == sorted((i, c) for i in range(4) for c in ("red", "green", "blue"))


if os.name != "posix":  # the firmware tests need a pty
    pytestmark = pytest.mark.skip("POSIX only")
