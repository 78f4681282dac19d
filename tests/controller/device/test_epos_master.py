"""EposMaster against the simulated EPOS on an in-process virtual bus, time stepped by the test."""

from __future__ import annotations

import socket
import struct
import threading
from typing import Any

import can
import pytest
from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError

from controller.device import epos_objects as obj
from controller.device.cia402 import DriveState, decode_statusword
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import NmtState, SimFault, SimulatedEpos
from controller.errors import CommandRejected, ConfigurationError, DeviceError, DriveConfigurationMismatch
from controller.settings import CanSettings

TICK_S = 0.005


def tick(master: EposMaster, sim: SimulatedEpos, clock: Any, target: DriveState, rpm: int) -> DriveFeedback:
    """One 200 Hz loop tick: physics for 5 ms (1 ms steps), SYNC, feedback, state machine, RPDO."""
    for _ in range(5):
        clock.advance(0.001)
        sim.advance(0.001)
    master.sync()
    feedback = master.wait_feedback(0.5)
    master.step(target)
    master.write_command(DriveCommand(master.controlword, rpm))
    return feedback


def test_boot_writes_and_verifies_the_configuration(any_master: EposMaster, any_sim: SimulatedEpos) -> None:
    master, sim = any_master, any_sim
    config = DriveConfiguration()
    master.boot()
    for address, value, _ in config.parameters(master.profile):
        assert sim.value(address) == value
    assert sim.value(obj.CONSUMER_HEARTBEAT_1) == (127 << 16) | 50
    master.sync()
    feedback = master.wait_feedback(0.5)
    assert feedback.fresh  # PDOs flow: the drive is operational
    assert sim.nmt_state is NmtState.OPERATIONAL
    assert sim.drive_state is DriveState.SWITCH_ON_DISABLED
    assert master.state is DriveState.SWITCH_ON_DISABLED


def test_configuration_mismatch_is_detected_and_leaves_the_drive_disabled(
    master: EposMaster, sim: SimulatedEpos
) -> None:
    # A drive that silently keeps its own max profile velocity (as a firmware that clamps would).
    def lying_read(index: int, subindex: int, od: Any) -> int | None:
        return 5000 if index == 0x607F else None

    sim.node.add_read_callback(lying_read)
    expected = "0x607F:00 max profile velocity: wrote 8200, read back 5000"
    with pytest.raises(DriveConfigurationMismatch, match=expected):
        master.boot()
    assert sim.drive_state is DriveState.SWITCH_ON_DISABLED
    assert sim.nmt_state is NmtState.PRE_OPERATIONAL
    assert not sim.status().power_stage_on


def test_refused_parameter_is_a_mismatch(master: EposMaster, sim: SimulatedEpos) -> None:
    sim.node.object_dictionary[0x6085].max = 1000  # a drive with a lower quick-stop limit
    with pytest.raises(DriveConfigurationMismatch, match=r"0x6085:00 .*SDO abort 0x06090031"):
        master.boot()


def test_configuration_is_validated() -> None:
    with pytest.raises(ConfigurationError, match="max_velocity_rpm"):
        DriveConfiguration(max_velocity_rpm=9000)
    with pytest.raises(ConfigurationError, match="consumer_heartbeat_ms"):
        DriveConfiguration(consumer_heartbeat_ms=10, controller_heartbeat_ms=10)


def test_enable_run_and_quick_stop(
    any_master: EposMaster, any_sim: SimulatedEpos, clock: Any, motor: Any
) -> None:
    master, sim = any_master, any_sim  # the EPOS 24/5 and the generic CiA 402 drive
    master.boot()
    assert master.drive_to(DriveState.OPERATION_ENABLED) is DriveState.OPERATION_ENABLED
    for _ in range(40):
        feedback = tick(master, sim, clock, DriveState.OPERATION_ENABLED, 1500)
    assert feedback.fresh
    assert feedback.motor_velocity_rpm == pytest.approx(1500, abs=5)
    assert feedback.current_ma > 0
    assert feedback.current_ma == pytest.approx(motor.current * 1000, abs=6)  # in mA on both drives
    assert feedback.motor_position_counts > 0
    gear_counts = feedback.motor_position_counts * 2000 / 4096 / 150  # rigid gear in the test physics
    assert feedback.output_position_counts == pytest.approx(gear_counts, abs=2)
    states = [tick(master, sim, clock, DriveState.QUICK_STOP_ACTIVE, 1500).statusword for _ in range(10)]
    seen = [decode_statusword(word) for word in states]
    assert DriveState.QUICK_STOP_ACTIVE in seen  # the ramp, 1500 rpm at 100 000 rpm/s: 15 ms
    assert seen[-1] is DriveState.SWITCH_ON_DISABLED  # quick stop option code 2
    assert not motor.powered


