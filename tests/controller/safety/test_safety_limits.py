"""Limits: built from the settings, narrowed per patient, refused with the field and its limit."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from controller.errors import CommandRejected
from controller.safety import FaultCode, FaultReaction, FaultRecord, PatientLimits, SafetyLimits
from controller.safety.faults import REACTIONS, template_of
from controller.safety.limits import SPRING_TORQUE_CAPACITY_NM, spring_deflection_range_rad
from controller.settings import ControllerSettings


def test_from_settings_takes_the_configured_values():
    settings = ControllerSettings(torque_limit_nm=12.0, knee_speed_limit_rad_per_s=3.0, loop_rate_hz=1000.0)
    limits = SafetyLimits.from_settings(settings)
    assert limits.torque_limit_nm == 12.0
    assert limits.measured_torque_trip_nm == pytest.approx(14.4)
    assert (limits.device_knee_min_rad, limits.device_knee_max_rad) == (
        settings.knee_min_rad,
        settings.knee_max_rad,
    )
    assert limits.knee_speed_limit_rad_per_s == 3.0
    # omega_m = N * omega_ww: 3 rad/s at the wheel is 150 * 3 rad/s (4297 rpm) at the motor.
    assert limits.motor_velocity_limit_rad_per_s == pytest.approx(150 * 3.0)
    # 8200 rpm for 1 ms is 560 motor counts; 15 rad/s for 1 ms is 4.8 output counts; both x 1.5.
    assert limits.motor_jump_counts == math.ceil(1.5 * 8200 / 60 * 4096 / 1000)
    assert limits.output_jump_counts == math.ceil(1.5 * 15 / (2 * math.pi) * 2000 / 1000)
    assert limits.console_timeout_s == settings.console_timeout_s
    assert limits.enable_ramp_s >= 1.0


def test_patient_narrows_the_configured_limits():
    patient = PatientLimits(
        torque_limit_nm=4.0, knee_min_rad=0.1, knee_max_rad=1.3, knee_speed_limit_rad_per_s=2.0
    )
    limits = SafetyLimits.from_settings(ControllerSettings(), patient)
    assert (limits.torque_limit_nm, limits.knee_min_rad, limits.knee_max_rad) == (4.0, 0.1, 1.3)
    assert limits.measured_torque_trip_nm == 5.0  # at least 1 N m above a small limit
    assert limits.knee_speed_limit_rad_per_s == 2.0


@pytest.mark.parametrize(
    ("patient", "field", "words"),
    [
        (PatientLimits(torque_limit_nm=11.0), "torque_limit_nm", "may not exceed the configured 10.0"),
        (PatientLimits(knee_min_rad=-0.2), "knee_min_rad", "may not be below the configured -0.09"),
        (PatientLimits(knee_max_rad=2.5), "knee_max_rad", "may not exceed the configured 2.0"),
        (PatientLimits(knee_speed_limit_rad_per_s=4.5), "knee_speed_limit_rad_per_s", "configured 4.0"),
        (PatientLimits(torque_limit_nm=math.nan), "torque_limit_nm", "finite"),
        (PatientLimits(torque_limit_nm=-1.0), "torque_limit_nm", "(0, 15.0]"),
        (PatientLimits(knee_min_rad=1.0, knee_max_rad=1.05), "knee_max_rad", "twice range_taper_rad"),
    ],
)
def test_patient_cannot_widen_or_break_the_limits(patient, field, words):
    with pytest.raises(CommandRejected) as err:
        SafetyLimits.from_settings(ControllerSettings(), patient)
    assert err.value.field == field
    assert words in err.value.reason


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"torque_limit_nm": 15.5}, "torque_limit_nm"),
        ({"measured_torque_trip_nm": 9.0}, "measured_torque_trip_nm"),
        ({"measured_torque_trip_nm": 30.0}, "measured_torque_trip_nm"),
        ({"device_knee_max_rad": 2.2}, "device_knee_min_rad"),
        ({"knee_min_rad": -0.5}, "knee_min_rad"),
        ({"knee_speed_limit_rad_per_s": 6.0}, "knee_speed_limit_rad_per_s"),
        ({"motor_velocity_limit_rad_per_s": 900.0}, "motor_velocity_limit_rad_per_s"),
        ({"deflection_max_rad": math.inf}, "deflection_max_rad"),
        ({"deflection_min_rad": 0.1}, "deflection_min_rad"),
        ({"enable_ramp_s": 0.5}, "enable_ramp_s"),
        ({"stop_ramp_s": 0.0}, "stop_ramp_s"),
        ({"stop_ramp_s": math.nan}, "stop_ramp_s"),
        ({"console_timeout_s": 6.0}, "console_timeout_s"),
        ({"max_consecutive_overruns": 0}, "max_consecutive_overruns"),
        ({"max_stale_ticks": 1000}, "max_stale_ticks"),
        ({"motor_jump_counts": 0}, "motor_jump_counts"),
    ],
)
def test_bad_limit_values_are_refused_with_the_field(limits, change, field):
    with pytest.raises(CommandRejected) as err:
        replace(limits, **change)
    assert err.value.field == field
    assert field in err.value.reason


def test_spring_deflection_range_from_capacity_stiffness_and_backlash():
    # Spring 1: 27 N m over 82 (extension) and 85 (compression) N m/rad, plus the 0.0044 rad backlash.
    low, high = spring_deflection_range_rad(1)
    assert pytest.approx(27.0) == SPRING_TORQUE_CAPACITY_NM
    assert low == pytest.approx(-(27.0 / 82.0 + 0.0044))
    assert high == pytest.approx(27.0 / 85.0 + 0.0044)
    # Stiffer springs deflect less for the same torque.
    assert spring_deflection_range_rad(3)[1] < spring_deflection_range_rad(2)[1] < high
    with pytest.raises(CommandRejected):
        spring_deflection_range_rad(4)
    assert SafetyLimits.from_settings(ControllerSettings(spring=1)).deflection_max_rad == pytest.approx(high)


def test_every_fault_has_a_reaction_and_a_readable_template():
    assert set(REACTIONS) == set(FaultCode)
    for code in FaultCode:
        assert REACTIONS[code] in FaultReaction
        assert template_of(code)


def test_sensor_and_bus_faults_quick_stop_and_the_others_stop_compliantly():
    quick = {
        FaultCode.DEFLECTION_IMPLAUSIBLE,
        FaultCode.MOTOR_ENCODER_FROZEN,
        FaultCode.OUTPUT_ENCODER_JUMP,
        FaultCode.FEEDBACK_STALE,
        FaultCode.DRIVE_HEARTBEAT_LOST,
        FaultCode.DRIVE_EMCY,
        FaultCode.LOOP_OVERRUN,
        FaultCode.NON_FINITE,
    }
    compliant = {
        FaultCode.CONSOLE_LOST,
        FaultCode.BACKEND_LOST,
        FaultCode.TORQUE_LIMIT,
        FaultCode.KNEE_VELOCITY_LIMIT,
        FaultCode.KNEE_OUT_OF_PATIENT_RANGE,
        FaultCode.EMERGENCY_STOP,
    }
    assert all(REACTIONS[code] is FaultReaction.QUICK_STOP for code in quick)
    assert all(REACTIONS[code] is FaultReaction.COMPLIANT_STOP for code in compliant)
    assert REACTIONS[FaultCode.SPRING_TORQUE_MISMATCH] is FaultReaction.PROTECTIVE_STOP


def test_fault_record_message_from_template():
    record = FaultRecord.create(FaultCode.DRIVE_HEARTBEAT_LOST, 12.5, (("since_s", 0.4), ("timeout_s", 0.3)))
    assert record.reaction is FaultReaction.QUICK_STOP
    assert record.message == "no drive heartbeat for 0.400 s (timeout 0.300 s)"
    assert record.value("since_s") == 0.4
    with pytest.raises(KeyError):
        record.value("other")
