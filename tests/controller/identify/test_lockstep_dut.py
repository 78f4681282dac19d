"""LockstepDut runs the controller's ControlChain: every command is a chain mode or the rig's
explicit velocity path."""

import math

import pytest

from controller.contract.enums import GaitTiming
from controller.device.drive_io import RigDrive
from controller.identify.dut import DesiredTorque, HeldKnee, Idle, Impedance, MotorVelocity, run_for
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.modes import ControlMode


def test_motor_velocity_bypasses_the_torque_loop_and_the_torque_loop_takes_over_bumplessly() -> None:
    dut = LockstepDut()
    dut.set_fixture(HeldKnee())
    dut.apply(MotorVelocity(2 * math.pi))  # 60 rpm
    samples = run_for(dut, 0.5)
    assert dut.rig.drive is RigDrive.VELOCITY
    assert not dut.chain.enabled
    assert dut.rig.sent_rpm == 60
    assert samples[-1].motor_velocity_command_rad_per_s == pytest.approx(2 * math.pi, rel=1e-12)
    assert samples[-1].motor_velocity_rad_per_s == pytest.approx(2 * math.pi, rel=0.2)
    assert all(s.desired_torque_nm == 0.0 for s in samples)
    last = samples[-1].motor_velocity_command_rad_per_s
    # The chain's tau_d was 0 while it did not drive: it takes over with tau_d = 0 from the 60 rpm.
    dut.apply(DesiredTorque(0.0))
    dut.step()
    first = dut.read()
    assert dut.chain.enabled and dut.chain.mode is ControlMode.TORQUE_TRACKING
    assert abs(first.motor_velocity_command_rad_per_s - last) < 2.0  # continues, no jump to 0


def test_desired_torque_is_tracked_through_the_chain() -> None:
    dut = LockstepDut()
    dut.set_fixture(HeldKnee())
    dut.apply(DesiredTorque(3.0))
    samples = run_for(dut, 1.5)
    assert samples[-1].desired_torque_nm == 3.0
    assert samples[-1].measured_torque_nm == pytest.approx(3.0, abs=0.1)
    assert samples[-1].reference_torque_nm == pytest.approx(3.0, abs=0.3)


def test_impedance_is_the_fixed_impedance_mode_about_the_angle() -> None:
    dut = LockstepDut()
    dut.apply(Impedance(30.0, 0.0, reference_angle_rad=0.1))
    dut.step()
    assert dut.chain.mode is ControlMode.FIXED_IMPEDANCE
    s = dut.read()
    assert s.desired_torque_nm == pytest.approx(30.0 * (0.1 - s.knee_angle_rad), abs=1e-6)


def test_idle_powers_off_and_noise_reaches_the_estimate() -> None:
    dut = LockstepDut(LockstepOptions(measurement_noise_nm=1.0, seed=2))
    dut.apply(Idle())
    samples = run_for(dut, 0.5)
    assert dut.rig.drive is RigDrive.OFF and not dut.orthosis.powered
    spread = max(s.measured_torque_nm for s in samples) - min(s.measured_torque_nm for s in samples)
    assert spread > 1.0


@pytest.mark.parametrize("command", [DesiredTorque(1.0), Impedance(30.0, 0.0, reference_angle_rad=0.1)])
def test_a_procedures_torque_commands_run_on_the_reference_timing_whatever_the_session_chose(
    command: object,
) -> None:
    # Online timing is for variable impedance alone (SET_MODE refuses it otherwise): a procedure
    # after a session whose patient led must not leave STATUS saying online in another mode. (A
    # motor-velocity command leaves the chain's mode alone; ENABLE puts the session's own back.)
    dut = LockstepDut()
    dut.chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=GaitTiming.ONLINE)
    dut.apply(command)  # type: ignore[arg-type]
    dut.step()
    assert dut.chain.mode is not ControlMode.VARIABLE_IMPEDANCE
    assert dut.chain.gait_timing is GaitTiming.TRAJECTORY
