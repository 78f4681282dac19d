"""Each check trips on a bad value and stays quiet on a value just inside its limit."""

from __future__ import annotations

import math

import pytest

from controller.safety import REACTIONS, FaultCode, FaultReaction, PatientLimits, SafetyLimits, SafetyState
from controller.settings import ControllerSettings

# (code, tick overrides just beyond the limit, overrides just inside it). Default limits: torque limit
# 10 N m (trip 12), knee speed 4 rad/s, device range [-0.09, 2.0] rad, spring 3 deflection
# [-0.2665, 0.2591] rad, heartbeat 0.3 s, console 1 s, backend 2 s, 3 overruns.
SINGLE_TICK_CASES = [
    (FaultCode.TORQUE_LIMIT, {"measured_torque_nm": 12.5}, {"measured_torque_nm": 11.9}),
    (FaultCode.TORQUE_LIMIT, {"measured_torque_nm": -12.5}, {"measured_torque_nm": -11.9}),
    (FaultCode.KNEE_OUT_OF_DEVICE_RANGE, {"knee_angle_rad": 2.05}, {"knee_angle_rad": 2.015}),
    (FaultCode.KNEE_OUT_OF_DEVICE_RANGE, {"knee_angle_rad": -0.12}, {"knee_angle_rad": -0.1}),
    (FaultCode.KNEE_VELOCITY_LIMIT, {"knee_velocity_rad_per_s": 4.1}, {"knee_velocity_rad_per_s": 3.9}),
    (FaultCode.KNEE_VELOCITY_LIMIT, {"knee_velocity_rad_per_s": -4.1}, {"knee_velocity_rad_per_s": -3.9}),
    (FaultCode.DEFLECTION_IMPLAUSIBLE, {"deflection_rad": 0.27}, {"deflection_rad": 0.25}),
    (FaultCode.DEFLECTION_IMPLAUSIBLE, {"deflection_rad": -0.27}, {"deflection_rad": -0.26}),
    (FaultCode.LOOP_OVERRUN, {"consecutive_overruns": 4}, {"consecutive_overruns": 3}),
    (
        FaultCode.DRIVE_HEARTBEAT_LOST,
        {"time_since_drive_heartbeat_s": 0.31},
        {"time_since_drive_heartbeat_s": 0.29},
    ),
    (FaultCode.DRIVE_HEARTBEAT_LOST, {"time_since_drive_heartbeat_s": math.inf}, {}),
    (FaultCode.DRIVE_EMCY, {"emcy_codes": (0x8611,)}, {"emcy_codes": (0x0000,)}),
    (FaultCode.CONSOLE_LOST, {"time_since_console_s": 1.1}, {"time_since_console_s": 0.9}),
    (FaultCode.CONSOLE_LOST, {"time_since_console_s": math.inf}, {"time_since_console_s": 0.0}),
    (FaultCode.BACKEND_LOST, {"time_since_backend_s": 2.1}, {"time_since_backend_s": 1.9}),
    (FaultCode.DRIVE_NOT_VERIFIED, {"drive_verified": False}, {"drive_verified": True}),
    (FaultCode.CALIBRATION_LOST, {"calibration_loaded": False}, {"calibration_loaded": True}),
    (FaultCode.NON_FINITE, {"desired_torque_nm": math.nan}, {"desired_torque_nm": 1e6}),
    (FaultCode.NON_FINITE, {"knee_angle_rad": math.inf}, {"knee_angle_rad": 1.0}),
    (FaultCode.NON_FINITE, {"time_since_console_s": math.nan}, {"time_since_console_s": 0.5}),
    (FaultCode.NON_FINITE, {"motor_velocity_command_rad_per_s": -math.inf}, {"desired_torque_nm": -1e300}),
]


def _expected_state(code: FaultCode) -> SafetyState:
    return {
        FaultReaction.QUICK_STOP: SafetyState.QUICK_STOP,
        FaultReaction.PROTECTIVE_STOP: SafetyState.STOPPING,
        FaultReaction.COMPLIANT_STOP: SafetyState.STOPPED_FAULT,
        FaultReaction.POWER_OFF: SafetyState.STOPPED_FAULT,
    }[REACTIONS[code]]


