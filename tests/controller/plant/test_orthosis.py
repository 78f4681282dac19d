import dataclasses
import math

import pytest

from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.interface import DrivePhysics
from controller.plant.leg import THIGH_SEATED_RAD, THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import LegParameters, PlantParameters, default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient, WalkerPatient

RPM = 2 * math.pi / 60


class ConstantTorquePatient:
    """A test patient pushing with a constant torque."""

    behaviour = PatientBehaviour.COMPLIANT

    def __init__(self, torque_nm: float) -> None:
        self.torque = torque_nm

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        return self.torque

    def gait_progress(self, t_s: float) -> float | None:
        return None


def test_is_a_drive_physics() -> None:
    physics: DrivePhysics = SimulatedOrthosis()
    physics.set_power_stage(True)
    physics.set_target_velocity_rpm(10.0)
    physics.step(0.005)
    assert isinstance(physics.motor_position_counts, int)
    assert isinstance(physics.output_position_counts, int)


def test_positions_are_quantised_encoder_counts() -> None:
    o = SimulatedOrthosis(patient=CompliantPatient(), knee_angle_rad=1.0)
    assert o.output_position_counts == math.floor(1.0 * 2000 / (2 * math.pi))
    assert o.motor_position_counts == math.floor(150.0 * 4096 / (2 * math.pi))


def test_spring_torque_from_motor_position_with_leg_held() -> None:
    o = SimulatedOrthosis(default_parameters(3), HeldPatient())
    o.set_power_stage(True)
    o.set_target_velocity_rpm(30.0)
    o.step(1.0)
    o.set_target_velocity_rpm(0.0)
    o.step(1.0)
    assert o.true_knee_angle_rad == 0.0  # held: I_H -> infinity
    d = o.motor_angle_rad / 150.0
    assert d > 0.0044
    assert o.true_spring_torque_nm == pytest.approx(106.0 * (d - 0.0044))
    # Motor at rest against the wound spring: the velocity loop holds it with k_t i = tau / N (+ friction).
    assert abs(o.motor_velocity_rad_per_s) < 0.5
    assert o.current_a * 0.0302 * 150 == pytest.approx(o.true_spring_torque_nm, rel=0.6)


def test_speed_limited_to_8200_rpm_and_current_to_peak() -> None:
    o = SimulatedOrthosis(patient=CompliantPatient())
    o.inject_spring_break()  # the motor runs free
    o.set_power_stage(True)
    o.set_target_velocity_rpm(20000.0)
    peak = 0.0
    for _ in range(400):
        o.step(0.005)
        peak = max(peak, abs(o.current_a))
    assert peak == pytest.approx(10.0)
    assert o.motor_velocity_rpm == pytest.approx(8200.0, rel=0.01)


def test_unpowered_motor_gets_no_current() -> None:
    o = SimulatedOrthosis(patient=HeldPatient())
    o.set_target_velocity_rpm(3000.0)
    o.step(0.5)
    assert o.current_a == 0.0
    assert abs(o.motor_velocity_rpm) < 1.0
    # Powered and then switched off, a spinning motor coasts down on its friction alone.
    o.inject_spring_break()
    o.set_power_stage(True)
    o.step(0.5)
    spinning = o.motor_velocity_rad_per_s
    assert spinning > 100.0
    o.set_power_stage(False)
    o.step(0.01)
    assert 0.0 < o.motor_velocity_rad_per_s < spinning


def test_pendulum_conserves_energy_without_damping() -> None:
    leg = LegParameters(passive_damping_nm_s_per_rad=0.0)
    o = SimulatedOrthosis(
        PlantParameters(leg=leg),
        ConstantTorquePatient(0.0),
        knee_angle_rad=THIGH_SEATED_RAD + 0.3,
        thigh_angle_rad=THIGH_SEATED_RAD,
    )
    o.inject_spring_break()
    mgl = leg.mass_kg * leg.gravity_m_per_s2 * leg.com_distance_m

    def energy() -> float:
        phi = THIGH_SEATED_RAD - o.true_knee_angle_rad
        return 0.5 * leg.inertia_kg_m2 * o.true_knee_velocity_rad_per_s**2 - mgl * math.cos(phi)

    e0 = energy()
    crossings = 0
    prev = o.true_knee_angle_rad - THIGH_SEATED_RAD
    for _ in range(1000):
        o.step(0.005)
        now = o.true_knee_angle_rad - THIGH_SEATED_RAD
        crossings += (prev > 0) != (now > 0)
        prev = now
        assert energy() == pytest.approx(e0, abs=0.01 * abs(0.5 * mgl * 0.3**2) + 0.01)
    # Small-angle period 2 pi sqrt(I / m g l) = 1.29 s: 5 s holds about 7.7 half periods.
    period = 2 * math.pi * math.sqrt(leg.inertia_kg_m2 / mgl)
    assert crossings == pytest.approx(2 * 5.0 / period, abs=1.0)


