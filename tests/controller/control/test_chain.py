"""The control chain closed around the simulated orthosis (controller/plant) on the lockstep path."""

import math
from dataclasses import fields

import numpy as np
import pytest

from controller.control.chain import ControlChain, GaitTiming, TickOutput
from controller.control.gait_phase import circular_error
from controller.control.gait_reference import GaitReference
from controller.control.impedance import ImpedanceParameters
from controller.control.schedule import PhaseSpec, StiffnessSchedule
from controller.control.torque import make_torque_controller
from controller.control.torque_signals import SineTorque, StepTorque
from controller.errors import CommandRejected, ConfigurationError
from controller.link.messages import TelemetrySample
from controller.modes import ControlMode, GaitPhase, TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import HeldPatient, WalkerPatient
from controller.sim.chain_rig import LockstepRig

from .plant_rig import make_rig, move_knee, sensing
from .plant_rig import run as run_rig

RATE = 200.0
DT = 1 / RATE


def make(
    kind: TorqueControllerKind = TorqueControllerKind.HINF, **kw: object
) -> tuple[ControlChain, LockstepRig]:
    chain = ControlChain(sensing(RATE), make_torque_controller(kind, DT, stiffness_nm_per_rad=105.0), **kw)  # type: ignore[arg-type]
    return chain, make_rig(chain)


def run(chain: ControlChain, sim: LockstepRig, seconds: float, knee=None) -> list[TickOutput]:  # type: ignore[no-untyped-def]
    if knee is not None:
        move_knee(sim, knee)
    return run_rig(sim, seconds)


def test_tick_output_covers_the_telemetry_channels() -> None:
    ours = {f.name for f in fields(TickOutput)}
    telemetry = set(TelemetrySample.field_names())
    chain_channels = {
        "mode",
        "torque_controller",
        "gait_phase",
        "gait_progress",
        "knee_angle_rad",
        "knee_velocity_rad_per_s",
        "reference_angle_rad",
        "reference_velocity_rad_per_s",
        "stiffness_nm_per_rad",
        "damping_nm_s_per_rad",
        "desired_torque_nm",
        "measured_torque_nm",
        "deflection_rad",
        "current_a",
    }  # motor_velocity_rpm: the runtime publishes the drive's own figure (its TPDO, in rpm)
    assert chain_channels <= telemetry
    assert chain_channels <= ours
    # The set-point is SI in the chain; the runtime publishes it in the drive's rpm (drive_units.py).
    assert "motor_velocity_command_rad_per_s" in ours and "motor_velocity_command_rpm" in telemetry


def test_disabled_chain_commands_nothing() -> None:
    chain, sim = make()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=StepTorque(3.0))
    outs = run(chain, sim, 0.2)
    assert all(o.motor_velocity_command_rad_per_s == 0.0 and not o.enabled for o in outs)
    assert all(o.desired_torque_nm == 0.0 for o in outs)


def test_sine_tracking_with_the_leg_held() -> None:
    # CEP 2015 Fig. 19: 6 N m at 0.1 Hz, leg held still; the paper measured 0.1 N m rms error.
    chain, sim = make()
    chain.enable()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=SineTorque(6.0, 0.1))
    outs = run(chain, sim, 12.0)
    err = [o.desired_torque_nm - o.measured_torque_nm for o in outs[100:]]
    rms = float(np.sqrt(np.mean(np.square(err))))
    # Measured on the simulated orthosis (spring 3, backlash, EPOS velocity loop): about 0.12 N m.
    assert rms < 0.15
    assert max(o.desired_torque_nm for o in outs) == pytest.approx(6.0, abs=0.05)


def test_fixed_impedance_about_an_angle_renders_the_spring() -> None:
    chain, sim = make()
    chain.enable()
    chain.set_mode(
        ControlMode.FIXED_IMPEDANCE, impedance=ImpedanceParameters(30.0, 0.0), equilibrium_angle_rad=0.3
    )
    outs = run(chain, sim, 2.0, knee=lambda t: 0.2)
    last = outs[-1]
    # The stiff external drive holds the knee near 0.2 rad (within a few encoder counts).
    assert last.knee_angle_rad == pytest.approx(0.2, abs=0.01)
    assert last.desired_torque_nm == pytest.approx(30.0 * (0.3 - last.knee_angle_rad), rel=1e-6)
    # Within one output-encoder count of torque (k_s 2 pi / 2000 = 0.33 N m, CEP 2015 sec. 3).
    assert sim.orthosis.true_spring_torque_nm == pytest.approx(
        last.desired_torque_nm, abs=105.0 * 2 * math.pi / 2000
    )
    assert last.reference_angle_rad == 0.3 and last.stiffness_nm_per_rad == 30.0


