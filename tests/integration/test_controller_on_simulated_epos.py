"""The controller process against the simulated EPOS in another process, over CAN.

One `genu sim` and one `genu controller` run for the module, connected by python-can-remote on
loopback; the tests drive them through the controller's link as the backend does, select the
simulated patient through the simulator's trainee endpoint, and assert on the telemetry. Bounds
are the paper's figures (CEP 2015) with the margin given at each assertion.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from controller.link.messages import CommandKind, TelemetrySample
from controller.modes import DriveKind, PatientBehaviour
from tests.integration.orthosis import Orthosis, calibrate, rms, running_orthosis

pytestmark = pytest.mark.integration

SINE = {"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.1}  # CEP 2015 Fig. 19
SETTLE_S = 2.5  # behaviour fade-in (1.5 s) and mode blend (0.2 s), with margin


@pytest.fixture(scope="module")
def calibration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One spring calibration for every drive's orthosis (it does not depend on the drive)."""
    return calibrate(tmp_path_factory.mktemp("calibration"))


@pytest.fixture(scope="module")
def orthosis(
    tmp_path_factory: pytest.TempPathFactory, calibration: Path, drive: DriveKind
) -> Iterator[Orthosis]:
    with running_orthosis(
        tmp_path_factory.mktemp("orthosis"),
        calibration,
        behaviour=PatientBehaviour.HELD,
        extra_env={"GENU_TORQUE_LIMIT_NM": "15"},
        drive=drive,
    ) as o:
        o.start_console_heartbeat()
        yield o


def _enabled(o: Orthosis) -> None:
    """Enabled in transparent mode with the leg held, whatever the previous test left."""
    o.sim.set_thigh_angle(0.0)
    o.sim.set_behaviour(PatientBehaviour.HELD)
    status = o.ok(CommandKind.STATUS).data
    if status["fault"]:
        o.ok(CommandKind.RESET_FAULT)
        o.collect(0.2)
    o.ok(CommandKind.SET_MODE, {"mode": "transparent"})
    if not o.ok(CommandKind.STATUS).data["enabled"]:
        o.ok(CommandKind.ENABLE)
    o.collect(1.2)  # the enable ramp lasts at least 1 s


def _run(o: Orthosis, seconds: float) -> list[TelemetrySample]:
    samples = o.collect(seconds)
    faults = {s.fault for s in samples if s.fault}
    assert not faults, f"faults during the run: {faults}"
    settled = [s for s in samples if s.t_s - samples[0].t_s > SETTLE_S]
    assert settled and all(s.drive_state == "operation_enabled" for s in settled)
    return settled


