"""The pure clamps: torque limit, outward torque at the range limits, motor velocity limit."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.safety import LimitFlag, PatientLimits, SafetyLimits, clamp_motor_velocity, clamp_torque
from controller.settings import ControllerSettings

LIMITS = SafetyLimits.from_settings(
    ControllerSettings(torque_limit_nm=12.0),
    PatientLimits(torque_limit_nm=8.0, knee_min_rad=0.1, knee_max_rad=1.4),
)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
WIDE_FLOAT = st.one_of(ANY_FLOAT, st.floats(-1e300, 1e300), st.floats(-20.0, 20.0))


def test_torque_clipped_to_the_patient_limit():
    assert clamp_torque(20.0, 0.7, LIMITS) == (8.0, LimitFlag.TORQUE)
    assert clamp_torque(-1e12, 0.7, LIMITS) == (-8.0, LimitFlag.TORQUE)
    assert clamp_torque(3.0, 0.7, LIMITS) == (3.0, LimitFlag.NONE)


@pytest.mark.parametrize("knee", [1.4, 1.45, 2.0, 10.0])
def test_flexing_torque_zero_at_and_beyond_the_upper_limit(knee):
    torque, flags = clamp_torque(5.0, knee, LIMITS)
    assert torque == 0.0 and flags & LimitFlag.KNEE_MAX
    assert clamp_torque(-5.0, knee, LIMITS) == (-5.0, LimitFlag.NONE)  # inward is untouched


@pytest.mark.parametrize("knee", [0.1, 0.05, -0.09, -10.0])
def test_extending_torque_zero_at_and_beyond_the_lower_limit(knee):
    torque, flags = clamp_torque(-5.0, knee, LIMITS)
    assert torque == 0.0 and flags & LimitFlag.KNEE_MIN
    assert clamp_torque(5.0, knee, LIMITS) == (5.0, LimitFlag.NONE)


def test_outward_torque_tapers_over_the_last_part_of_the_range():
    taper = LIMITS.range_taper_rad
    half, _ = clamp_torque(6.0, 1.4 - taper / 2, LIMITS)
    assert half == pytest.approx(3.0)
    full, flags = clamp_torque(6.0, 1.4 - taper, LIMITS)
    assert (full, flags) == (6.0, LimitFlag.NONE)
    quarter, _ = clamp_torque(-8.0, 0.1 + taper / 4, LIMITS)
    assert quarter == pytest.approx(-2.0)


def test_non_finite_gives_zero():
    for desired, knee in [(math.nan, 0.5), (math.inf, 0.5), (1.0, math.nan), (-1.0, -math.inf)]:
        assert clamp_torque(desired, knee, LIMITS) == (0.0, LimitFlag.NON_FINITE)
    assert clamp_motor_velocity(math.nan, LIMITS) == (0.0, LimitFlag.NON_FINITE)


def test_motor_velocity_clipped():
    limit = LIMITS.motor_velocity_limit_rad_per_s
    assert clamp_motor_velocity(1e9, LIMITS) == (limit, LimitFlag.MOTOR_VELOCITY)
    assert clamp_motor_velocity(-1e9, LIMITS) == (-limit, LimitFlag.MOTOR_VELOCITY)
    assert clamp_motor_velocity(123.0, LIMITS) == (123.0, LimitFlag.NONE)


@settings(database=None)
@given(desired=WIDE_FLOAT, knee=WIDE_FLOAT)
def test_torque_clamp_property(desired, knee):
    torque, _ = clamp_torque(desired, knee, LIMITS)
    assert math.isfinite(torque)
    assert abs(torque) <= LIMITS.torque_limit_nm
    if torque != 0.0:
        assert math.copysign(1.0, torque) == math.copysign(1.0, desired)
        assert abs(torque) <= abs(desired)
    if knee >= LIMITS.knee_max_rad:
        assert torque <= 0.0
    if knee <= LIMITS.knee_min_rad:
        assert torque >= 0.0


@settings(database=None)
@given(command=WIDE_FLOAT)
def test_velocity_clamp_property(command):
    rpm, _ = clamp_motor_velocity(command, LIMITS)
    assert math.isfinite(rpm) and abs(rpm) <= LIMITS.motor_velocity_limit_rad_per_s
