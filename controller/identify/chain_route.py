"""How a procedure's command reaches the controller's ControlChain, simulated or running.

Torque commands are chain modes (torque tracking with a constant step or one of the controller's
generators; fixed impedance about an angle, CEP 2015 eq. 17). A motor velocity bypasses the torque
loop explicitly: the caller sends that set-point instead of the chain's and tells the chain with
`ControlChain.applied_command`, as it does for a supervisor override.
"""

from __future__ import annotations

from controller.contract.enums import GaitTiming
from controller.control.chain import ControlChain, TickOutput
from controller.control.impedance import ImpedanceParameters
from controller.control.torque_signals import StepTorque
from controller.device.drive_io import DriveFeedback, RigDrive
from controller.identify.dut import DesiredTorque, DutCommand, DutSample, Idle, MotorVelocity, TrackedSignal
from controller.modes import ControlMode
from controller.records import builder

_TORQUE_MODES = (ControlMode.TORQUE_TRACKING, ControlMode.FIXED_IMPEDANCE)


def route_command(chain: ControlChain, command: DutCommand, previous: DutCommand) -> tuple[RigDrive, float]:
    """Set the chain's mode for `command` (only when it changed) and say what drives the motor.

    Returns (RigDrive.CHAIN, 0) when the chain's torque controller drives, (RigDrive.VELOCITY, rad/s)
    for a direct set-point and (RigDrive.OFF, 0) for the power stage off.
    """
    if isinstance(command, Idle):
        return RigDrive.OFF, 0.0
    if isinstance(command, MotorVelocity):
        return RigDrive.VELOCITY, command.velocity_rad_per_s
    if command != previous or chain.mode not in _TORQUE_MODES:
        # No procedure walks: the reference timing, as SET_MODE requires of every mode but
        # variable impedance (contract/enums.py ONLINE_TIMING_MODE). The session's own mode comes
        # back at its next ENABLE (runtime_commands.py `_restore_session_mode`).
        timing = GaitTiming.TRAJECTORY
        if isinstance(command, DesiredTorque):
            step = StepTorque(command.torque_nm)
            chain.set_mode(ControlMode.TORQUE_TRACKING, signal=step, gait_timing=timing)
        elif isinstance(command, TrackedSignal):
            chain.set_mode(ControlMode.TORQUE_TRACKING, signal=command.signal, gait_timing=timing)
        else:
            chain.set_mode(
                ControlMode.FIXED_IMPEDANCE,
                impedance=ImpedanceParameters(command.stiffness_nm_per_rad, command.damping_nm_s_per_rad),
                equilibrium_angle_rad=command.reference_angle_rad,
                gait_timing=timing,
            )
    return RigDrive.CHAIN, 0.0


# One sample per tick: built without the frozen dataclass's per-field setattr (records.builder).
_make_sample = builder(DutSample)


def sample_of(
    out: TickOutput, feedback: DriveFeedback, sent_rad_per_s: float, reference_torque_nm: float | None
) -> DutSample:
    """A procedure's view of one chain tick."""
    return _make_sample(
        t_s=out.t_s,
        motor_position_counts=feedback.motor_position_counts,
        output_position_counts=feedback.output_position_counts,
        motor_velocity_rad_per_s=out.motor_velocity_rad_per_s,
        knee_angle_rad=out.knee_angle_rad,
        knee_velocity_rad_per_s=out.knee_velocity_rad_per_s,
        desired_torque_nm=out.desired_torque_nm,
        measured_torque_nm=out.measured_torque_nm,
        motor_velocity_command_rad_per_s=float(sent_rad_per_s),
        reference_torque_nm=reference_torque_nm,
    )
