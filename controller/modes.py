"""The shared enumerations, whose home is the contract (controller/contract/enums.py)."""

from controller.contract.enums import (
    ControlMode,
    DeviceKind,
    DriveKind,
    GaitPhase,
    PatientBehaviour,
    TorqueControllerKind,
)

__all__ = ["ControlMode", "DeviceKind", "DriveKind", "GaitPhase", "PatientBehaviour", "TorqueControllerKind"]
