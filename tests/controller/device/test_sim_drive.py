"""The drive model of the simulated EPOS: modes, limits, supervision, fault injection (stepped time)."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import can
import canopen
import pytest

from controller.device import epos_objects as obj
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import SimFault, SimulatedEpos
from controller.errors import CommandRejected, ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.stand_up import STAND_UP_S


def _step(sim: SimulatedEpos, clock: Any, seconds: float) -> None:
    for _ in range(round(seconds / 0.001)):
        clock.advance(0.001)
        sim.advance(0.001)


def _enable_by_sdo(remote: canopen.RemoteNode) -> None:
    for word in (0x06, 0x07, 0x0F):
        remote.sdo[0x6040].raw = word
    assert remote.sdo[0x6041].raw & 0x6F == 0x27


def test_profile_velocity_mode_ramps_with_profile_acceleration(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any
) -> None:
    remote.sdo[0x6060].raw = 3
    assert remote.sdo[0x6061].raw == 3
    remote.sdo[0x6083].raw = 10_000  # rpm/s
    remote.sdo[0x60FF].raw = 2000
    _enable_by_sdo(remote)
    _step(sim, clock, 0.050)
    assert sim.value(obj.VELOCITY_DEMAND) == pytest.approx(500, abs=2)
    _step(sim, clock, 0.200)
    assert sim.value(obj.VELOCITY_DEMAND) == 2000
    # 0x2008 bit 3 is clear after power-on: 0x606C comes in 1 qc/ms steps (14.6 rpm).
    assert sim.value(obj.VELOCITY_ACTUAL) == pytest.approx(2000, abs=obj.velocity_step_rpm(4096))


def test_velocity_mode_limited_by_max_profile_velocity(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any
) -> None:
    remote.sdo[0x206B].raw = 5000
    remote.sdo[0x607F].raw = 3000  # lowered below the set-point already written
    _enable_by_sdo(remote)
    _step(sim, clock, 0.050)
    assert sim.value(obj.VELOCITY_DEMAND) == 3000
    assert remote.sdo[0x6041].raw & (1 << 11)  # internal limit active


def test_sustained_current_beyond_the_current_controller_trips_over_current(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any, motor: Any
) -> None:
    # 30 A at 1500 rpm: a test motor that ignores the 10 A output limit, beyond the 15 A hardware trip
    motor.amps_per_rpm = 0.02
    emcy: list[int] = []
    remote.emcy.add_callback(lambda error: emcy.append(error.code))
    remote.sdo[0x206B].raw = 1500
    _enable_by_sdo(remote)
    _step(sim, clock, 0.050)
    assert sim.drive_state is DriveState.FAULT
    assert not motor.powered
    assert remote.sdo[0x1003][1].raw == EposErrorCode.OVER_CURRENT
    assert remote.sdo[0x1001].raw & 0x03 == 0x03  # generic + current
    assert EposErrorCode.OVER_CURRENT in emcy


def test_error_history_is_cleared_by_writing_zero(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    sim.inject(SimFault.FOLLOWING_ERROR)
    sim.inject(SimFault.CAN_OVERRUN)
    assert remote.sdo[0x1003][0].raw == 2
    assert remote.sdo[0x1003][1].raw == EposErrorCode.CAN_OVERRUN  # newest first
    assert remote.sdo[0x1003][2].raw == EposErrorCode.FOLLOWING_ERROR
    remote.sdo[0x1003][0].raw = 0
    assert remote.sdo[0x1003][0].raw == 0
    assert remote.sdo[0x1003][1].raw == 0


def test_leaving_operational_while_enabled_faults_the_drive(
    remote: canopen.RemoteNode, sim: SimulatedEpos, motor: Any
) -> None:
    remote.nmt.send_command(0x01)
    _enable_by_sdo(remote)
    remote.nmt.send_command(0x80)  # pre-operational: the master went away (0x6007 = 1: fault)
    assert remote.sdo[0x1003][1].raw == EposErrorCode.CAN_LIFE_GUARD
    assert sim.drive_state in (DriveState.FAULT_REACTION_ACTIVE, DriveState.FAULT)


def test_spring_break_and_patient_behaviour_reach_the_physics(sim: SimulatedEpos, motor: Any) -> None:
    sim.inject(SimFault.SPRING_BREAK)
    assert motor.spring_broken
    assert sim.status().faults_injected == ("spring_break",)
    sim.clear(SimFault.SPRING_BREAK)
    assert not motor.spring_broken
    sim.set_patient_behaviour(PatientBehaviour.SPASTIC)
    assert motor.behaviour is PatientBehaviour.SPASTIC


def test_injection_refuses_bad_values(sim: SimulatedEpos) -> None:
    with pytest.raises(CommandRejected) as info:
        sim.inject(SimFault.DROP_FRAMES, 1.5)
    assert info.value.field == "value"
    with pytest.raises(CommandRejected):
        sim.inject(SimFault.DELAY_FRAMES, float("nan"))
    with pytest.raises(ValueError, match="dt_s"):
        sim.advance(float("nan"))


def test_node_id_is_checked(channel: str, motor: Any) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        with pytest.raises(ConfigurationError, match="node_id=0"):
            SimulatedEpos(bus, motor, node_id=0)
    finally:
        bus.shutdown()


def test_dropped_frames_make_some_feedback_stale(master: EposMaster, sim: SimulatedEpos, clock: Any) -> None:
    master.boot()
    sim.inject(SimFault.DROP_FRAMES, 0.3)
    stale = 0
    for _ in range(40):
        _step(sim, clock, 0.005)
        master.sync()
        stale += not master.wait_feedback(0.03).fresh
        master.step(DriveState.SWITCH_ON_DISABLED)
        master.write_command(DriveCommand(master.controlword, 0))
    assert 4 <= stale <= 36
    assert sim.network.dropped_tx > 0 and sim.network.dropped_rx > 0


def test_run_realtime_follows_the_wall_clock(channel: str, motor: Any) -> None:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor, clock=time.monotonic)
    drive.start()
    stop = threading.Event()
    runner = threading.Thread(target=drive.run_realtime, args=(stop,))
    started = time.monotonic()
    runner.start()
    time.sleep(0.2)
    stop.set()
    runner.join(1.0)
    elapsed = time.monotonic() - started
    drive.close()
    assert not runner.is_alive()
    assert 0.15 <= drive.status().sim_time_s <= elapsed + 0.01


def test_a_walking_patient_stands_up(channel: str) -> None:
    # Seated (as a free-knee calibration leaves the leg), a walker could not lift the hanging shank.
    orthosis = SimulatedOrthosis(default_parameters(3))
    sim = SimulatedEpos(can.Bus(interface="virtual", channel=channel), orthosis)
    try:
        sim.set_thigh_angle(math.pi / 2)
        sim.set_patient_behaviour(PatientBehaviour.HELD)
        assert orthosis.leg.thigh_angle_rad == pytest.approx(math.pi / 2)  # others keep the posture
        for walking in (PatientBehaviour.WALKER, PatientBehaviour.FATIGUING):
            sim.set_thigh_angle(math.pi / 2)
            sim.set_patient_behaviour(walking)
            assert orthosis.patient.behaviour is walking
            # It rises from the seat over STAND_UP_S, no walking yet, then walks standing.
            for _ in range(round(STAND_UP_S / 2.0 / 0.005)):
                orthosis.step(0.005)
            assert 0.1 < orthosis.leg.thigh_angle_rad < math.pi / 2 - 0.1, walking
            assert orthosis.gait_progress is None
            for _ in range(round(STAND_UP_S / 2.0 / 0.005) + 2):
                orthosis.step(0.005)
            assert orthosis.leg.thigh_angle_rad == 0.0, walking
            assert orthosis.gait_progress is not None
            # Already standing, a walker chosen again steps off at once.
            sim.set_patient_behaviour(walking)
            assert orthosis.leg.thigh_angle_rad == 0.0 and orthosis.gait_progress is not None
    finally:
        sim.close()


def test_velocity_actual_is_quantised_unless_measured_exactly(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any, motor: Any
) -> None:
    step = obj.velocity_step_rpm(4 * remote.sdo[0x2210][1].raw)
    assert step == pytest.approx(14.6484, abs=1e-4)  # 1 qc/ms at 4096 qc/rev
    remote.sdo[0x206B].raw = 1000
    _enable_by_sdo(remote)
    _step(sim, clock, 0.100)
    seen = remote.sdo[0x606C].raw
    assert seen % step == pytest.approx(0.0, abs=0.5) or seen % step == pytest.approx(step, abs=0.5)
    assert abs(seen - motor.velocity_rpm) <= step / 2 + 0.5
    remote.sdo[0x2008].raw = obj.MISC_MEASURE_MAIN_SPEED_EXACTLY
    _step(sim, clock, 0.010)
    assert remote.sdo[0x606C].raw == round(motor.velocity_rpm)
