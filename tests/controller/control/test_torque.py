import math

import numpy as np
import pytest

from controller.control.design_check import LoopPlant, check_torque_controller, require_enable_allowed
from controller.control.published import PUBLISHED_K, RPM_PER_RAD_PER_S, actuator_model
from controller.control.torque import (
    MOTOR_MAX_SPEED_RAD_PER_S,
    DobDesign,
    DobTorqueController,
    HinfSource,
    HinfTorqueController,
    PiGains,
    TorqueController,
    VelocityCommandScaling,
    make_torque_controller,
    switch_bumpless,
)
from controller.control.torque_signals import StepTorque
from controller.errors import CommandRejected, ConfigurationError, DeviceError
from controller.modes import ControlMode, TorqueControllerKind

from .plant_rig import chain_rig, move_knee, run

DT = 0.005


def run_step(controller: TorqueController, torque_nm: float = 2.0, seconds: float = 1.5) -> list[float]:
    """The true spring torque of the simulated orthosis, knee held, for a torque step through the chain."""
    chain, rig = chain_rig(controller)
    chain.enable()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=StepTorque(torque_nm))
    out = []
    for _ in range(round(seconds / DT)):
        run(rig, DT)
        out.append(rig.orthosis.true_spring_torque_nm)
    return out


def test_scaling_factors() -> None:
    assert VelocityCommandScaling.PHYSICAL.rad_per_s_per_unit == 1.0
    assert VelocityCommandScaling.NUMERIC_RPM.rad_per_s_per_unit == pytest.approx(2 * math.pi / 60)


def test_hinf_published_matches_k_numerator_scaling() -> None:
    # The output is rad/s either way: the published K's number as rad/s, or as rpm.
    phys = HinfTorqueController(DT, scaling=VelocityCommandScaling.PHYSICAL)
    num = HinfTorqueController(DT, scaling=VelocityCommandScaling.NUMERIC_RPM)
    assert phys.feedback_model().dc_gain() == pytest.approx(
        PUBLISHED_K.num[-1] / PUBLISHED_K.den[-1], rel=1e-9
    )
    assert num.feedback_model().dc_gain() == pytest.approx(
        PUBLISHED_K.num[-1] / PUBLISHED_K.den[-1] / RPM_PER_RAD_PER_S, rel=1e-9
    )
    # The tick's output agrees with the model's, the published number sent as rpm.
    assert num.update(1.0, 0.0, DT) == pytest.approx(phys.update(1.0, 0.0, DT) / RPM_PER_RAD_PER_S, rel=1e-12)
    assert phys.kind is TorqueControllerKind.HINF


@pytest.mark.parametrize("kind", list(TorqueControllerKind))
def test_every_default_controller_passes_the_200hz_design_check_and_tracks_a_step(
    kind: TorqueControllerKind,
) -> None:
    c = make_torque_controller(kind, DT, spring_number=3, stiffness_nm_per_rad=105.0)
    check = check_torque_controller(c, LoopPlant(actuator_model(3), 15.0), delay_samples=1)
    require_enable_allowed(check, min_gm_db=6.0, min_pm_deg=30.0)
    torque = run_step(c)
    # Settles on the eq. 14 simulation (ideal plant, encoder quantisation, one sample of delay).
    assert np.mean(torque[-40:]) == pytest.approx(2.0, abs=0.1)
    assert max(torque) < 3.0  # no wild overshoot


def test_synthesised_hinf_tracks_too() -> None:
    c = HinfTorqueController(DT, source=HinfSource.SYNTHESISED, spring_number=3)
    torque = run_step(c)
    assert np.mean(torque[-40:]) == pytest.approx(2.0, abs=0.1)