@pytest.mark.parametrize(("code", "bad", "good"), SINGLE_TICK_CASES)
def test_check_trips_beyond_its_limit(bench, code, bad, good):
    assert bench.enable_and_reach_active().state is SafetyState.ACTIVE
    out = bench.tick(**bad)
    assert [record.code for record in out.new_faults] == [code]
    assert out.state is _expected_state(code)
    assert out.active_fault is not None and out.active_fault.code is code
    assert out.new_faults[0].message  # the template formatted with its values


@pytest.mark.parametrize(("code", "bad", "good"), SINGLE_TICK_CASES)
def test_check_quiet_inside_its_limit(bench, code, bad, good):
    bench.enable_and_reach_active()
    out = bench.run(0.5, **good)
    assert bench.all_faults() == []
    assert out.state is SafetyState.ACTIVE


def test_link_timeouts_only_count_during_a_session(bench):
    bench.tick()
    out = bench.run(0.2, session_active=False, time_since_console_s=math.inf, time_since_backend_s=30.0)
    assert out.state is SafetyState.READY
    assert bench.all_faults() == []


def test_every_non_finite_field_trips(make_bench):
    names = [
        "knee_angle_rad",
        "knee_velocity_rad_per_s",
        "deflection_rad",
        "measured_torque_nm",
        "desired_torque_nm",
        "motor_velocity_command_rad_per_s",
        "time_since_drive_heartbeat_s",
        "time_since_console_s",
        "time_since_backend_s",
    ]
    for name in names:
        bench = make_bench()
        bench.enable_and_reach_active()
        out = bench.tick(**{name: math.nan})
        assert out.state is SafetyState.QUICK_STOP, name
        assert out.new_faults[0].code is FaultCode.NON_FINITE
        assert name in out.new_faults[0].message
        assert out.allowed_torque_nm == 0.0 and out.allowed_motor_velocity_rad_per_s == 0.0


def test_non_finite_trips_even_before_start_up(bench):
    out = bench.tick(drive_verified=False, knee_angle_rad=math.nan)
    assert out.new_faults[0].code is FaultCode.NON_FINITE
    assert out.state is SafetyState.QUICK_STOP


def test_patient_range_margin(make_bench):
    limits = SafetyLimits.from_settings(
        ControllerSettings(), PatientLimits(knee_min_rad=0.1, knee_max_rad=1.2)
    )
    bench = make_bench(limits)
    bench.enable_and_reach_active()
    bench.run(0.2, knee_angle_rad=1.29)  # beyond the patient limit, inside its margin: clamps only
    assert bench.all_faults() == []
    out = bench.tick(knee_angle_rad=1.31)
    assert out.new_faults[0].code is FaultCode.KNEE_OUT_OF_PATIENT_RANGE
    assert out.state is SafetyState.STOPPED_FAULT  # compliant: zero torque at once
    bench2 = make_bench(limits)
    bench2.enable_and_reach_active()
    assert bench2.tick(knee_angle_rad=-0.01).new_faults[0].code is FaultCode.KNEE_OUT_OF_PATIENT_RANGE


def test_stale_feedback_trips_after_max_stale_ticks(bench, limits):
    bench.enable_and_reach_active()
    for _ in range(limits.max_stale_ticks):
        bench.tick(feedback_fresh=False)
    assert bench.all_faults() == []
    bench.tick(feedback_fresh=True)  # a fresh set resets the count
    for _ in range(limits.max_stale_ticks):
        bench.tick(feedback_fresh=False)
    assert bench.all_faults() == []
    out = bench.tick(feedback_fresh=False)
    assert [r.code for r in out.new_faults] == [FaultCode.FEEDBACK_STALE]
    assert out.state is SafetyState.QUICK_STOP


def test_motor_encoder_jump(bench, limits):
    bench.enable_and_reach_active()
    start = round(bench.motor_counts)
    bench.tick(motor_position_counts=start + limits.motor_jump_counts)
    assert bench.all_faults() == []
    out = bench.tick(motor_position_counts=start + 2 * limits.motor_jump_counts + 1)
    assert [r.code for r in out.new_faults] == [FaultCode.MOTOR_ENCODER_JUMP]
    assert out.new_faults[0].value("jump_counts") == limits.motor_jump_counts + 1