def test_hard_stop_holds_the_knee_near_the_range_end() -> None:
    o = SimulatedOrthosis(
        patient=ConstantTorquePatient(30.0), knee_angle_rad=1.5, thigh_angle_rad=THIGH_STANDING_RAD
    )
    o.inject_spring_break()
    o.step(3.0)
    p = o.params.leg
    assert p.hard_stop_max_rad < o.true_knee_angle_rad < p.hard_stop_max_rad + 0.02
    assert abs(o.true_knee_velocity_rad_per_s) < 0.05
    o.set_patient(ConstantTorquePatient(-30.0))
    o.step(3.0)
    assert p.hard_stop_min_rad - 0.02 < o.true_knee_angle_rad < p.hard_stop_min_rad


def test_compliant_leg_follows_the_spring() -> None:
    o = SimulatedOrthosis(
        patient=CompliantPatient(), knee_angle_rad=THIGH_SEATED_RAD, thigh_angle_rad=THIGH_SEATED_RAD
    )
    o.set_power_stage(True)
    o.set_target_velocity_rpm(200.0)  # winds the spring: the relaxed shank swings up
    o.step(1.0)
    assert o.true_knee_angle_rad > THIGH_SEATED_RAD + 0.1


def test_walker_drives_the_knee_along_the_gait() -> None:
    walker = WalkerPatient()
    o = SimulatedOrthosis(patient=walker, thigh_angle_rad=THIGH_STANDING_RAD)
    o.inject_spring_break()
    worst = 0.0
    for _ in range(1200):  # two 3 s cycles
        o.step(0.005)
        worst = max(worst, abs(o.true_knee_angle_rad - walker.intended_angle_rad(o.time_s)))
    assert worst < 0.1
    assert o.gait_progress == pytest.approx((6.0 / 3.0) % 1.0, abs=1e-6)


def test_fault_injection_and_clear() -> None:
    o = SimulatedOrthosis(default_parameters(1), HeldPatient())
    o.set_power_stage(True)
    o.set_target_velocity_rpm(50.0)
    o.step(0.5)
    assert o.true_spring_torque_nm > 0.0
    o.inject_spring_break()
    o.step(0.01)
    assert o.true_spring_torque_nm == 0.0
    o.set_patient(CompliantPatient())
    o.freeze_output_encoder()
    frozen = o.output_position_counts
    o.knee_angle_rad += 0.5
    assert o.output_position_counts == frozen
    o.jump_output_encoder(100)
    assert o.output_position_counts == frozen + 100
    assert not o.overcurrent
    o.force_overcurrent()
    assert o.overcurrent and o.current_a > 10.0
    o.clear_faults()
    assert not o.overcurrent and not o.spring_broken
    assert o.output_position_counts == math.floor(o.knee_angle_rad * 2000 / (2 * math.pi))


def test_bad_steps_refused() -> None:
    o = SimulatedOrthosis()
    with pytest.raises(ConfigurationError, match="dt_s"):
        o.step(-1.0)
    with pytest.raises(ConfigurationError, match="target velocity"):
        o.set_target_velocity_rpm(float("nan"))


def test_drive_current_limit_configuration() -> None:
    o = SimulatedOrthosis(patient=HeldPatient())
    o.set_current_limit_a(2.0)  # EPOS continuous current limit; output limit twice that
    o.set_power_stage(True)
    o.set_target_velocity_rpm(3000.0)
    o.step(0.2)
    assert o.current_a == pytest.approx(4.0)
    o.set_current_limit_a(50.0)  # capped by the EPOS 24/5 ratings
    assert o.loop.peak_current_a == pytest.approx(10.0)
    assert o.loop.continuous_current_a == pytest.approx(5.0)
    with pytest.raises(ConfigurationError, match="limit_a"):
        o.set_current_limit_a(float("nan"))


def _wind_spring(o: SimulatedOrthosis, rpm: float, seconds: float) -> None:
    o.set_power_stage(True)
    o.set_target_velocity_rpm(rpm)
    o.step(seconds)
    o.set_target_velocity_rpm(0.0)
    o.step(1.0)


def test_resisting_patient_holds_against_the_orthosis_and_fatigue_lets_go() -> None:
    from controller.plant.fatigue import FatiguedPatient, FatigueParameters
    from controller.plant.patient import ResistingParameters, ResistingPatient

    start = THIGH_SEATED_RAD
    resisting = ResistingParameters(intended_angle_rad=start)
    strong = SimulatedOrthosis(
        patient=ResistingPatient(resisting), knee_angle_rad=start, thigh_angle_rad=THIGH_SEATED_RAD
    )
    _wind_spring(strong, 300.0, 0.5)
    assert strong.true_spring_torque_nm > 3.0
    # 300 N m/rad of muscle against a few N m of spring: the knee barely moves (CEP 2015 Fig. 21b).
    assert abs(strong.true_knee_angle_rad - start) < strong.true_spring_torque_nm / 300.0 * 1.2 + 0.005
    relaxed = SimulatedOrthosis(
        patient=CompliantPatient(), knee_angle_rad=start, thigh_angle_rad=THIGH_SEATED_RAD
    )
    _wind_spring(relaxed, 300.0, 0.5)
    # The relaxed shank follows the worm wheel, so the spring carries only its weight.
    assert relaxed.true_knee_angle_rad - start > 3 * (strong.true_knee_angle_rad - start)
    assert strong.true_spring_torque_nm > 4 * relaxed.true_spring_torque_nm
    tired = SimulatedOrthosis(
        patient=FatiguedPatient(ResistingPatient(resisting), FatigueParameters(2.0, floor_fraction=0.1)),
        knee_angle_rad=start,
        thigh_angle_rad=THIGH_SEATED_RAD,
    )
    _wind_spring(tired, 300.0, 0.5)
    early = tired.true_knee_angle_rad - start
    tired.step(10.0)  # five time constants later the muscles give a tenth of their effort
    assert tired.true_knee_angle_rad - start > 1.5 * early
    assert tired.true_spring_torque_nm < 0.6 * strong.true_spring_torque_nm


