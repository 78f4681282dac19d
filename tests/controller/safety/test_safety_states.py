"""Start-up gating, enable ramp, latching, reset, safe states and the emergency stop."""

from __future__ import annotations

import itertools
import threading

import pytest

from controller import compiled
from controller.errors import CommandRejected
from controller.modes import ControlMode
from controller.safety import (
    SAFE_STATE_BY_MODE,
    DriveAction,
    FaultCode,
    LimitFlag,
    SafeState,
    SafetyState,
    SafetySupervisor,
)
from controller.safety.faults import REACTIONS, FaultReaction

TICK_S = 0.005  # the bench's tick (conftest)


def test_nothing_moves_until_verified_calibrated_and_enabled(bench):
    out = bench.run(0.2, drive_verified=False, desired_torque_nm=5.0, motor_velocity_command_rad_per_s=100.0)
    assert out.state is SafetyState.INHIBITED
    assert (out.allowed_torque_nm, out.allowed_motor_velocity_rad_per_s) == (0.0, 0.0)
    assert out.drive_action is DriveAction.DISABLED
    assert out.limit_flags & LimitFlag.MOTION_INHIBITED
    with pytest.raises(CommandRejected, match="drive is not configured") as err:
        bench.supervisor.enable()
    assert err.value.field == "enable"
    out = bench.run(0.2, calibration_loaded=False, desired_torque_nm=5.0)
    assert out.state is SafetyState.INHIBITED
    with pytest.raises(CommandRejected, match="calibration"):
        bench.supervisor.enable()
    out = bench.run(0.2, desired_torque_nm=5.0, motor_velocity_command_rad_per_s=100.0)
    assert out.state is SafetyState.READY  # allowed, but not yet enabled by a clinician
    assert (out.allowed_torque_nm, out.allowed_motor_velocity_rad_per_s) == (0.0, 0.0)
    assert out.drive_action is DriveAction.DISABLED


def test_losing_a_prerequisite_while_ready_inhibits_again(bench):
    bench.tick()
    assert bench.tick(calibration_loaded=False).state is SafetyState.INHIBITED
    assert bench.tick().state is SafetyState.READY


def test_torque_returns_through_a_ramp_of_at_least_one_second(bench, clock, limits):
    bench.tick(desired_torque_nm=8.0)
    bench.supervisor.enable()
    first = bench.tick(desired_torque_nm=8.0)
    assert first.state is SafetyState.RAMPING_UP
    assert first.torque_scale == 0.0 and first.allowed_torque_nm == 0.0
    t_start = clock.t_s
    scales = [first.torque_scale]
    while bench.outputs[-1].torque_scale < 1.0:
        out = bench.tick(desired_torque_nm=8.0)
        scales.append(out.torque_scale)
        assert out.allowed_torque_nm == pytest.approx(8.0 * out.torque_scale)
        assert out.limit_flags & LimitFlag.RAMP or out.torque_scale == 1.0
    assert clock.t_s - t_start >= limits.enable_ramp_s >= 1.0
    assert clock.t_s - t_start < limits.enable_ramp_s + 2 * TICK_S
    assert all(b >= a for a, b in itertools.pairwise(scales))
    assert max(b - a for a, b in itertools.pairwise(scales)) <= TICK_S / limits.enable_ramp_s + 1e-12
    assert bench.outputs[-1].state is SafetyState.ACTIVE


def test_enable_by_input_edge_and_not_by_a_held_level(bench):
    out = bench.run(0.2, enable_requested=True)  # held since start-up: not a request
    assert out.state is SafetyState.READY
    bench.tick(enable_requested=False)
    assert bench.tick(enable_requested=True).state is SafetyState.RAMPING_UP


