import math

import numpy as np
import pytest

from controller.contract.motion import (
    AngleChirpMotion,
    VelocityStrokeMotion,
    motion_from_wire,
    motion_to_wire,
)
from controller.control.gait_reference import GaitReference
from controller.errors import ConfigurationError
from controller.identify.signals import ChirpSpec
from controller.modes import PatientBehaviour
from controller.plant.fatigue import FatiguedPatient, FatigueParameters
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import (
    CompliantParameters,
    FatiguingParameters,
    HeldPatient,
    ResistingParameters,
    ResistingPatient,
    SpasticParameters,
    WalkerParameters,
    WalkerPatient,
    imposed_motion_patient,
    make_patient,
    patient_parameters,
)
from controller.plant.stand_up import STAND_UP_S, sit_to_stand


def test_every_behaviour_has_a_model() -> None:
    for b in PatientBehaviour:
        p = make_patient(b)
        assert p.behaviour is b
        assert math.isfinite(p.torque_nm(1.0, 0.3, 0.2))


def test_held_constrains_and_others_do_not() -> None:
    assert make_patient(PatientBehaviour.HELD).constrains_leg
    for b in PatientBehaviour:
        if b is not PatientBehaviour.HELD:
            assert not make_patient(b).constrains_leg


def test_compliant_puts_no_torque_by_default() -> None:
    p = make_patient(PatientBehaviour.COMPLIANT)
    assert p.torque_nm(3.0, 1.2, -2.0) == 0.0
    toned = make_patient(PatientBehaviour.COMPLIANT, CompliantParameters(tone_stiffness_nm_per_rad=5.0))
    assert toned.torque_nm(0.0, 0.2, 0.0) == pytest.approx(-1.0)


def test_resisting_pushes_back_towards_its_own_angle_and_is_capped() -> None:
    p = make_patient(PatientBehaviour.RESISTING, ResistingParameters(intended_angle_rad=0.2))
    assert p.torque_nm(0.0, 0.3, 0.0) == pytest.approx(-30.0)
    assert p.torque_nm(0.0, 0.1, 0.0) == pytest.approx(30.0)
    assert p.torque_nm(0.0, 1.5, 0.0) == pytest.approx(-40.0)  # max_torque_nm
    assert p.torque_nm(0.0, 0.2, 1.0) == pytest.approx(-8.0)  # damping


def test_walker_targets_the_gait_profile() -> None:
    gait = GaitReference(cycle_time_s=2.0)
    p = make_patient(PatientBehaviour.WALKER, WalkerParameters(gait=gait))
    for t in (0.0, 0.5, 1.3):
        progress, angle, velocity = gait.at_time(t)
        assert p.gait_progress(t) == pytest.approx(progress)
        # On the profile the walker puts no corrective torque.
        assert p.torque_nm(t, angle, velocity) == pytest.approx(0.0, abs=1e-9)
        assert p.torque_nm(t, angle + 0.1, velocity) < 0.0


def test_spastic_catch_only_above_threshold_and_rises_sharply() -> None:
    params = SpasticParameters(threshold_rad_per_s=1.0, gain_nm_s_per_rad=15.0, max_torque_nm=25.0)
    p = make_patient(PatientBehaviour.SPASTIC, params)
    assert p.torque_nm(0.0, 0.5, 0.9) == 0.0
    assert p.torque_nm(0.0, 0.5, -0.9) == 0.0
    t12 = p.torque_nm(0.0, 0.5, 1.2)
    t16 = p.torque_nm(0.0, 0.5, 1.6)
    assert t12 < 0.0 and t16 < t12
    assert abs(t16) / abs(t12) > (0.6 / 0.2)  # faster than linear in the excess speed
    assert p.torque_nm(0.0, 0.5, 10.0) == pytest.approx(-25.0)
    assert p.torque_nm(0.0, 0.5, -10.0) == pytest.approx(25.0)


