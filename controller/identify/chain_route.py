"""How a procedure's command reaches the controller's ControlChain, simulated or running.

Torque commands are chain modes (torque tracking with a constant step or one of the controller's
generators; fixed impedance about an angle, CEP 2015 eq. 17). A motor velocity bypasses the torque
loop explicitly: the caller sends that set-point instead of the chain's and tells the chain with
`ControlChain.applied_command`, as it does for a supervisor override.
"""

from __future__ import annotations

from controller.control.chain import ControlChain
from controller.control.impedance import ImpedanceParameters
from controller.control.torque_signals import StepTorque
from controller.identify.dut import DesiredTorque, DutCommand, Idle, MotorVelocity, TrackedSignal
from controller.modes import ControlMode
from controller.sim.chain_rig import RigDrive

_TORQUE_MODES = (ControlMode.TORQUE_TRACKING, ControlMode.FIXED_IMPEDANCE)


def route_command(chain: ControlChain, command: DutCommand, previous: DutCommand) -> tuple[RigDrive, float]:
    """Set the chain's mode for `command` (only when it changed) and say what drives the motor.

    Returns (RigDrive.CHAIN, 0) when the chain's torque controller drives, (RigDrive.VELOCITY, rpm)
    for a direct set-point and (RigDrive.OFF, 0) for the power stage off.
    """
    if isinstance(command, Idle):
        return RigDrive.OFF, 0.0
    if isinstance(command, MotorVelocity):
        return RigDrive.VELOCITY, command.velocity_rpm
    if command != previous or chain.mode not in _TORQUE_MODES:
        if isinstance(command, DesiredTorque):
            chain.set_mode(ControlMode.TORQUE_TRACKING, signal=StepTorque(command.torque_nm))
        elif isinstance(command, TrackedSignal):
            chain.set_mode(ControlMode.TORQUE_TRACKING, signal=command.signal)
        else:
            chain.set_mode(
                ControlMode.FIXED_IMPEDANCE,
                impedance=ImpedanceParameters(command.stiffness_nm_per_rad, command.damping_nm_s_per_rad),
                equilibrium_angle_rad=command.reference_angle_rad,
            )
    return RigDrive.CHAIN, 0.0