def test_enable_rejections(bench, clock, limits):
    # The console timeout as a protective stop, whose ramp a reset may not cut short.
    table = {**REACTIONS, FaultCode.CONSOLE_LOST: FaultReaction.PROTECTIVE_STOP}
    bench.supervisor = SafetySupervisor(limits, clock=clock, reactions=table)
    bench.enable_and_reach_active()
    with pytest.raises(CommandRejected, match="already enabled"):
        bench.supervisor.enable()
    bench.tick(time_since_console_s=5.0)
    with pytest.raises(CommandRejected, match="console_lost is latched"):
        bench.supervisor.enable()
    with pytest.raises(CommandRejected, match="still ramping"):
        bench.supervisor.reset_fault()


def test_reset_without_a_fault_is_rejected(bench):
    bench.tick()
    with pytest.raises(CommandRejected, match="no latched fault") as err:
        bench.supervisor.reset_fault()
    assert err.value.field == "reset_fault"


@pytest.mark.parametrize("mode", list(ControlMode))
def test_protective_stop_ramps_down_then_enters_the_modes_safe_state(bench, clock, limits, mode):
    # The knee speed trip as a protective stop (the chosen table stops it compliantly).
    table = {**REACTIONS, FaultCode.KNEE_VELOCITY_LIMIT: FaultReaction.PROTECTIVE_STOP}
    bench.supervisor = SafetySupervisor(limits, clock=clock, reactions=table)
    bench.enable_and_reach_active(mode=mode, desired_torque_nm=6.0)
    t_fault = clock.t_s + TICK_S
    out = bench.tick(mode=mode, desired_torque_nm=6.0, knee_velocity_rad_per_s=5.0)
    assert out.state is SafetyState.STOPPING
    assert out.new_faults[0].t_s == t_fault
    torques = [out.allowed_torque_nm]
    while out.state is SafetyState.STOPPING:
        out = bench.tick(mode=mode, desired_torque_nm=6.0, motor_velocity_command_rad_per_s=30.0)
        torques.append(out.allowed_torque_nm)
    assert all(b <= a for a, b in itertools.pairwise(torques))
    assert clock.t_s - t_fault == pytest.approx(limits.stop_ramp_s, abs=1.5 * TICK_S)
    assert out.state is SafetyState.STOPPED_FAULT
    assert out.allowed_torque_nm == 0.0
    if SAFE_STATE_BY_MODE[mode] is SafeState.FREE:
        # The torque loop keeps following the leg at zero torque.
        assert out.drive_action is DriveAction.RUN
        assert out.allowed_motor_velocity_rad_per_s == 30.0
    else:
        assert out.drive_action is DriveAction.HOLD
        assert out.allowed_motor_velocity_rad_per_s == 0.0
    later = bench.run(2.0, mode=mode, desired_torque_nm=6.0)
    assert later.state is SafetyState.STOPPED_FAULT and later.allowed_torque_nm == 0.0


def test_walking_modes_end_free_and_rest_modes_end_held():
    assert SAFE_STATE_BY_MODE[ControlMode.TRANSPARENT] is SafeState.FREE
    assert SAFE_STATE_BY_MODE[ControlMode.VARIABLE_IMPEDANCE] is SafeState.FREE
    assert SAFE_STATE_BY_MODE[ControlMode.TORQUE_TRACKING] is SafeState.HOLD
    assert SAFE_STATE_BY_MODE[ControlMode.POSITION_HOLD] is SafeState.HOLD
    assert set(SAFE_STATE_BY_MODE) == set(ControlMode)