def test_fatigue_fades_effort_with_time_constant() -> None:
    p = FatiguedPatient(ResistingPatient(), FatigueParameters(time_constant_s=120.0, floor_fraction=0.25))
    fresh = p.torque_nm(0.0, 0.1, 0.0)
    later = p.torque_nm(120.0, 0.1, 0.0)
    tired = p.torque_nm(3600.0, 0.1, 0.0)
    assert later / fresh == pytest.approx(0.25 + 0.75 * math.exp(-1.0))
    assert tired / fresh == pytest.approx(0.25, abs=1e-6)


def test_the_fatiguing_patient_is_a_walker_who_tires() -> None:
    values = {"cycle_time_s": 2.5, "time_constant_s": 30.0, "floor_fraction": 0.2}
    params = patient_parameters(PatientBehaviour.FATIGUING, values)
    assert params == FatiguingParameters(
        WalkerParameters(gait=GaitReference(cycle_time_s=2.5)), FatigueParameters(30.0, 0.2)
    )
    tiring, fresh = make_patient(PatientBehaviour.FATIGUING, params), WalkerPatient(params.walker)
    assert tiring.gait_progress(1.0) == fresh.gait_progress(1.0)  # it walks the walker's gait
    for t_s in (0.0, 30.0, 300.0):  # the same knee, the walker's effort times its strength
        expected = 0.2 + 0.8 * math.exp(-t_s / 30.0)
        assert tiring.torque_nm(t_s, 0.1, 0.0) == pytest.approx(expected * fresh.torque_nm(t_s, 0.1, 0.0))
    with pytest.raises(ConfigurationError, match="floor_fraction"):
        patient_parameters(PatientBehaviour.FATIGUING, {"floor_fraction": 1.5})
    with pytest.raises(ConfigurationError, match="not a parameter"):
        patient_parameters(PatientBehaviour.FATIGUING, {"intended_angle_rad": 0.2})


def test_wrong_parameters_for_behaviour_refused() -> None:
    with pytest.raises(ConfigurationError, match="SpasticParameters"):
        make_patient(PatientBehaviour.SPASTIC, ResistingParameters())
    with pytest.raises(ConfigurationError, match="stiffness_nm_per_rad"):
        ResistingParameters(stiffness_nm_per_rad=-1.0)
    with pytest.raises(ConfigurationError, match="threshold_rad_per_s"):
        SpasticParameters(threshold_rad_per_s=float("nan"))


def test_patient_parameters_from_plain_numbers() -> None:
    from controller.errors import ConfigurationError
    from controller.modes import PatientBehaviour
    from controller.plant.patient import ResistingParameters, WalkerParameters, patient_parameters

    resisting = patient_parameters(PatientBehaviour.RESISTING, {"stiffness_nm_per_rad": 30.0})
    assert isinstance(resisting, ResistingParameters) and resisting.stiffness_nm_per_rad == 30.0
    walker = patient_parameters(PatientBehaviour.WALKER, {"cycle_time_s": 2.2})
    assert isinstance(walker, WalkerParameters) and walker.gait.cycle_time_s == 2.2
    for bad in ({"stiffnes": 1.0}, {"stiffness_nm_per_rad": float("nan")}, {"stiffness_nm_per_rad": "1"}):
        try:
            patient_parameters(PatientBehaviour.RESISTING, bad)  # type: ignore[arg-type]
        except ConfigurationError:
            continue
        raise AssertionError(f"{bad} was accepted")


# -- imposed motion -------------------------------------------------------------------------------