def test_spastic_catch_brakes_a_fast_swing() -> None:
    from controller.plant.patient import SpasticParameters, SpasticPatient

    def swing(patient: object) -> float:
        o = SimulatedOrthosis(
            patient=patient,  # type: ignore[arg-type]
            knee_angle_rad=THIGH_SEATED_RAD - 1.2,
            thigh_angle_rad=THIGH_SEATED_RAD,
        )
        o.inject_spring_break()  # gravity alone swings the shank down from near extension
        top = 0.0
        for _ in range(200):
            o.step(0.005)
            top = max(top, abs(o.true_knee_velocity_rad_per_s))
        return top

    free = swing(CompliantPatient())
    spastic = swing(SpasticPatient(SpasticParameters(threshold_rad_per_s=1.0)))
    assert free > 2.0
    assert spastic < 0.7 * free
    assert spastic > 1.0  # the catch acts only above the threshold


def test_setpoint_reaches_the_velocity_loop_after_the_configured_delay() -> None:
    from dataclasses import replace

    base = default_parameters(3)
    delayed = SimulatedOrthosis(replace(base, drive=replace(base.drive, setpoint_delay_s=0.012)))
    at_once = SimulatedOrthosis(base)
    for o in (delayed, at_once):
        o.set_power_stage(True)
        o.set_target_velocity_rpm(600.0)
    assert at_once.loop.target_velocity_rad_per_s == pytest.approx(600.0 * RPM)
    delayed.step(0.005)
    delayed.step(0.005)
    assert delayed.loop.target_velocity_rad_per_s == 0.0  # 10 ms in: not yet
    delayed.set_target_velocity_rpm(-300.0)  # queued behind the first
    delayed.step(0.005)  # the first falls due at 12 ms
    assert delayed.loop.target_velocity_rad_per_s == pytest.approx(600.0 * RPM)
    delayed.step(0.01)  # the second at 22 ms
    assert delayed.loop.target_velocity_rad_per_s == pytest.approx(-300.0 * RPM)
    delayed.set_target_velocity_rpm(900.0)
    delayed.set_power_stage(False)  # power off forgets what was still in the drive's queue
    delayed.set_power_stage(True)
    delayed.step(0.05)
    assert delayed.loop.target_velocity_rad_per_s == 0.0


def test_setpoint_delay_is_bounded() -> None:
    from dataclasses import replace

    from controller.plant.parameters import DriveParameters

    with pytest.raises(ConfigurationError, match="setpoint_delay_s"):
        replace(default_parameters(3).drive, setpoint_delay_s=-0.001)
    with pytest.raises(ConfigurationError, match="setpoint_delay_s"):
        DriveParameters(setpoint_delay_s=0.2)


@pytest.mark.parametrize("delay_s", [0.0, 0.003])
def test_apply_target_velocity_is_set_target_velocity_without_the_check(delay_s: float) -> None:
    """The lockstep drive's unchecked set-point path moves the motor exactly as the checked one."""
    params = default_parameters()
    params = PlantParameters(
        spring=params.spring,
        drive=dataclasses.replace(params.drive, setpoint_delay_s=delay_s),
        leg=params.leg,
    )
    states = []
    for checked in (True, False):
        o = SimulatedOrthosis(params, HeldPatient())
        o.set_power_stage(True)
        trace = []
        for k in range(60):
            rpm = 9500.0 if k < 20 else -800.0  # beyond the RE 40's 8200 rpm, then back
            if checked:
                o.set_target_velocity_rpm(rpm)
            else:
                o.apply_target_velocity_rpm(rpm)
            o.step(0.005)
            trace.append((o.motor_angle_rad, o.loop.target_velocity_rad_per_s, o.current_a))
        states.append(trace)
    assert states[0] == states[1]
    assert max(t for _, t, _ in states[0]) == pytest.approx(8200 * RPM)
    with pytest.raises(ConfigurationError, match="must be finite"):
        SimulatedOrthosis(params).set_target_velocity_rpm(math.inf)


def test_overcurrent_above_the_limit() -> None:
    o = SimulatedOrthosis()
    assert o.overcurrent_limit_a == pytest.approx(1.05 * o.params.drive.peak_current_a)
    assert not o.overcurrent
    o.force_overcurrent()
    assert o.overcurrent