def test_latched_fault_needs_reset_and_a_new_enable_then_ramps(bench, clock, limits):
    bench.enable_and_reach_active(desired_torque_nm=5.0)
    bench.tick(desired_torque_nm=5.0, consecutive_overruns=10)
    out = bench.run(1.0, desired_torque_nm=5.0, enable_requested=True)  # the condition has cleared
    assert out.state is SafetyState.QUICK_STOP
    assert out.drive_action is DriveAction.QUICK_STOP
    assert out.allowed_torque_nm == 0.0
    bench.supervisor.reset_fault()
    out = bench.run(1.0, desired_torque_nm=5.0, enable_requested=True)  # no new edge: stays put
    assert out.state is SafetyState.READY and out.allowed_torque_nm == 0.0
    assert out.active_fault is None
    bench.supervisor.enable()
    first = bench.tick(desired_torque_nm=5.0)
    assert first.state is SafetyState.RAMPING_UP and first.allowed_torque_nm == 0.0
    t0 = clock.t_s
    out = first
    while out.state is SafetyState.RAMPING_UP:
        out = bench.tick(desired_torque_nm=5.0)
    assert clock.t_s - t0 >= 1.0
    assert out.allowed_torque_nm == 5.0


def test_a_persisting_condition_trips_again_after_reset(bench):
    bench.enable_and_reach_active()
    bench.run(1.0, time_since_console_s=5.0)
    bench.supervisor.reset_fault()
    out = bench.tick(time_since_console_s=5.0)
    assert out.state is SafetyState.STOPPED_FAULT
    assert [r.code for r in out.new_faults] == [FaultCode.CONSOLE_LOST]
    assert bench.all_faults() == [FaultCode.CONSOLE_LOST.value] * 2
    with pytest.raises(CommandRejected):
        bench.supervisor.enable()


def test_fault_while_ready_latches_without_powering_the_drive(bench):
    bench.tick()
    out = bench.tick(time_since_console_s=5.0, motor_velocity_command_rad_per_s=50.0)
    assert out.state is SafetyState.STOPPED_FAULT
    assert out.drive_action is DriveAction.DISABLED
    assert out.allowed_motor_velocity_rad_per_s == 0.0


def test_clinician_stop_ramps_down_to_ready_without_a_fault(bench, limits):
    bench.enable_and_reach_active(desired_torque_nm=4.0)
    bench.supervisor.disable()
    out = bench.tick(desired_torque_nm=4.0)
    assert out.state is SafetyState.STOPPING
    out = bench.run(limits.stop_ramp_s + 0.05, desired_torque_nm=4.0)
    assert out.state is SafetyState.READY
    assert out.drive_action is DriveAction.DISABLED
    assert out.active_fault is None and bench.all_faults() == []
    bench.supervisor.enable()
    assert bench.tick().state is SafetyState.RAMPING_UP


def test_fault_records_carry_reason_time_and_values(bench, clock):
    bench.enable_and_reach_active()
    out = bench.tick(measured_torque_nm=-13.25)
    record = out.new_faults[0]
    assert record.code is FaultCode.TORQUE_LIMIT
    assert record.t_s == clock.t_s
    assert record.value("measured_torque_nm") == -13.25
    assert record.value("trip_nm") == 12.0
    assert "-13.25 N m" in record.message and "12.00" in record.message
    assert bench.supervisor.fault_log == (record,)


def test_emergency_stop_wins_from_any_state(bench):
    bench.enable_and_reach_active(desired_torque_nm=5.0)
    bench.supervisor.emergency_stop("stop button, session screen")
    out = bench.tick(desired_torque_nm=5.0, motor_velocity_command_rad_per_s=90.0)
    # A compliant stop: no torque at once, the torque loop keeps running on zero torque (the knee free).
    assert out.state is SafetyState.STOPPED_FAULT
    assert out.drive_action is DriveAction.RUN
    assert (out.allowed_torque_nm, out.torque_scale) == (0.0, 0.0)
    assert out.allowed_motor_velocity_rad_per_s == 90.0  # the torque loop's command on zero torque
    assert out.new_faults[0].code is FaultCode.EMERGENCY_STOP
    assert "stop button, session screen" in out.new_faults[0].message
    with pytest.raises(CommandRejected):
        bench.supervisor.enable()
    # Pressed before start-up too: latched even though nothing was moving.
    other = type(bench)(bench.supervisor.limits, type(bench.clock)())
    other.supervisor.emergency_stop("pressed at start-up")
    out = other.tick()
    assert out.state is SafetyState.STOPPED_FAULT and out.drive_action is DriveAction.DISABLED


