"""A spring that engages with the knee far from its reference takes theta_d there from the knee
(controller/control/engagement.py): on the chain against the simulated orthosis, and the blend alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.control.chain import ControlChain, TickOutput
from controller.control.engagement import ENGAGEMENT_SPEED_RAD_PER_S, ENGAGEMENT_TOLERANCE_RAD, Engagement
from controller.control.gait_reference import GaitReference
from controller.control.impedance import ImpedanceParameters
from controller.control.schedule import PhaseSpec, StiffnessSchedule
from controller.control.torque import make_torque_controller
from controller.errors import ConfigurationError
from controller.modes import ControlMode, TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient, Patient
from controller.sim.chain_rig import LockstepRig

from .plant_rig import sensing

RATE = 200.0
DT = 1 / RATE
#: The assessed schedule of the console's browser test: CEP 2015's stance spring, 90 N m/rad.
SCHEDULE = StiffnessSchedule((PhaseSpec(0.0, 60.0, 90.0, 0.0), PhaseSpec(60.0, 100.0, 25.0, 0.0)))


def _session(knee_rad: float, patient: Patient, speed: float | None, seconds: float) -> list[TickOutput]:
    """A variable-impedance session enabled with the knee at `knee_rad` (trajectory timing)."""
    orthosis = SimulatedOrthosis(default_parameters(3), patient, knee_angle_rad=knee_rad)
    orthosis.set_thigh_angle(knee_rad)  # the shank hangs there: gravity does not move it
    chain = ControlChain(
        sensing(RATE),
        make_torque_controller(TorqueControllerKind.HINF, DT, stiffness_nm_per_rad=105.0),
        reference=GaitReference(),
        schedule=SCHEDULE,
        engagement_speed_rad_per_s=speed,
    )
    rig = LockstepRig(orthosis, chain)
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    rig.drive_with_chain()
    return [rig.step() for _ in range(round(seconds / DT))]


def test_a_knee_far_from_the_reference_engages_from_where_it_is() -> None:
    knee = math.radians(95.0)  # a seated knee, 90 deg from heel strike's 5 deg
    held = _session(knee, HeldPatient(), ENGAGEMENT_SPEED_RAD_PER_S, 4.0)
    gap = abs(GaitReference().angle_rad(0.0) - knee)
    span_s = gap / ENGAGEMENT_SPEED_RAD_PER_S
    first = held[0]
    assert abs(first.reference_angle_rad - first.knee_angle_rad) < 1e-3
    assert abs(first.unlimited_desired_torque_nm) < 0.2  # not the 90 N m/rad x 1.5 rad of a step in
    theta_d = np.array([o.reference_angle_rad for o in held])
    knee_seen = np.array([o.knee_angle_rad for o in held])
    # The same session without the blend: theta_d the schedule's own from the first tick.
    stepped = _session(knee, HeldPatient(), None, 4.0)
    own = np.array([o.reference_angle_rad for o in stepped])
    blended = np.flatnonzero(theta_d != own)
    # The blend lasts about the gap at the engagement speed (the gap shrinks as the reference swings
    # towards the knee), then theta_d is the schedule's own.
    assert 0.6 * span_s < (blended[-1] + 1) * DT <= span_s + DT, ((blended[-1] + 1) * DT, span_s)
    assert np.all(theta_d[blended[-1] + 1 :] == own[blended[-1] + 1 :])
    assert np.all(np.abs(theta_d - knee_seen)[: round(0.5 / DT)] < 0.25)
    # Without the blend the spring steps in at the gait's heel strike, 1.5 rad from the knee.
    assert abs(stepped[0].reference_angle_rad - stepped[0].knee_angle_rad) > 1.4


def test_a_relaxed_knee_is_brought_into_the_gait_without_being_dragged_at_the_limit() -> None:
    knee = math.radians(95.0)
    engaged = _session(knee, CompliantPatient(), ENGAGEMENT_SPEED_RAD_PER_S, 4.0)
    stepped = _session(knee, CompliantPatient(), None, 4.0)
    ask = [
        max(abs(o.unlimited_desired_torque_nm) for o in run[: round(2.0 / DT)]) for run in (engaged, stepped)
    ]
    print(
        f"\nlargest spring torque asked in the first 2 s: {ask[0]:.1f} N m engaged, "
        f"{ask[1]:.1f} N m stepped in"
    )
    assert ask[1] > 50.0 and ask[0] < ask[1] / 4.0
    # Both end up on the schedule's reference.
    assert engaged[-1].reference_angle_rad == pytest.approx(stepped[-1].reference_angle_rad, abs=1e-9)


def test_a_knee_at_the_reference_engages_at_once_as_without_the_blend() -> None:
    knee = GaitReference().angle_rad(0.0) + 0.5 * ENGAGEMENT_TOLERANCE_RAD
    with_blend = _session(knee, CompliantPatient(), ENGAGEMENT_SPEED_RAD_PER_S, 1.0)
    without = _session(knee, CompliantPatient(), None, 1.0)
    assert [o.desired_torque_nm for o in with_blend] == [o.desired_torque_nm for o in without]


def test_every_engagement_blends_a_change_into_a_fixed_spring_too() -> None:
    orthosis = SimulatedOrthosis(default_parameters(3), HeldPatient(), knee_angle_rad=0.3)
    chain = ControlChain(
        sensing(RATE), make_torque_controller(TorqueControllerKind.HINF, DT, stiffness_nm_per_rad=105.0)
    )
    rig = LockstepRig(orthosis, chain)
    chain.set_mode(
        ControlMode.FIXED_IMPEDANCE, impedance=ImpedanceParameters(20.0, 0.0), equilibrium_angle_rad=1.3
    )
    rig.drive_with_chain()
    outs = [rig.step() for _ in range(round(2.5 / DT))]
    assert outs[0].reference_angle_rad == outs[0].knee_angle_rad
    assert outs[-1].reference_angle_rad == 1.3  # 1 rad at 0.6 rad/s: there after 1.7 s
    assert chain.engagement_remaining_s == 0.0


def test_the_blend_moves_theta_d_at_a_bounded_speed_whatever_the_reference_does() -> None:
    e = Engagement()
    e.arm()
    assert e.active
    knee = 1.5
    theta, _ = e.blend(0.1, 0.0, knee, DT)
    assert theta == knee
    remaining = e.remaining_s
    assert remaining == pytest.approx(1.4 / ENGAGEMENT_SPEED_RAD_PER_S)
    seen = [theta]
    for k in range(1, 2000):
        reference = 0.1 if k < 300 else 0.9  # a re-anchored gait estimate jumps mid-blend
        theta, velocity = e.blend(reference, 0.0, knee, DT)
        seen.append(theta)
        if not e.active:
            break
    steps = np.abs(np.diff(seen))
    jump = 300
    assert np.max(np.delete(steps, jump - 1)) <= 1.5 * ENGAGEMENT_SPEED_RAD_PER_S * DT + 1e-12
    assert theta == 0.9 and velocity == 0.0 and e.remaining_s == 0.0
    with pytest.raises(ConfigurationError):
        Engagement(0.0)
    off = Engagement(None)
    off.arm()
    assert not off.active and off.blend(0.1, 0.2, knee, DT) == (0.1, 0.2)


def test_a_blend_cut_short_says_no_time_is_left_and_the_next_spring_engages_anew() -> None:
    e = Engagement()
    e.arm()
    e.blend(0.1, 0.0, 1.5, DT)
    e.blend(0.1, 0.0, 1.5, DT)
    assert e.remaining_s > 1.0
    e.interrupt()  # a stop, a fault, a mode without a spring
    assert e.remaining_s == 0.0 and not e.active
    e.arm()
    theta, _ = e.blend(0.1, 0.0, 1.2, DT)
    assert theta == 1.2 and e.remaining_s == pytest.approx(1.1 / ENGAGEMENT_SPEED_RAD_PER_S)


def test_position_hold_holds_where_the_knee_is_at_the_enable() -> None:
    # The leg moves while the drive is off (a compliant stop); the resume holds it where it now is.
    orthosis = SimulatedOrthosis(default_parameters(3), HeldPatient(), knee_angle_rad=0.3)
    chain = ControlChain(
        sensing(RATE), make_torque_controller(TorqueControllerKind.HINF, DT, stiffness_nm_per_rad=105.0)
    )
    rig = LockstepRig(orthosis, chain)
    chain.set_mode(ControlMode.POSITION_HOLD)
    rig.drive_with_chain()
    outs = [rig.step() for _ in range(10)]
    held_at = outs[-1].reference_angle_rad
    assert held_at == pytest.approx(0.3, abs=1e-2)
    chain.disable()
    orthosis.knee_angle_rad = 0.8
    for _ in range(10):
        rig.step()
    chain.enable()
    outs = [rig.step() for _ in range(10)]
    assert outs[-1].reference_angle_rad == pytest.approx(0.8, abs=1e-2), (held_at, outs[-1])