def test_angle_chirp_is_the_torque_chirp_in_angle_and_its_velocity_is_the_derivative() -> None:
    motion = AngleChirpMotion(centre_rad=0.5, amplitude_rad=0.05, stop_hz=8.0, sweep_s=6.0, repetitions=2)
    rate = 200.0
    x = ChirpSpec(amplitude=1.0, stop_hz=8.0, sweep_s=6.0, repetitions=2).samples(rate)
    angles = np.array([motion.at(k / rate)[0] for k in range(x.size)])
    assert np.max(np.abs((angles - 0.5) / 0.05 - x)) < 1e-9
    h = 1e-6
    for t in (0.3, 2.9, 3.1, 5.5, 7.7):  # both halves of both sweeps
        numeric = (motion.at(t + h)[0] - motion.at(t - h)[0]) / (2 * h)
        assert motion.at(t)[1] == pytest.approx(numeric, rel=1e-5, abs=1e-6)
    assert motion.at(-1.0) == (0.5, 0.0) and motion.at(motion.duration_s) == (0.5, 0.0)
    sine = AngleChirpMotion(start_hz=1.0, stop_hz=1.0, sweep_s=2.0, repetitions=1)
    assert sine.at(0.25)[0] == pytest.approx(sine.centre_rad + sine.amplitude_rad)  # a 1 Hz sine


def test_velocity_strokes_cruise_at_each_speed_both_ways_and_are_continuous() -> None:
    motion = VelocityStrokeMotion(speeds_rad_per_s=(0.5, 2.0), low_angle_rad=0.2, high_angle_rad=1.0)
    strokes = motion.strokes()
    assert [s.velocity_rad_per_s for s in strokes] == [0.5, -0.5, 2.0, -2.0]
    for s in strokes:
        mid = s.start_s + s.ramp_s + s.cruise_s / 2
        assert motion.at(mid)[1] == pytest.approx(s.velocity_rad_per_s)
        end_angle = motion.at(s.start_s + s.duration_s - 1e-9)[0]
        assert end_angle == pytest.approx(1.0 if s.velocity_rad_per_s > 0 else 0.2, abs=1e-6)
    t = np.arange(0.0, motion.duration_s, 1e-3)
    angle = np.array([motion.at(float(v))[0] for v in t])
    assert np.max(np.abs(np.diff(angle))) < 2.0 * 1e-3 * 1.01  # no jumps: at most the top speed
    assert motion.at(motion.duration_s + 1.0) == (0.2, 0.0)


def test_motions_travel_as_plain_values_and_bad_ones_are_refused_by_name() -> None:
    for motion in (AngleChirpMotion(sweep_s=6.0), VelocityStrokeMotion(speeds_rad_per_s=(0.5, 1.0))):
        wire = motion_to_wire(motion)
        assert all(isinstance(v, str | int | float | list) for v in wire.values())
        assert motion_from_wire(wire) == motion
    with pytest.raises(ConfigurationError, match="kind"):
        motion_from_wire({"kind": "sine_of_torque"})
    with pytest.raises(ConfigurationError, match="speed_rad_per_s"):
        motion_from_wire({"kind": "velocity_strokes", "speed_rad_per_s": [1.0]})
    with pytest.raises(ConfigurationError, match="amplitude_rad"):
        motion_from_wire({"kind": "angle_chirp", "amplitude_rad": float("nan")})
    with pytest.raises(ConfigurationError, match="speeds_rad_per_s"):
        motion_from_wire({"kind": "velocity_strokes", "speeds_rad_per_s": [9.0]})
    with pytest.raises(ConfigurationError, match="repetitions"):
        motion_from_wire({"kind": "angle_chirp", "repetitions": 1.5})
    with pytest.raises(ConfigurationError, match="knee must stay"):
        AngleChirpMotion(centre_rad=0.1, amplitude_rad=0.2)


