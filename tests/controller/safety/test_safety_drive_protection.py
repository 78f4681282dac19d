"""The drive-side protections: above the controller's limits, yet safe on their own."""

from __future__ import annotations

import math

import pytest

from controller.errors import ConfigurationError
from controller.safety import ActuatorConstants, PatientLimits, SafetyLimits, drive_protection_parameters
from controller.safety.limits import SPRING_TORQUE_CAPACITY_NM
from controller.settings import ControllerSettings


def _limits(torque_nm: float) -> SafetyLimits:
    return SafetyLimits.from_settings(ControllerSettings(torque_limit_nm=torque_nm))


def test_torque_to_current_conversion():
    constants = ActuatorConstants()
    # tau_out = N k_t i eta = 150 * 0.0302 * 1 A * 0.7
    assert constants.output_torque_nm(1.0) == pytest.approx(3.171)
    assert constants.current_for_torque_a(constants.output_torque_nm(2.5)) == pytest.approx(2.5)


@pytest.mark.parametrize("torque_nm", [2.0, 6.0, 10.0, 15.0])
def test_current_limit_sits_slightly_above_the_controller_limit_and_stays_safe(torque_nm):
    constants = ActuatorConstants()
    protection = drive_protection_parameters(_limits(torque_nm), constants)
    current_a = protection.current_limit_ma / 1000.0
    nominal_torque_at_limit = constants.output_torque_nm(current_a)
    assert torque_nm < nominal_torque_at_limit <= 1.12 * torque_nm
    # Even a lossless gear could not push the springs beyond their capacity.
    assert constants.output_torque_nm(current_a, efficiency=1.0) <= SPRING_TORQUE_CAPACITY_NM
    assert protection.current_limit_ma <= constants.drive_peak_current_ma


def test_fifteen_newton_metres_needs_about_five_amperes():
    protection = drive_protection_parameters(_limits(15.0))
    assert protection.current_limit_ma == math.ceil(1.1 * 15.0 / (150 * 0.0302 * 0.7) * 1000)
    assert 5000 < protection.current_limit_ma < 5300


def test_unsafe_current_limit_is_refused():
    # A very lossy gear would need so much current that a lossless one would overload the spring.
    with pytest.raises(ConfigurationError, match="lossless gear"):
        drive_protection_parameters(_limits(15.0), ActuatorConstants(gear_efficiency=0.4))
    with pytest.raises(ConfigurationError, match="gear_efficiency"):
        ActuatorConstants(gear_efficiency=1.5)


def test_velocity_following_error_and_heartbeat():
    limits = SafetyLimits.from_settings(ControllerSettings(), PatientLimits(knee_speed_limit_rad_per_s=2.0))
    protection = drive_protection_parameters(limits, controller_heartbeat_period_ms=20)
    limit_rpm = limits.motor_velocity_limit_rad_per_s * 60.0 / (2.0 * math.pi)  # 0x607F is in rpm
    assert limit_rpm < protection.max_velocity_rpm <= 1.1 * limit_rpm + 1
    fast = drive_protection_parameters(_limits(10.0))
    assert fast.max_velocity_rpm <= 8200
    # Following error: the largest plausible deflection, in motor counts (N * 4096 / 2 pi per rad).
    max_deflection = max(-limits.deflection_min_rad, limits.deflection_max_rad)
    assert protection.max_following_error == math.ceil(max_deflection * 150 * 4096 / (2 * math.pi))
    assert protection.heartbeat_consumer_ms == 60
    assert protection.heartbeat_consumer_entry(0x7F) == (0x7F << 16) | 60
    with pytest.raises(ConfigurationError):
        protection.heartbeat_consumer_entry(0)
    with pytest.raises(ConfigurationError):
        drive_protection_parameters(limits, controller_heartbeat_period_ms=0)