def test_pi_gains_for_crossover() -> None:
    g = PiGains.for_crossover(105.0, crossover_hz=5.0)
    # |L(j wc)| ~ kp k_s/(N wc) in rad/s units = 1
    assert g.kp_rad_per_s_per_nm * 105.0 / (150.0 * 2 * math.pi * 5.0) == pytest.approx(1.0)
    with pytest.raises(ConfigurationError, match="kp_rad_per_s_per_nm"):
        PiGains(math.inf, 1.0)


def test_dob_design_is_lq_optimal_and_q_follows_loop_rate() -> None:
    d = DobDesign(stiffness_nm_per_rad=105.0)
    kp, kd = d.lq_pd_gains()
    # Q = diag(1, 0), R = r: kp = 1/sqrt(r) for this double-integrator-with-lag structure.
    assert kp == pytest.approx(1 / math.sqrt(d.lq_r), rel=1e-6)
    assert kd > 0.0
    assert DobDesign.for_loop_rate(105.0, 1000.0).q_cutoff_hz == 20.0  # Kong 2009
    assert DobDesign.for_loop_rate(105.0, 200.0).q_cutoff_hz == 8.0
    c = DobTorqueController(0.001, DobDesign(stiffness_nm_per_rad=105.0))
    # The DOB's 1/(1 - Q) gives integral action: infinite DC gain of the feedback path.
    assert math.isinf(c.feedback_model().dc_gain())
    assert c.reference_model().order > c.feedback_model().order


def test_dob_at_1khz_rejects_knee_motion_better_than_pi() -> None:
    # Zero desired torque while the knee swings 0.3 rad at 0.8 Hz (zero-torque walking, CEP 2015
    # Fig. 18 / Kong 2009), with Kong's 20 Hz Q-filter at 1 kHz. Measured rms resistive torque:
    # DOB 1.53 N m, PI 1.93 N m on the simulated orthosis (the spring sees k_s x 0.3 rad = 31 N m of
    # disturbance).
    dt = 0.001
    rms = {}
    for kind in (TorqueControllerKind.PI, TorqueControllerKind.DOB):
        c = make_torque_controller(kind, dt, stiffness_nm_per_rad=105.0)
        chain, rig = chain_rig(c)
        chain.enable()
        chain.set_mode(ControlMode.TRANSPARENT)
        move_knee(rig, lambda t: 0.3 * math.sin(2 * math.pi * 0.8 * t))
        errs = []
        for k in range(int(2.0 / dt)):
            run(rig, dt)
            if k * dt > 0.75:
                errs.append(rig.orthosis.true_spring_torque_nm)
        rms[kind] = float(np.sqrt(np.mean(np.square(errs))))
    assert rms[TorqueControllerKind.DOB] < 0.9 * rms[TorqueControllerKind.PI]


def test_bumpless_switch_continues_the_set_point() -> None:
    a = make_torque_controller(TorqueControllerKind.PI, DT, stiffness_nm_per_rad=105.0)
    u = 0.0
    for _ in range(50):
        u = a.update(1.0, 0.6, DT)
    for kind in TorqueControllerKind:
        b = switch_bumpless(make_torque_controller(kind, DT, stiffness_nm_per_rad=105.0), u, 1.0, 0.6)
        assert b.update(1.0, 0.6, DT) == pytest.approx(u, rel=1e-6, abs=1e-6)


def test_output_saturates_at_motor_speed_and_bad_input_refused() -> None:
    c = make_torque_controller(TorqueControllerKind.PI, DT, stiffness_nm_per_rad=105.0)
    assert c.update(1000.0, 0.0, DT) == MOTOR_MAX_SPEED_RAD_PER_S
    with pytest.raises(CommandRejected, match="desired_torque_nm"):
        c.update(math.nan, 0.0, DT)
    with pytest.raises(DeviceError, match="measured_torque_nm"):
        c.update(0.0, math.inf, DT)
    with pytest.raises(ConfigurationError, match="dt"):
        c.update(0.0, 0.0, -1.0)
    with pytest.raises(CommandRejected, match="current_output_rad_per_s"):
        c.reset_bumpless(math.nan)
