"""What the simulated EPOS node needs from the physics behind it."""

from __future__ import annotations

from typing import Protocol


class DrivePhysics(Protocol):
    """The SEA, its motor under the EPOS inner velocity loop, and the leg, stepped in simulated time.

    The simulated EPOS node (CANopen) and the lockstep path both own one of these; positions are
    reported as the drive's encoders would count them.
    """

    def set_power_stage(self, enabled: bool) -> None:
        """Power stage on (velocity loop active) or off (motor coasts, no current)."""
        ...

    def set_target_velocity_rpm(self, rpm: float) -> None:
        """Set point of the inner velocity loop, motor shaft."""
        ...

    def step(self, dt_s: float) -> None:
        """Advance the physics by dt_s."""
        ...

    @property
    def motor_position_counts(self) -> int: ...

    @property
    def motor_velocity_rpm(self) -> float: ...

    @property
    def output_position_counts(self) -> int: ...

    @property
    def current_a(self) -> float: ...
