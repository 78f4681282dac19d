import math

import pytest

from controller.errors import ConfigurationError
from controller.plant.leg import THIGH_SEATED_RAD, THIGH_STANDING_RAD, Leg
from controller.plant.parameters import LegParameters


def test_gravity_seated_and_standing() -> None:
    p = LegParameters()
    mgl = p.mass_kg * p.gravity_m_per_s2 * p.com_distance_m
    seated = Leg(p, thigh_angle_rad=THIGH_SEATED_RAD)
    # Seated, knee extended: the shank is horizontal, gravity flexes the knee with the full m g l.
    assert seated.gravity_torque_nm(0.0) == pytest.approx(mgl)
    assert seated.gravity_torque_nm(math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    assert seated.gravity_rest_angle_rad() == pytest.approx(math.pi / 2)
    standing = Leg(p, thigh_angle_rad=THIGH_STANDING_RAD)
    # Standing with the knee flexed, gravity extends it (Kong 2009 eq. 5: -m g l sin theta).
    assert standing.gravity_torque_nm(0.5) == pytest.approx(-mgl * math.sin(0.5))


def test_gravity_stiffness_matches_winter_anthropometry() -> None:
    # 4.27 kg x 9.81 x 0.26 m: about 10.9 N m/rad near the hanging position.
    assert LegParameters().gravity_stiffness_nm_per_rad == pytest.approx(10.9, abs=0.05)


def test_hard_stops_push_back_inside_the_range() -> None:
    p = LegParameters()
    leg = Leg(p)
    push = 0.01 * p.hard_stop_stiffness_nm_per_rad  # 0.01 rad into a stop
    assert push > 100.0  # a metal end stop, not a soft one (test_hard_stops_hold_every_patient.py)
    assert leg.hard_stop_torque_nm(1.0, 0.0) == 0.0
    assert leg.hard_stop_torque_nm(p.hard_stop_max_rad + 0.01, 0.0) == pytest.approx(-push)
    assert leg.hard_stop_torque_nm(p.hard_stop_min_rad - 0.01, 0.0) == pytest.approx(push)
    # Damped only while moving into the stop: leaving it, the stop does not pull.
    into = leg.hard_stop_torque_nm(p.hard_stop_max_rad + 0.01, 1.0)
    out = leg.hard_stop_torque_nm(p.hard_stop_max_rad + 0.01, -1.0)
    assert into < -push
    assert out == pytest.approx(-push)


def test_bad_leg_refused() -> None:
    with pytest.raises(ConfigurationError, match="inertia_kg_m2"):
        LegParameters(inertia_kg_m2=0.0)
    with pytest.raises(ConfigurationError, match="hard_stop_min_rad"):
        LegParameters(hard_stop_min_rad=1.0, hard_stop_max_rad=0.5)
    with pytest.raises(ConfigurationError, match="thigh_angle_rad"):
        Leg(LegParameters(), thigh_angle_rad=float("inf"))