def test_velocity_is_clamped_and_bad_commands_refused(
    master: EposMaster, sim: SimulatedEpos, clock: Any
) -> None:
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    tick(master, sim, clock, DriveState.OPERATION_ENABLED, 20_000)
    tick(master, sim, clock, DriveState.OPERATION_ENABLED, 20_000)
    assert sim.value(obj.VELOCITY_MODE_SETTING) == 8200
    with pytest.raises(CommandRejected) as info:
        master.write_command(DriveCommand(0x0F, 1.5))  # type: ignore[arg-type]
    assert info.value.field == "target_velocity_rpm"
    with pytest.raises(CommandRejected):
        master.write_command(DriveCommand(0x1_0000, 0))


@pytest.mark.parametrize(
    ("fault", "code"),
    [
        (SimFault.OVER_CURRENT, EposErrorCode.OVER_CURRENT),
        (SimFault.FOLLOWING_ERROR, EposErrorCode.FOLLOWING_ERROR),
        (SimFault.MOTOR_ENCODER_FROZEN, EposErrorCode.POSITION_SENSOR),
        (SimFault.OUTPUT_ENCODER_JUMPING, EposErrorCode.AUXILIARY_POSITION_SENSOR),
        (SimFault.CAN_OVERRUN, EposErrorCode.CAN_OVERRUN),
    ],
)
def test_injected_fault_sends_emcy_and_needs_a_reset(
    master: EposMaster, sim: SimulatedEpos, clock: Any, motor: Any, fault: SimFault, code: EposErrorCode
) -> None:
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    for _ in range(20):
        tick(master, sim, clock, DriveState.OPERATION_ENABLED, 1000)
    sim.inject(fault)
    for _ in range(10):
        feedback = tick(master, sim, clock, DriveState.OPERATION_ENABLED, 1000)
    report = master.active_fault
    assert report is not None and report.code is code and report.name == code.name
    assert master.state is DriveState.FAULT
    assert feedback.current_ma == 0 and not motor.powered
    assert sim.value(obj.ERROR_REGISTER) & 0x01
    assert sim.value((0x1003, 1)) == code
    sim.clear(fault)
    master.reset_fault()
    for _ in range(3):
        tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.state is DriveState.SWITCH_ON_DISABLED
    assert master.active_fault is None  # the drive sent the "no error" EMCY


def test_fault_reset_while_the_cause_persists_faults_again(
    master: EposMaster, sim: SimulatedEpos, clock: Any
) -> None:
    master.boot()
    sim.inject(SimFault.MOTOR_ENCODER_FROZEN)
    master.reset_fault()
    for _ in range(4):
        tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.state is DriveState.FAULT


@pytest.mark.parametrize("rpm", [3000, 8200])  # 8200 rpm: the longest quick-stop ramp, 82 ms
def test_controller_heartbeat_loss_stops_the_drive_within_150_ms(
    any_master: EposMaster, any_sim: SimulatedEpos, clock: Any, motor: Any, rpm: int
) -> None:
    master, sim = any_master, any_sim
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    for _ in range(60):
        tick(master, sim, clock, DriveState.OPERATION_ENABLED, rpm)
    assert sim.status().current_a > 0
    last_beat = master.last_heartbeat_sent_s
    master.stop_heartbeat()  # the loop goes on, the heartbeat does not: as a hung heartbeat task
    stopped_at = None
    for _ in range(60):
        tick(master, sim, clock, DriveState.OPERATION_ENABLED, rpm)
        status = sim.status()
        if stopped_at is None and status.current_a == 0.0 and not status.power_stage_on:
            stopped_at = clock()
    assert stopped_at is not None
    delay = stopped_at - last_beat
    assert 0.050 <= delay <= 0.150  # not before the consumer time (50 ms), not after the bound
    assert master.active_fault is not None and master.active_fault.code is EposErrorCode.CAN_LIFE_GUARD
    assert master.state is DriveState.FAULT


