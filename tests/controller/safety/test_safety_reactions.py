"""The four stop reactions and the table that picks one per fault (docs/safety.md, "The safe state of
a stop, measured")."""

from __future__ import annotations

import math

import pytest

from controller.modes import ControlMode
from controller.safety import SafetyLimits, SafetySupervisor
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction
from controller.safety.states import DriveAction, SafetyState
from tests.controller.safety.conftest import TICK_S, Bench, FakeClock


def _bench(limits: SafetyLimits, **reactions: FaultReaction) -> Bench:
    bench = Bench(limits, FakeClock())
    table = {**REACTIONS, **{FaultCode(code): reaction for code, reaction in reactions.items()}}
    bench.supervisor = SafetySupervisor(limits, clock=bench.clock, reactions=table)
    return bench


def test_the_chosen_table_stops_the_clinicians_stop_compliantly_and_untrusted_sensors_with_the_drive():
    assert REACTIONS[FaultCode.EMERGENCY_STOP] is FaultReaction.COMPLIANT_STOP
    assert REACTIONS[FaultCode.TORQUE_LIMIT] is FaultReaction.COMPLIANT_STOP
    for code in (FaultCode.FEEDBACK_STALE, FaultCode.DRIVE_EMCY, FaultCode.MOTOR_ENCODER_JUMP):
        assert REACTIONS[code] is FaultReaction.QUICK_STOP, code
    # Only faults that leave the torque estimate valid may keep the torque loop running.
    untrusted = {
        FaultCode.KNEE_OUT_OF_DEVICE_RANGE, FaultCode.DEFLECTION_IMPLAUSIBLE, FaultCode.MOTOR_ENCODER_FROZEN,
        FaultCode.OUTPUT_ENCODER_FROZEN, FaultCode.MOTOR_ENCODER_JUMP, FaultCode.OUTPUT_ENCODER_JUMP,
        FaultCode.LOOP_OVERRUN, FaultCode.FEEDBACK_STALE, FaultCode.DRIVE_HEARTBEAT_LOST,
        FaultCode.DRIVE_EMCY, FaultCode.DRIVE_NOT_VERIFIED, FaultCode.CALIBRATION_LOST, FaultCode.NON_FINITE,
    }  # fmt: skip
    loop_kept = {FaultReaction.COMPLIANT_STOP, FaultReaction.PROTECTIVE_STOP}
    assert not [code for code in untrusted if REACTIONS[code] in loop_kept]


def test_a_compliant_stop_drops_the_torque_at_once_and_keeps_the_torque_loop(limits):
    bench = _bench(limits)
    bench.enable_and_reach_active(desired_torque_nm=6.0)
    bench.supervisor.emergency_stop("stop")
    out = bench.tick(desired_torque_nm=6.0, motor_velocity_command_rad_per_s=-40.0)
    assert out.new_faults[0].reaction is FaultReaction.COMPLIANT_STOP
    assert (out.state, out.drive_action, out.allowed_torque_nm) == (
        SafetyState.STOPPED_FAULT,
        DriveAction.RUN,
        0.0,
    )
    assert out.allowed_motor_velocity_rad_per_s == -40.0
    out = bench.run(2.0, desired_torque_nm=6.0)
    assert (out.state, out.drive_action, out.allowed_torque_nm) == (
        SafetyState.STOPPED_FAULT,
        DriveAction.RUN,
        0.0,
    )
    # The velocity command stays clamped, and the supervisor will not re-enable by itself.
    out = bench.tick(motor_velocity_command_rad_per_s=1e6)
    assert out.allowed_motor_velocity_rad_per_s == limits.motor_velocity_limit_rad_per_s
    bench.supervisor.reset_fault()
    assert bench.tick().state is SafetyState.READY