def test_jump_threshold_scales_with_stale_ticks(bench, limits):
    bench.enable_and_reach_active()
    bench.tick(output_position_counts=0)
    bench.tick(output_position_counts=0, feedback_fresh=False)
    out = bench.tick(output_position_counts=2 * limits.output_jump_counts)  # two ticks' worth: fine
    assert out.new_faults == ()
    out = bench.tick(output_position_counts=3 * limits.output_jump_counts + 1)
    assert [r.code for r in out.new_faults] == [FaultCode.OUTPUT_ENCODER_JUMP]


def test_encoder_counts_wrap_without_a_jump(bench):
    bench.enable_and_reach_active()
    bench.tick(output_position_counts=2**31 - 3)
    out = bench.tick(output_position_counts=-(2**31) + 2)  # +5 counts across the int32 wrap
    assert out.new_faults == ()


def test_motor_encoder_frozen_while_commanded(bench, limits):
    bench.enable_and_reach_active()
    frozen_at = round(bench.motor_counts)
    faults = []
    for _ in range(40):
        out = bench.tick(motor_velocity_command_rad_per_s=50.0, motor_position_counts=frozen_at)
        faults += out.new_faults
    assert [r.code for r in faults] == [FaultCode.MOTOR_ENCODER_FROZEN]
    assert faults[0].value("frozen_s") >= limits.frozen_window_s


def test_motor_moving_as_commanded_is_not_frozen(bench):
    bench.enable_and_reach_active()
    bench.run(0.5, motor_velocity_command_rad_per_s=50.0)  # the bench's drive follows the command
    assert bench.all_faults() == []


def test_output_encoder_frozen_when_the_wheel_outruns_the_spring(bench, limits):
    bench.enable_and_reach_active()
    span = limits.deflection_max_rad - limits.deflection_min_rad
    out = bench.run(0.5, motor_velocity_command_rad_per_s=500.0, output_position_counts=0)
    records = [r for o in bench.outputs for r in o.new_faults]
    assert [r.code for r in records] == [FaultCode.OUTPUT_ENCODER_FROZEN]
    assert records[0].value("wheel_travel_rad") > span
    assert out.state is SafetyState.QUICK_STOP


def test_output_following_the_wheel_is_not_frozen(bench):
    bench.enable_and_reach_active()
    for _ in range(100):
        wheel_rad = bench.motor_counts * 2 * math.pi / (4096 * 150)
        bench.tick(
            motor_velocity_command_rad_per_s=500.0,
            output_position_counts=round(wheel_rad * 2000 / (2 * math.pi)),
        )
    assert bench.all_faults() == []


def test_watchdogs_wait_for_a_verified_drive(bench):
    out = bench.run(
        0.5,
        drive_verified=False,
        feedback_fresh=False,
        time_since_drive_heartbeat_s=math.inf,
        consecutive_overruns=50,
        emcy_codes=(0x8130,),
        deflection_rad=1.0,
        knee_angle_rad=3.0,
        session_active=False,
    )
    assert out.state is SafetyState.INHIBITED
    assert bench.all_faults() == []


def test_sensor_checks_wait_for_the_calibration(bench):
    out = bench.run(0.2, calibration_loaded=False, deflection_rad=1.0, measured_torque_nm=50.0)
    assert out.state is SafetyState.INHIBITED
    assert bench.all_faults() == []


def test_each_onset_is_recorded_once(bench):
    bench.enable_and_reach_active()
    bench.run(0.5, time_since_console_s=5.0)
    assert bench.all_faults() == [FaultCode.CONSOLE_LOST.value]


def test_quick_stop_fault_escalates_a_compliant_stop(bench):
    bench.enable_and_reach_active()
    assert bench.tick(time_since_console_s=5.0).state is SafetyState.STOPPED_FAULT
    out = bench.tick(time_since_console_s=5.0, consecutive_overruns=10)
    assert out.state is SafetyState.QUICK_STOP
    assert out.active_fault is not None and out.active_fault.code is FaultCode.CONSOLE_LOST
    assert bench.all_faults() == [FaultCode.CONSOLE_LOST.value, FaultCode.LOOP_OVERRUN.value]


def test_huge_but_finite_commands_are_clamped_not_faulted(bench, limits):
    bench.enable_and_reach_active()
    out = bench.tick(
        desired_torque_nm=1.7e308, motor_velocity_command_rad_per_s=1.7e308
    )  # their sum overflows
    assert out.new_faults == ()
    assert out.allowed_torque_nm == limits.torque_limit_nm
    assert out.allowed_motor_velocity_rad_per_s == limits.motor_velocity_limit_rad_per_s