def test_variable_impedance_over_a_walk_has_no_torque_steps() -> None:
    ref = GaitReference(cycle_time_s=2.2)
    chain, sim = make(reference=ref, schedule=StiffnessSchedule.template())
    chain.enable()
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    # The knee lags the reference slightly, like a compliant patient.
    outs = run(chain, sim, 4.4, knee=lambda t: 0.9 * ref.angle_rad(((t - 0.05) / 2.2) % 1.0))
    ks = np.array([o.stiffness_nm_per_rad for o in outs])
    assert {100.0, 25.0} <= set(ks)
    # Stiffness changes at the phase boundaries are ramps (75 N m/rad over 0.1 s), never steps ...
    assert np.max(np.abs(np.diff(ks))) <= 75.0 * DT / 0.1 + 1e-9
    # ... and after the entry blend the desired torque is exactly eq. 17 with the ramped stiffness.
    for o in outs[60:]:
        expected = o.stiffness_nm_per_rad * (o.reference_angle_rad - o.knee_angle_rad)
        assert o.desired_torque_nm == pytest.approx(expected, abs=1e-9)
    assert any(o.gait_phase is GaitPhase.INITIAL_SWING for o in outs)
    assert outs[0].gait_phase is GaitPhase.LOADING_RESPONSE


def test_mode_change_blends_the_desired_torque() -> None:
    chain, sim = make(mode_transition_s=0.2)
    chain.enable()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=StepTorque(4.0))
    outs = run(chain, sim, 1.0)
    assert outs[-1].desired_torque_nm == 4.0
    chain.set_mode(ControlMode.TRANSPARENT)
    outs = run(chain, sim, 0.4)
    tau = [o.desired_torque_nm for o in outs]
    assert tau[0] == pytest.approx(4.0 * (1 - DT / 0.2))
    assert np.max(np.abs(np.diff(tau))) <= 4.0 * DT / 0.2 + 1e-9
    assert tau[-1] == 0.0


def test_position_hold_keeps_the_angle_where_entered() -> None:
    chain, _ = make()
    sim = make_rig(chain, knee_angle_rad=0.4)
    chain.enable()
    chain.set_mode(ControlMode.POSITION_HOLD)
    outs = run(chain, sim, 1.0, knee=lambda t: 0.4 + (0.05 if t > 0.5 else 0.0))
    assert outs[-1].reference_angle_rad == pytest.approx(0.4, abs=0.004)
    assert outs[-1].desired_torque_nm == pytest.approx(-60.0 * 0.05, abs=0.3)


def test_controller_switch_is_bumpless() -> None:
    chain, sim = make(TorqueControllerKind.HINF)
    chain.enable()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=SineTorque(3.0, 0.5))
    before = run(chain, sim, 1.3)
    chain.set_torque_controller(
        make_torque_controller(TorqueControllerKind.PI, DT, stiffness_nm_per_rad=105.0)
    )
    after = run(chain, sim, 0.05)
    last = before[-1].motor_velocity_command_rad_per_s
    step_before = abs(
        before[-1].motor_velocity_command_rad_per_s - before[-2].motor_velocity_command_rad_per_s
    )
    assert abs(after[0].motor_velocity_command_rad_per_s - last) < 3 * step_before + 0.5
    assert after[0].torque_controller is TorqueControllerKind.PI


def test_supervisor_hooks() -> None:
    chain, sim = make(desired_torque_limiter=lambda tau: max(-1.0, min(1.0, tau)))
    chain.enable()
    chain.set_mode(ControlMode.TORQUE_TRACKING, signal=StepTorque(5.0))
    outs = run(chain, sim, 1.0)
    assert outs[-1].unlimited_desired_torque_nm == 5.0
    assert outs[-1].desired_torque_nm == 1.0
    assert sim.orthosis.true_spring_torque_nm == pytest.approx(1.0, abs=0.1)
    chain.applied_command(0.0)  # the supervisor sent 0 instead
    out = sim.step()
    assert abs(out.motor_velocity_command_rad_per_s) < 5.0