def test_a_sensor_fault_during_a_compliant_stop_escalates_to_the_quick_stop(limits):
    bench = _bench(limits)
    bench.enable_and_reach_active()
    bench.supervisor.emergency_stop("stop")
    bench.tick()
    out = bench.tick(consecutive_overruns=10)
    assert (out.state, out.drive_action) == (SafetyState.QUICK_STOP, DriveAction.QUICK_STOP)
    # ... and a later compliant fault never weakens it.
    bench.supervisor.emergency_stop("stop again")
    out = bench.tick()
    assert (out.state, out.drive_action) == (SafetyState.QUICK_STOP, DriveAction.QUICK_STOP)


def test_power_off_disables_the_power_stage_at_once(limits):
    bench = _bench(limits, emergency_stop=FaultReaction.POWER_OFF)
    bench.enable_and_reach_active(desired_torque_nm=6.0)
    bench.supervisor.emergency_stop("stop")
    out = bench.tick(desired_torque_nm=6.0, motor_velocity_command_rad_per_s=30.0)
    assert out.new_faults[0].reaction is FaultReaction.POWER_OFF
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.DISABLED)
    assert (out.allowed_torque_nm, out.allowed_motor_velocity_rad_per_s) == (0.0, 0.0)


def test_a_protective_emergency_stop_ends_in_the_exercises_safe_state(limits):
    for mode, action in (
        (ControlMode.TRANSPARENT, DriveAction.RUN),
        (ControlMode.TORQUE_TRACKING, DriveAction.HOLD),
    ):
        bench = _bench(limits, emergency_stop=FaultReaction.PROTECTIVE_STOP)
        bench.base = bench.base._replace(mode=mode)
        bench.enable_and_reach_active()
        bench.supervisor.emergency_stop("stop")
        assert bench.tick().state is SafetyState.STOPPING
        out = bench.run(0.6)
        assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, action), mode


def test_a_protective_stop_into_a_free_safe_state_is_bounded_as_a_compliant_stop_is(limits):
    from controller.safety.compliant_stop import COMPLIANT_STOP_MAX_S

    bench = _bench(limits, emergency_stop=FaultReaction.PROTECTIVE_STOP)
    bench.base = bench.base._replace(mode=ControlMode.TRANSPARENT)
    bench.enable_and_reach_active()
    bench.supervisor.emergency_stop("stop")
    out = bench.run(0.6)  # the ramp, then the FREE safe state: the torque loop runs on zero torque
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.RUN)
    assert bench.run(COMPLIANT_STOP_MAX_S - 0.2).drive_action is DriveAction.RUN
    assert bench.run(0.3).drive_action is DriveAction.DISABLED


def test_a_table_without_every_fault_is_refused(limits):
    table = dict(REACTIONS)
    del table[FaultCode.CONSOLE_LOST]
    with pytest.raises(ValueError, match="console_lost"):
        SafetySupervisor(limits, reactions=table)


def _compliantly_stopped(limits: SafetyLimits) -> Bench:
    bench = _bench(limits)
    bench.enable_and_reach_active()
    bench.supervisor.emergency_stop("stop")
    out = bench.tick()
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.RUN)
    return bench


def test_a_compliant_stop_left_alone_ends_with_the_power_stage_off(limits):
    from controller.safety.compliant_stop import COMPLIANT_STOP_MAX_S

    bench = _compliantly_stopped(limits)
    assert bench.run(COMPLIANT_STOP_MAX_S - 0.1).drive_action is DriveAction.RUN
    out = bench.run(0.2)
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.DISABLED)
    bench.supervisor.reset_fault()
    assert bench.tick().state is SafetyState.READY


def test_the_clinicians_stop_takes_the_power_stage_off_in_a_compliant_stop(limits):
    bench = _compliantly_stopped(limits)
    bench.supervisor.disable()  # what closing the session does
    out = bench.tick()
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.DISABLED)
    assert out.active_fault is not None  # still latched: a reset is needed