@pytest.mark.skipif(
    compiled.active(),
    reason="the hook is a tuple subclass's __iter__, which compiled code does not call (it indexes the "
    "tuple); the lock it checks is the same code on both paths (run with GENU_COMPILED=0)",
)
def test_emergency_stop_from_another_thread_during_a_check(bench):
    bench.enable_and_reach_active(desired_torque_nm=5.0)
    pressed = []

    def press_from_other_thread() -> None:
        worker = threading.Thread(target=bench.supervisor.emergency_stop, args=("console thread",))
        worker.start()
        worker.join(timeout=5.0)
        assert not worker.is_alive()  # never blocks on the lock the check holds
        pressed.append(True)

    class PressWhenRead(tuple):
        """EMCY list whose reading, halfway through check(), presses the stop from another thread.

        It holds one "error reset" (code 0, not a fault) so that the supervisor reads it at all."""

        def __iter__(self):
            press_from_other_thread()
            return super().__iter__()

    out = bench.tick(
        desired_torque_nm=5.0, motor_velocity_command_rad_per_s=90.0, emcy_codes=PressWhenRead((0,))
    )
    assert pressed == [True]
    assert out.state is SafetyState.STOPPED_FAULT
    assert out.allowed_torque_nm == 0.0 and out.torque_scale == 0.0  # the compliant stop, this very tick
    assert [r.code for r in out.new_faults] == [FaultCode.EMERGENCY_STOP]


def test_emergency_stop_pressed_as_a_check_begins(bench):
    bench.enable_and_reach_active(desired_torque_nm=5.0)
    bench.clock.on_read = lambda: bench.supervisor.emergency_stop("read of the clock")
    out = bench.tick(desired_torque_nm=5.0)
    assert out.state is SafetyState.STOPPED_FAULT and out.allowed_torque_nm == 0.0


def test_emergency_stop_hammered_from_threads_while_ticking(make_bench):
    bench = make_bench()
    bench.enable_and_reach_active(desired_torque_nm=5.0)
    go = threading.Event()
    pressed = threading.Event()

    def presser() -> None:
        go.wait()
        for i in range(50):
            bench.supervisor.emergency_stop(f"press {i}")
        pressed.set()

    threads = [threading.Thread(target=presser) for _ in range(3)]
    for thread in threads:
        thread.start()
    go.set()
    ticks_after_press = 0
    for _ in range(2000):
        was_pressed = pressed.is_set()  # a press that returned before this tick began
        out = bench.tick(desired_torque_nm=5.0)
        if was_pressed:
            ticks_after_press += 1
            assert out.state is SafetyState.STOPPED_FAULT
            if ticks_after_press > 3:
                break
    for thread in threads:
        thread.join(timeout=5.0)
    out = bench.tick(desired_torque_nm=5.0)
    assert out.state is SafetyState.STOPPED_FAULT and out.allowed_torque_nm == 0.0
    estops = [r for r in bench.supervisor.fault_log if r.code is FaultCode.EMERGENCY_STOP]
    assert len(estops) == 150  # every press recorded, none lost


def test_non_finite_velocity_command_in_the_split_call(bench):
    bench.enable_and_reach_active()
    assert (
        bench.supervisor.clamp_motor_velocity_command(1e9)
        == bench.supervisor.limits.motor_velocity_limit_rad_per_s
    )
    assert bench.supervisor.clamp_motor_velocity_command(float("nan")) == 0.0
    assert bench.supervisor.state is SafetyState.QUICK_STOP
    assert bench.supervisor.clamp_motor_velocity_command(100.0) == 0.0
    out = bench.tick()
    assert [r.code for r in out.new_faults] == [FaultCode.NON_FINITE]