def test_online_gait_timing_is_selectable() -> None:
    chain, _ = make(gait_timing=GaitTiming.ONLINE)
    assert chain.gait_timing is GaitTiming.ONLINE
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)  # None keeps the timing in force
    assert chain.gait_timing is GaitTiming.ONLINE
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=GaitTiming.TRAJECTORY)
    assert chain.gait_timing is GaitTiming.TRAJECTORY
    # Refused by the chain's own check, or, compiled (controller/compiled.py), at the call itself.
    with pytest.raises((CommandRejected, TypeError), match=r"gait_timing|GaitTiming"):
        chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing="online")  # type: ignore[arg-type]
    assert chain.gait_timing is GaitTiming.TRAJECTORY and chain.mode is ControlMode.VARIABLE_IMPEDANCE


def test_bad_commands_refused() -> None:
    chain, _sim = make()
    with pytest.raises(CommandRejected, match="signal"):
        chain.set_mode(ControlMode.TORQUE_TRACKING)
    with pytest.raises(CommandRejected, match="impedance"):
        chain.set_mode(ControlMode.FIXED_IMPEDANCE)
    with pytest.raises(CommandRejected, match="fixed_impedance"):
        chain.set_impedance(ImpedanceParameters(10.0, 0.0))
    with pytest.raises(CommandRejected, match="motor_velocity_command_rad_per_s"):
        chain.applied_command(math.nan)
    with pytest.raises(ConfigurationError, match="period"):
        chain.set_torque_controller(make_torque_controller(TorqueControllerKind.PI, 0.001))


def test_walking_starts_at_heel_strike_of_the_reference() -> None:
    chain, sim = make()
    run(chain, sim, 0.77)  # transparent for a while
    chain.enable()
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    out = run(chain, sim, DT)[0]
    assert out.gait_progress == 0.0
    chain.set_reference(GaitReference(cycle_time_s=3.0))
    outs = run(chain, sim, 1.5 + DT)
    assert outs[-1].gait_progress == pytest.approx(0.5, abs=1e-6)


def _walk_in_variable_impedance(
    timing: GaitTiming, seconds: float
) -> tuple[ControlChain, LockstepRig, tuple[list[TickOutput], list[float]]]:
    """The simulated treadmill walker (3.0 s cycle, its own pace) in variable impedance about the
    paper's 2.2 s reference (CEP 2015 sec. 5.2), soft enough (8 / 3 N m/rad) that the walker's
    stiff muscles keep their pace; every tick's output and the walker's true progress."""
    walker = WalkerPatient()
    assert walker.params.gait.cycle_time_s == 3.0
    chain = ControlChain(
        sensing(RATE),
        make_torque_controller(TorqueControllerKind.HINF, DT, stiffness_nm_per_rad=105.0),
        reference=GaitReference(cycle_time_s=2.2),
        schedule=StiffnessSchedule((PhaseSpec(0.0, 60.0, 8.0, 0.0), PhaseSpec(60.0, 100.0, 3.0, 0.0))),
    )
    sim = LockstepRig(SimulatedOrthosis(default_parameters(3), walker), chain)
    run(chain, sim, 1.0)  # the walker is under way before the session starts
    chain.enable()
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=timing)
    return chain, sim, _walk(sim, seconds)


def _walk(sim: LockstepRig, seconds: float) -> tuple[list[TickOutput], list[float]]:
    outs: list[TickOutput] = []
    truth: list[float] = []
    for _ in range(round(seconds / DT)):
        sim.drive_with_chain()
        outs.append(sim.step())
        progress = sim.orthosis.gait_progress
        truth.append(math.nan if progress is None else progress)  # nan: the patient is not walking
    return outs, truth


