"""The treadmill walker's effort is a person's (issue 8): capped at the peak knee moment of normal
walking, and yielding to an orthosis that does not let the knee follow, so that a stopped or
unpowered orthosis is not loaded beyond the torque trip level and a reset after a stop succeeds."""

from __future__ import annotations

import math

import pytest

from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import (
    WALKER_BODY_MASS_KG,
    WALKER_PEAK_MOMENT_NM_PER_KG,
    WalkerParameters,
    WalkerPatient,
)
from controller.safety.limits import SafetyLimits
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD, ControllerSettings

LIMITS = SafetyLimits.from_settings(ControllerSettings())
STEP_S = 0.005


def _orthosis(walker: WalkerPatient, *, powered: bool) -> SimulatedOrthosis:
    o = SimulatedOrthosis(default_parameters(3), thigh_angle_rad=THIGH_STANDING_RAD)
    if powered:  # the quick stop's end: the velocity loop holds the motor still
        o.set_power_stage(True)
        o.set_target_velocity_rpm(0.0)
    o.step(0.5)
    o.set_patient(walker)
    return o


def test_the_effort_is_capped_at_the_peak_knee_moment_of_walking() -> None:
    p = WalkerParameters()
    assert p.max_torque_nm == pytest.approx(WALKER_PEAK_MOMENT_NM_PER_KG * WALKER_BODY_MASS_KG)
    assert 0.2 <= WALKER_PEAK_MOMENT_NM_PER_KG <= 0.7  # Winter's swing .. stance peaks, N m/kg
    walker = WalkerPatient(p)
    # Far from the profile in both directions, moving fast the wrong way: still capped.
    for t in (0.0, 1.0, 2.0):
        for knee, velocity in ((-0.09, -5.0), (2.0, 5.0)):
            assert abs(walker.torque_nm(t, knee, velocity)) <= p.max_torque_nm + 1e-9


@pytest.mark.parametrize("powered", [True, False], ids=["stopped (motor held)", "unpowered (back-driven)"])
def test_a_stopped_orthosis_is_not_pushed_beyond_the_trip_level(powered: bool) -> None:
    walker = WalkerPatient()
    o = _orthosis(walker, powered=powered)
    worst, low, high = 0.0, math.inf, -math.inf
    for _ in range(round(15.0 / STEP_S)):  # five gait cycles
        o.step(STEP_S)
        worst = max(worst, abs(o.true_spring_torque_nm))
        low, high = min(low, o.true_knee_angle_rad), max(high, o.true_knee_angle_rad)
    print(f"powered={powered}: spring torque up to {worst:.1f} N m, knee [{low:.3f}, {high:.3f}] rad")
    assert worst < LIMITS.measured_torque_trip_nm
    assert walker.effort_fraction < 0.5  # it has yielded
    assert low >= DEVICE_KNEE_MIN_RAD and high <= DEVICE_KNEE_MAX_RAD


def test_the_walker_walks_again_once_the_knee_can_follow() -> None:
    walker = WalkerPatient()
    o = _orthosis(walker, powered=True)
    o.step(6.0)  # two cycles against the held motor
    assert walker.effort_fraction < 0.5
    o.inject_spring_break()  # nothing holds the knee any more
    o.step(6.0)  # the effort comes back over a cycle
    worst = 0.0
    low, high = math.inf, -math.inf
    for _ in range(round(6.0 / STEP_S)):
        o.step(STEP_S)
        worst = max(worst, abs(o.true_knee_angle_rad - walker.intended_angle_rad(o.time_s - 0.5)))
        low, high = min(low, o.true_knee_angle_rad), max(high, o.true_knee_angle_rad)
    assert walker.effort_fraction == 1.0
    assert high - low > 0.9  # the whole profile again (about 1 rad, 60 degrees)
    assert worst < 0.1