def test_silent_bus_makes_feedback_stale(master: EposMaster, sim: SimulatedEpos, clock: Any) -> None:
    master.boot()
    tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.read_feedback().fresh
    sim.inject(SimFault.BUS_SILENCE)
    master.sync()
    feedback = master.wait_feedback(0.05)
    assert not feedback.fresh
    sim.clear(SimFault.BUS_SILENCE)
    assert tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0).fresh


def test_delayed_frames_arrive_late(master: EposMaster, sim: SimulatedEpos, clock: Any) -> None:
    master.boot()
    sim.inject(SimFault.DELAY_FRAMES, 0.003)
    master.sync()
    assert not master.wait_feedback(0.05).fresh  # held in the drive's queue
    clock.advance(0.004)
    sim.advance(0.004)
    assert master.wait_feedback(0.5).fresh


def test_drive_heartbeat_is_monitored(master: EposMaster, sim: SimulatedEpos, clock: Any) -> None:
    master.boot()  # 0x1017 = 20 ms
    for _ in range(10):
        tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.time_since_drive_heartbeat_s() <= 0.025
    assert master.drive_nmt_state == NmtState.OPERATIONAL
    sim.inject(SimFault.BUS_SILENCE)
    for _ in range(20):
        clock.advance(0.005)
        sim.advance(0.005)
    assert master.time_since_drive_heartbeat_s() >= 0.1


def test_quick_stop_now_from_another_thread(
    master: EposMaster, sim: SimulatedEpos, clock: Any, motor: Any
) -> None:
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    for _ in range(20):
        tick(master, sim, clock, DriveState.OPERATION_ENABLED, 2000)
    stopper = threading.Thread(target=master.quick_stop_now)
    stopper.start()
    stopper.join()
    assert master.controlword == 0x0002
    seen = []
    for _ in range(10):  # the loop, now following a quick stop target, keeps the controlword
        seen.append(decode_statusword(tick(master, sim, clock, DriveState.QUICK_STOP_ACTIVE, 0).statusword))
    assert seen[0] is DriveState.QUICK_STOP_ACTIVE
    assert seen[-1] is DriveState.SWITCH_ON_DISABLED and not motor.powered


def test_emcy_codes_grow_with_every_emcy(master: EposMaster, sim: SimulatedEpos, clock: Any) -> None:
    master.boot()
    sim.inject(SimFault.FOLLOWING_ERROR)
    tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.emcy_codes == (0x8611,)
    sim.clear()
    master.reset_fault()
    for _ in range(3):
        tick(master, sim, clock, DriveState.SWITCH_ON_DISABLED, 0)
    assert master.emcy_codes == (0x8611, 0x0000)


def test_unreachable_bus_is_a_device_error() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # nothing listens there once the probe closes
    master = EposMaster(CanSettings(interface="remote", channel=f"ws://127.0.0.1:{port}/"))
    with pytest.raises(DeviceError, match="cannot open the CAN bus"):
        master.open()


def test_commands_before_boot_are_refused(master: EposMaster) -> None:
    with pytest.raises(DeviceError, match="not booted"):
        master.write_command(DriveCommand(0x06, 0))
    master.quick_stop_now()  # harmless: nothing was ever enabled


def _tick_frames(listener: can.BusABC) -> list[tuple[int, bytes]]:
    """RPDO1, controller heartbeat and SYNC frames seen on the bus so far, in order."""
    seen = []
    while (msg := listener.recv(0.05)) is not None:
        if msg.arbitration_id in (0x201, 0x77F, 0x080):
            seen.append((msg.arbitration_id, bytes(msg.data)))
    return seen


