"""Safety supervisor: limits, watchdogs and fault reactions, checked every tick."""

from controller.safety.clamps import clamp_motor_velocity, clamp_torque
from controller.safety.drive_protection import ActuatorConstants, DriveProtection, drive_protection_parameters
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction, FaultRecord
from controller.safety.limits import PatientLimits, SafetyLimits, spring_deflection_range_rad
from controller.safety.states import SAFE_STATE_BY_MODE, DriveAction, LimitFlag, SafeState, SafetyState
from controller.safety.supervisor import SafetySupervisor
from controller.safety.tick_io import SafetyInputs, SafetyOutput

__all__ = [
    "REACTIONS",
    "SAFE_STATE_BY_MODE",
    "ActuatorConstants",
    "DriveAction",
    "DriveProtection",
    "FaultCode",
    "FaultReaction",
    "FaultRecord",
    "LimitFlag",
    "PatientLimits",
    "SafeState",
    "SafetyInputs",
    "SafetyLimits",
    "SafetyOutput",
    "SafetyState",
    "SafetySupervisor",
    "clamp_motor_velocity",
    "clamp_torque",
    "drive_protection_parameters",
    "spring_deflection_range_rad",
]