@pytest.mark.every_drive
def test_nothing_moves_until_enabled(tmp_path: Path, calibration: Path, drive: DriveKind) -> None:
    with running_orthosis(tmp_path / "o", calibration, behaviour=PatientBehaviour.HELD, drive=drive) as o:
        o.start_console_heartbeat()
        o.ok(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": SINE})
        idle = o.collect(1.0)
        assert idle and all(s.motor_velocity_command_rpm == 0.0 for s in idle), "commanded before enable"
        assert all(s.drive_state != "operation_enabled" for s in idle)
        assert all(s.desired_torque_nm == 0.0 for s in idle)


@pytest.mark.every_drive
def test_sine_torque_tracking_leg_held(orthosis: Orthosis) -> None:
    _enabled(orthosis)
    orthosis.ok(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": SINE})
    run = _run(orthosis, 12.0)
    error = rms([s.desired_torque_nm - s.measured_torque_nm for s in run])
    print(f"\nleg held: rms torque error {error:.3f} N m (CEP 2015 Fig. 19a: 0.1 N m)")
    assert max(abs(s.desired_torque_nm) for s in run) > 5.5
    assert error < 0.2  # paper 0.1 N m; the lockstep twin gives 0.12 (docs/plant-calibration.md)


@pytest.mark.every_drive
def test_zero_torque_walking_acts_as_a_damper(orthosis: Orthosis) -> None:
    _enabled(orthosis)
    orthosis.sim.set_behaviour(PatientBehaviour.WALKER)  # treadmill, 3 s gait cycle (CEP 2015 Fig. 18)
    run = _run(orthosis, 12.0)
    velocity = np.array([s.knee_velocity_rad_per_s for s in run])
    torque = np.array([s.measured_torque_nm for s in run])
    damping = -float(np.dot(velocity, torque) / np.dot(velocity, velocity))
    correlation = float(np.corrcoef(velocity, torque)[0, 1])
    knee_range = max(s.knee_angle_rad for s in run) - min(s.knee_angle_rad for s in run)
    print(
        f"\nzero-torque walking: rms torque {rms(list(torque)):.2f} N m, knee range {knee_range:.2f} rad, "
        f"rendered damping {damping:.2f} N m s/rad, correlation with velocity {correlation:.3f}"
    )
    assert knee_range > 0.6  # really walking
    # CEP 2015 Fig. 18: the resistive torque is proportional to the knee velocity; Fig. 16 puts the
    # intrinsic damping near 3 N m s/rad.
    assert correlation < -0.9
    assert 1.0 < damping < 8.0
    assert all(abs(s.desired_torque_nm) < 1e-9 for s in run)


@pytest.mark.parametrize("stiffness", [20.0, 100.0])
def test_fixed_impedance_renders_the_stiffness(orthosis: Orthosis, stiffness: float) -> None:
    _enabled(orthosis)
    orthosis.sim.set_behaviour(
        PatientBehaviour.RESISTING, {"stiffness_nm_per_rad": 40.0, "max_torque_nm": 12.0}
    )
    orthosis.ok(
        CommandKind.SET_MODE,
        {"mode": "fixed_impedance", "stiffness_nm_per_rad": stiffness, "damping_nm_s_per_rad": 0.0,
         "equilibrium_angle_rad": 0.3},
    )  # fmt: skip
    run = _run(orthosis, 6.0)
    deviation = np.array([s.reference_angle_rad - s.knee_angle_rad for s in run])
    torque = np.array([s.measured_torque_nm for s in run])
    rendered = float(np.dot(deviation, torque) / np.dot(deviation, deviation))
    error = rms([s.desired_torque_nm - s.measured_torque_nm for s in run])
    print(f"\nfixed impedance {stiffness:.0f} N m/rad: rendered {rendered:.1f}, rms error {error:.3f} N m")
    assert abs(rendered - stiffness) < 0.1 * stiffness
    assert error < 0.3  # a static push: the leg-held tracking bound with margin


def test_variable_impedance_stiff_in_stance_compliant_in_swing(orthosis: Orthosis) -> None:
    _enabled(orthosis)
    patient = {"stiffness_nm_per_rad": 40.0, "max_torque_nm": 8.0}
    orthosis.sim.set_behaviour(PatientBehaviour.RESISTING, patient)
    orthosis.collect(2.0)  # the patient's push fades in before the orthosis starts pulling
    orthosis.ok(CommandKind.SET_MODE, {"mode": "variable_impedance"})  # stance 100, swing 25 N m/rad
    run = _run(orthosis, 12.0)

    def rendered(stance: bool) -> tuple[float, float, float]:
        # where the law was not clamped by the torque limit (limit_flags 0)
        part = [s for s in run if (s.stiffness_nm_per_rad > 60.0) == stance and s.limit_flags == 0]
        assert len(part) > 200, f"only {len(part)} unclamped samples in {'stance' if stance else 'swing'}"
        deviation = np.array([s.reference_angle_rad - s.knee_angle_rad for s in part])
        velocity = np.array([s.knee_velocity_rad_per_s for s in part])
        regressors = np.c_[deviation, velocity, np.ones_like(deviation)]
        # torque = k (theta_d - theta) + b dtheta + c: k is the stiffness the patient feels, b the
        # device's intrinsic damping (the walking test) that the impedance law does not ask for
        k_felt = float(np.linalg.lstsq(regressors, [s.measured_torque_nm for s in part], rcond=None)[0][0])
        k_asked = float(np.linalg.lstsq(regressors, [s.desired_torque_nm for s in part], rcond=None)[0][0])
        return k_felt, k_asked, rms([s.desired_torque_nm - s.measured_torque_nm for s in part])

    stance_felt, stance_asked, stance_error = rendered(True)
    swing_felt, swing_asked, swing_error = rendered(False)
    print(
        f"\nvariable impedance, resisting patient: stiffness asked {stance_asked:.0f} / {swing_asked:.0f}, "
        f"felt {stance_felt:.0f} / {swing_felt:.0f} N m/rad (stance / swing); rms torque error "
        f"{stance_error:.2f} / {swing_error:.2f} N m"
    )
    assert abs(stance_asked - 100.0) < 5.0 and abs(swing_asked - 25.0) < 2.0  # the schedule, per phase
    # CEP 2015 Fig. 21b: the trajectory is kept in stance and yielded in swing. Static stiffness is
    # rendered exactly (the fixed-impedance test); on a knee moving at gait speed the felt stance
    # stiffness falls short of the 100 asked (about 35-60 measured): the torque loop's bandwidth.
    assert stance_felt > 1.3 * swing_felt
    # the torque loop's lag on a moving knee (the damper of the walking test) bounds the error
    assert max(stance_error, swing_error) < 8.0


def test_sine_torque_tracking_leg_moving(orthosis: Orthosis) -> None:
    _enabled(orthosis)
    orthosis.sim.set_thigh_angle(math.pi / 2)  # seated, the relaxed leg swings with the torque
    orthosis.sim.set_behaviour(PatientBehaviour.COMPLIANT)
    orthosis.ok(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": SINE})
    run = _run(orthosis, 14.0)
    error = rms([s.desired_torque_nm - s.measured_torque_nm for s in run])
    swing = max(s.knee_angle_rad for s in run) - min(s.knee_angle_rad for s in run)
    print(
        f"\nleg moving: rms torque error {error:.3f} N m over {swing:.2f} rad (CEP 2015 Fig. 19b: 1.06 N m)"
    )
    assert swing > 0.3
    assert error < 1.06 * 1.3  # the paper's figure with 30 % margin for the CAN timing