def test_the_command_is_sent_with_the_next_sync_in_one_burst(
    master: EposMaster, sim: SimulatedEpos, channel: str
) -> None:
    master.boot()
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        master.write_command(DriveCommand(0x06, 1234))
        assert _tick_frames(listener) == []  # queued: the drive applies it at the next SYNC anyway
        master.sync()  # first sync: the heartbeat is due
        rpdo = (0x201, struct.pack("<Hi", 0x06, 1234))
        assert _tick_frames(listener) == [rpdo, (0x77F, b"\x05"), (0x080, b"")]
        master.sync()  # nothing queued, heartbeat not due (the test clock stands still): SYNC alone
        assert _tick_frames(listener) == [(0x080, b"")]
    finally:
        listener.shutdown()
    assert sim.value(obj.VELOCITY_MODE_SETTING) == 1234


def test_quick_stop_replaces_the_queued_command(master: EposMaster, sim: SimulatedEpos, channel: str) -> None:
    master.boot()
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        master.write_command(DriveCommand(0x0F, 3000))
        master.quick_stop_now()  # e.g. the estop listener, between the loop's write and its SYNC
        quick_stop = (0x201, struct.pack("<Hi", 0x02, 0))
        assert _tick_frames(listener) == [quick_stop]  # at once
        master.sync()
        assert [frame for frame in _tick_frames(listener) if frame[0] == 0x201] == [quick_stop]
    finally:
        listener.shutdown()
    assert sim.value(obj.CONTROLWORD) == 0x02


def test_a_quick_stop_is_never_followed_by_an_older_command(
    master: EposMaster, sim: SimulatedEpos, channel: str
) -> None:
    """A quick stop after the tick's burst goes behind it, and the next SYNC carries it again."""
    master.boot()
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        master.write_command(DriveCommand(0x0F, 3000))
        master.sync()
        master.quick_stop_now()
        enable = (0x201, struct.pack("<Hi", 0x0F, 3000))
        quick_stop = (0x201, struct.pack("<Hi", 0x02, 0))
        assert _tick_frames(listener) == [enable, (0x77F, b"\x05"), (0x080, b""), quick_stop]
        master.sync()
        assert _tick_frames(listener) == [quick_stop, (0x080, b"")]
    finally:
        listener.shutdown()


def test_optional_objects_the_drive_lacks_are_skipped_and_the_others_written(
    master: EposMaster, sim: SimulatedEpos
) -> None:
    master.boot()  # the simulated EPOS 24/5 has no 0x1006, 0x605A, 0x6007
    assert master.skipped_parameters == (
        "0x1006:00 communication cycle period",
        "0x605A:00 quick stop option code",
        "0x6007:00 abort connection option code",
    )
    assert sim.value(obj.MISCELLANEOUS_CONFIGURATION) & obj.MISC_MEASURE_MAIN_SPEED_EXACTLY


def test_an_optional_object_the_drive_has_is_written_and_read_back(
    master: EposMaster, sim: SimulatedEpos
) -> None:
    var = objectdictionary.ODVariable("Quick stop option code", 0x605A, 0)
    var.data_type = objectdictionary.INTEGER16
    var.access_type = "rw"
    var.default = 0
    sim.node.object_dictionary.add_object(var)
    master.boot()
    assert sim.value(obj.QUICK_STOP_OPTION_CODE) == 2
    assert "0x605A:00 quick stop option code" not in master.skipped_parameters


def test_an_optional_object_refused_otherwise_fails_the_boot(master: EposMaster, sim: SimulatedEpos) -> None:
    def refusing_read(index: int, subindex: int, od: Any) -> int | None:
        if index == 0x2008:
            raise SdoAbortedError(0x08000020)  # "cannot be transferred": not an absent object
        return None

    sim.node.add_read_callback(refusing_read)
    with pytest.raises(DriveConfigurationMismatch, match=r"0x2008:00 .*SDO abort 0x08000020"):
        master.boot()
    assert sim.drive_state is DriveState.SWITCH_ON_DISABLED