def test_a_compliant_stop_yields_to_a_leg_that_drives_it_and_escalates_when_the_loop_pushes(limits):
    from controller.safety.compliant_stop import COMPLIANT_STOP_YIELDING_KNEE_SPEED_RAD_PER_S as YIELDING

    bench = _compliantly_stopped(limits)
    high = limits.measured_torque_trip_nm * 1.2
    # A walking leg drives the zero-torque loop, which lags it: the torque opposes the knee's motion
    # for as long as the leg pushes, and the stop keeps following it.
    for knee_velocity in (1.0, -1.0):
        out = bench.run(0.5, measured_torque_nm=-knee_velocity * high, knee_velocity_rad_per_s=knee_velocity)
        assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.RUN), knee_velocity
    # A knee barely moving is held by that torque, not yielding to it ...
    crawl = YIELDING / 2.0
    out = bench.run(0.06, measured_torque_nm=-high, knee_velocity_rad_per_s=crawl)
    assert (out.state, out.drive_action) == (SafetyState.QUICK_STOP, DriveAction.QUICK_STOP)


@pytest.mark.parametrize(
    "tick",
    [
        # a torque along the knee's motion: the loop pushes the leg
        lambda k, high: {"measured_torque_nm": high, "knee_velocity_rad_per_s": 1.0},
        # beyond the design torque, yielding or not
        lambda k, high: {"measured_torque_nm": 16.0, "knee_velocity_rad_per_s": -1.0},
        # a held knee's count of dither against the torque, one tick in three
        lambda k, high: {"measured_torque_nm": high, "knee_velocity_rad_per_s": -0.2 if k % 3 == 0 else 0.0},
        # an unstable loop oscillating at 10 Hz with the knee: pushing half of each cycle
        lambda k, high: {
            "measured_torque_nm": 3.0 * high * math.sin(2.0 * math.pi * 10.0 * k * TICK_S),
            "knee_velocity_rad_per_s": math.sin(2.0 * math.pi * 10.0 * k * TICK_S + math.pi / 2.0),
        },
    ],
    ids=["pushing", "beyond_design_torque", "held_with_dither", "oscillating_10_hz"],
)
def test_a_compliant_stop_whose_torque_pushes_escalates_to_the_quick_stop(limits, tick):
    bench = _compliantly_stopped(limits)
    high = limits.measured_torque_trip_nm * 1.2
    for k in range(round(0.3 / TICK_S)):
        out = bench.tick(**tick(k, high))
        if out.state is SafetyState.QUICK_STOP:
            break
    assert (out.state, out.drive_action) == (SafetyState.QUICK_STOP, DriveAction.QUICK_STOP)
    assert k * TICK_S <= 0.2, k * TICK_S


def test_the_watchdogs_stay_armed_while_a_stop_keeps_the_drive_running(limits):
    bench = _compliantly_stopped(limits)
    out = bench.tick(session_active=False, time_since_console_s=limits.console_timeout_s + 1.0)
    assert [f.code for f in out.new_faults] == [FaultCode.CONSOLE_LOST]
    # Nobody watches the free-running stop any more: it ends powered off.
    assert (out.state, out.drive_action) == (SafetyState.STOPPED_FAULT, DriveAction.DISABLED)


def test_a_compliant_stop_whose_torque_stays_beyond_the_trip_escalates_to_the_quick_stop(limits):
    bench = _compliantly_stopped(limits)
    high = limits.measured_torque_trip_nm * 1.2
    # A short excursion (a push) does not escalate ...
    assert bench.run(0.03, measured_torque_nm=high).state is SafetyState.STOPPED_FAULT
    assert bench.run(0.03).state is SafetyState.STOPPED_FAULT
    # ... a torque that stays beyond the trip (an unstable loop) does, within about 50 ms.
    out = bench.run(0.06, measured_torque_nm=-high)
    assert (out.state, out.drive_action) == (SafetyState.QUICK_STOP, DriveAction.QUICK_STOP)
    escalation = [f for o in bench.outputs for f in o.new_faults if f.reaction is FaultReaction.QUICK_STOP]
    assert [f.code for f in escalation] == [FaultCode.TORQUE_LIMIT]
