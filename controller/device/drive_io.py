"""What crosses between the control chain and the drive each tick, whatever carries it.

The EPOS master (CANopen PDOs on a real or simulated bus) and the lockstep path (a direct call into
the simulated drive, no CAN) both implement `DriveIO`, so the control chain never knows which one
it talks to.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from mypy_extensions import mypyc_attr


class RigDrive(StrEnum):
    """What drives the motor this tick (a procedure on the running controller or the lockstep rig)."""

    OFF = "off"  # power stage off
    CHAIN = "chain"  # the chain's torque controller sets the motor velocity
    VELOCITY = "velocity"  # a direct motor velocity set-point


# A Python class even when compiled: built every tick by records.builder (faster than a native one).
@mypyc_attr(native_class=False)
@dataclass(frozen=True, slots=True)
class DriveFeedback:
    """One TPDO set, as the EPOS reports it (raw drive units)."""

    statusword: int
    motor_position_counts: int  # 0x6064, motor encoder, 4096 counts/rev after quadrature decoding
    motor_velocity_rpm: int  # 0x606C, motor shaft
    output_position_counts: int  # auxiliary encoder on the joint (HEDS 5540), 2000 counts/rev
    current_ma: int  # 0x6078 current actual
    timestamp_s: float  # when the controller received the set (controller clock)
    fresh: bool = True  # False when the set did not arrive since the previous tick


# A Python class even when compiled: built every tick by records.builder (faster than a native one).
@mypyc_attr(native_class=False)
@dataclass(frozen=True, slots=True)
class DriveCommand:
    """One RPDO set sent to the EPOS."""

    controlword: int
    target_velocity_rpm: int  # 0x206B (EPOS velocity mode setting value), motor shaft


class DriveIO(Protocol):
    """Per-tick exchange with the drive."""

    def read_feedback(self) -> DriveFeedback:
        """The newest feedback; never blocks on the bus."""
        ...

    def write_command(self, command: DriveCommand) -> None:
        """Queue the command; it takes effect at the next SYNC."""
        ...