def test_imposing_drive_approaches_from_where_the_knee_is_then_follows_the_motion() -> None:
    motion = VelocityStrokeMotion(speeds_rad_per_s=(1.0,), approach_s=2.0)
    patient = imposed_motion_patient(motion)
    assert patient.engages_at_once and not patient.constrains_leg
    assert patient.target(0.0, 0.9) == (0.9, 0.0)  # starts where the knee is
    assert patient.target(1.0, 0.0)[0] == pytest.approx((0.9 + motion.low_angle_rad) / 2)
    assert patient.target(2.5, 0.0) == motion.at(0.5)
    # A stiff PD on the profile: pulls towards it, damps the velocity error.
    angle, velocity = patient.target(2.5, 0.0)
    assert patient.torque_nm(2.5, angle - 0.01, velocity) == pytest.approx(30.0)
    assert patient.torque_nm(2.5, angle, velocity + 0.1) == pytest.approx(-5.0)


def test_the_orthosis_follows_an_imposed_motion_without_a_fade_in() -> None:
    orthosis = SimulatedOrthosis(default_parameters(3), HeldPatient(), knee_angle_rad=0.0)
    motion = AngleChirpMotion(centre_rad=0.6, amplitude_rad=0.05, stop_hz=2.0, sweep_s=4.0, repetitions=1)
    orthosis.set_patient(imposed_motion_patient(motion))
    plan = imposed_motion_patient(motion)  # the same drive's plan, from the same knee angle (0)
    worst = 0.0
    dt = 0.005
    for k in range(round((motion.approach_s + motion.duration_s) / dt)):
        orthosis.step(dt)
        worst = max(worst, abs(orthosis.true_knee_angle_rad - plan.target((k + 1) * dt, 0.0)[0]))
    # The seated shank's weight (about 9 N m at full extension) on a 3000 N m/rad drive: mrad. A
    # drive that faded in like a person would let the shank drop first (0.07 rad when tried).
    assert worst < 0.01, worst


def test_a_seated_walker_stands_up_before_its_first_step() -> None:
    walker = make_patient(PatientBehaviour.WALKER, sit_to_stand(PatientBehaviour.WALKER, None))
    assert isinstance(walker, WalkerPatient)
    gait = walker.params.gait
    seated_knee = 1.4
    # Its intent: from the knee it finds to the gait's heel strike over STAND_UP_S, smoothly.
    assert walker.intended(0.0, seated_knee) == (seated_knee, 0.0)
    halfway, speed = walker.intended(STAND_UP_S / 2.0, 0.3)  # the start is kept, not the knee now
    assert halfway == pytest.approx((seated_knee + gait.angle_rad(0.0)) / 2.0) and speed < 0.0
    assert walker.gait_progress(STAND_UP_S - 0.01) is None
    # Then it walks its gait from heel strike.
    assert walker.intended(STAND_UP_S + 0.3, 0.0) == pytest.approx(
        gait.angle_and_velocity(0.3 / gait.cycle_time_s)
    )
    assert walker.gait_progress(STAND_UP_S + 0.3) == pytest.approx(0.3 / gait.cycle_time_s)
    tiring = sit_to_stand(PatientBehaviour.FATIGUING, None)
    assert isinstance(tiring, FatiguingParameters) and tiring.walker.stand_up_s == STAND_UP_S
    with pytest.raises(ConfigurationError):
        sit_to_stand(PatientBehaviour.HELD, None)


def test_the_thigh_turns_upright_over_the_stand_up() -> None:
    orthosis = SimulatedOrthosis(default_parameters(3), knee_angle_rad=1.4)
    orthosis.set_thigh_angle(0.0, over_s=STAND_UP_S)
    angles = []
    for _ in range(round((STAND_UP_S + 0.1) / 0.005)):
        orthosis.step(0.005)
        angles.append(orthosis.thigh_angle_rad)
    assert angles[0] == pytest.approx(math.pi / 2, abs=1e-3) and angles[-1] == 0.0
    assert np.all(np.diff(angles) <= 0.0)
    assert np.max(np.abs(np.diff(angles))) < 1.6 * (math.pi / 2) / STAND_UP_S * 0.005
    with pytest.raises(ConfigurationError):
        orthosis.set_thigh_angle(0.0, over_s=-1.0)