def test_online_gait_timing_follows_a_walker_with_its_own_pace() -> None:
    seconds, settled = 24.0, 12.0  # judge the last 12 s (4 cycles), the estimator long locked on
    n = round(settled / DT)
    results = {}
    for timing in GaitTiming:
        _, _, (outs, truth) = _walk_in_variable_impedance(timing, seconds)
        assert all(o.mode is ControlMode.VARIABLE_IMPEDANCE for o in outs)
        err = np.array([o.reference_angle_rad - o.knee_angle_rad for o in outs[-n:]])
        phase = np.array(
            [circular_error(o.gait_progress, t) for o, t in zip(outs[-n:], truth[-n:], strict=True)]
        )
        results[timing] = (float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(phase**2))))
    print(
        {
            t.value: f"impedance error {e:.3f} rad rms, progress error {p:.3f} rms"
            for t, (e, p) in results.items()
        }
    )
    # Until two agreeing peak intervals lock the estimator on, no spring (theta_d = knee); the spring
    # then blends in.
    _, _, (outs, _) = _walk_in_variable_impedance(GaitTiming.ONLINE, 12.0)
    unlocked = [o for o in outs if o.reference_angle_rad == o.knee_angle_rad]
    assert 0.5 / DT < len(unlocked) < len(outs) - 1.0 / DT, len(unlocked)
    assert all(o.desired_torque_nm == 0.0 for o in unlocked[round(0.2 / DT) :])
    steps = np.abs(np.diff([o.desired_torque_nm for o in outs]))
    print(f"online: largest desired-torque change per tick {np.max(steps):.3f} N m")
    # Stepping the spring in at lock-on would change tau_d by k_v (theta_d - theta), 8 N m/rad times
    # a few tenths of a radian; walking itself changes it by under 0.2 N m per tick.
    assert np.max(steps) < 0.25
    online_err, online_phase = results[GaitTiming.ONLINE]
    trajectory_err, trajectory_phase = results[GaitTiming.TRAJECTORY]
    # The reference's own 2.2 s clock drifts through the walker's 3.0 s cycle ...
    assert trajectory_phase > 0.15 and trajectory_err > 0.3
    # ... the knee-driven estimate stays within a few percent of the cycle, and theta_d with the knee.
    assert online_phase < 0.03
    assert online_err < 0.1


def test_a_new_session_locks_on_afresh() -> None:
    # Locked on in one session, stopped, enabled again: the spring waits for the estimate to lock on
    # afresh rather than engaging at once where the last walk's estimate had got to.
    chain, sim, (outs, _) = _walk_in_variable_impedance(GaitTiming.ONLINE, 12.0)
    assert outs[-1].reference_angle_rad != outs[-1].knee_angle_rad  # locked on
    assert chain.pace_locked  # what STATUS tells the console
    chain.disable()
    _walk(sim, 0.5)
    chain.enable()
    assert not chain.pace_locked
    again, _ = _walk(sim, 1.0)
    assert all(o.reference_angle_rad == o.knee_angle_rad for o in again)
    assert not chain.pace_locked
    later, _ = _walk(sim, 10.0)
    assert later[-1].reference_angle_rad != later[-1].knee_angle_rad  # and locks on again
    assert chain.pace_locked


def test_a_change_of_gait_timing_clears_the_lock_and_the_reference_clock_never_sets_it() -> None:
    # STATUS reports the chain's flag as it is: on the reference's clock it must never be left set
    # from the last online walk.
    chain, sim, _ = _walk_in_variable_impedance(GaitTiming.ONLINE, 12.0)
    assert chain.pace_locked
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=GaitTiming.TRAJECTORY)
    assert not chain.pace_locked
    _walk(sim, 6.0)
    assert not chain.pace_locked


def test_a_walker_who_stops_is_let_go_not_pulled_toward_the_swing_peak() -> None:
    # Held at the next swing peak's progress, the reference would stand at the swing's flexion
    # peak and the spring pull the stopped knee toward it for as long as the patient stood; the
    # estimate lets go 1.5 cycles after the last peak and the spring blends out.
    chain, sim, (outs, _) = _walk_in_variable_impedance(GaitTiming.ONLINE, 12.0)
    assert outs[-1].reference_angle_rad != outs[-1].knee_angle_rad  # locked on
    sim.orthosis.set_patient(HeldPatient())  # stops where the knee is
    stopped, _ = _walk(sim, 8.0)
    assert not chain.pace_locked
    tail = stopped[-round(2.0 / DT) :]
    assert all(o.reference_angle_rad == o.knee_angle_rad and o.desired_torque_nm == 0.0 for o in tail)
    steps = np.abs(np.diff([o.desired_torque_nm for o in outs[-1:] + stopped]))
    print(f"stopped: largest desired-torque change per tick {np.max(steps):.3f} N m")
    assert np.max(steps) < 0.25  # as at lock-on: blended, not stepped
