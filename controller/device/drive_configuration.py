"""`DriveConfiguration`: what the master writes into the drive at boot, checked when built."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.contract.orthosis import ORTHOSIS
from controller.device import epos_objects as obj
from controller.device.drive_profile import EPOS24, MAX_CURRENT, MOTOR_RATED_CURRENT, DriveProfile
from controller.device.optional_objects import OptionalParameter, comm_cycle_parameter, optional_parameters
from controller.errors import ConfigurationError

#: RE 40 maximum speed (CEP 2015 Table 1), a whole rpm for 0x607F.
MOTOR_MAX_SPEED_RPM = round(ORTHOSIS.motor_max_speed_rpm)


@dataclass(frozen=True, slots=True)
class DriveConfiguration:
    """What the master writes into the drive at boot."""

    loop_period_s: float = 0.005  # 200 Hz, CEP 2015
    drive_heartbeat_ms: int = 20  # 0x1017 of the drive
    controller_node_id: int = 127  # the master's own heartbeat COB-ID is 0x700 + this
    controller_heartbeat_ms: int = 10  # period of the master's heartbeat
    consumer_heartbeat_ms: int = 50  # 0x1016: the drive stops when the master is silent this long
    max_velocity_rpm: int = MOTOR_MAX_SPEED_RPM  # 0x607F
    continuous_current_limit_ma: int = 5000  # 0x6410.1, EPOS 24/5 continuous rating
    output_current_limit_ma: int = 10000  # 0x6410.2, EPOS 24/5 peak rating
    max_following_error_counts: int = 2000  # 0x6065
    # 0x6085. From full speed to rest in 82 ms, so that consumer time + ramp stays under 150 ms.
    quick_stop_deceleration_rpm_per_s: int = 100_000

    def __post_init__(self) -> None:
        checks: tuple[tuple[str, float, float, float], ...] = (
            ("loop_period_s", self.loop_period_s, 0.0005, 0.02),
            ("drive_heartbeat_ms", self.drive_heartbeat_ms, 1, 1000),
            ("controller_node_id", self.controller_node_id, 1, 127),
            ("controller_heartbeat_ms", self.controller_heartbeat_ms, 1, 1000),
            ("consumer_heartbeat_ms", self.consumer_heartbeat_ms, 1, 1000),
            ("max_velocity_rpm", self.max_velocity_rpm, 1, MOTOR_MAX_SPEED_RPM),
            ("continuous_current_limit_ma", self.continuous_current_limit_ma, 0, 5000),
            ("output_current_limit_ma", self.output_current_limit_ma, 0, 10000),
            ("max_following_error_counts", self.max_following_error_counts, 1, 2**31 - 1),
            ("quick_stop_deceleration_rpm_per_s", self.quick_stop_deceleration_rpm_per_s, 1, 2**32 - 1),
        )
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ConfigurationError(f"DriveConfiguration.{name}={value} must lie in [{low}, {high}]")
        if self.consumer_heartbeat_ms <= self.controller_heartbeat_ms:
            raise ConfigurationError(
                f"DriveConfiguration.consumer_heartbeat_ms={self.consumer_heartbeat_ms} must exceed "
                f"controller_heartbeat_ms={self.controller_heartbeat_ms}"
            )

    def parameters(self, profile: DriveProfile = EPOS24) -> tuple[tuple[obj.ObjectAddress, int, str], ...]:
        """(object, value, name) written and read back at boot, in order."""
        if profile.current_in_per_mille:
            # CiA 402: the rated current (mA) and the maximum in per mille of it.
            per_mille = round(1000 * self.output_current_limit_ma / max(1, self.continuous_current_limit_ma))
            currents: tuple[tuple[obj.ObjectAddress, int, str], ...] = (
                (MOTOR_RATED_CURRENT, self.continuous_current_limit_ma, "motor rated current"),
                (MAX_CURRENT, per_mille, "max current"),
            )
            knee: tuple[tuple[obj.ObjectAddress, int, str], ...] = ()
        else:
            currents = (
                (obj.CONTINUOUS_CURRENT_LIMIT, self.continuous_current_limit_ma, "continuous current limit"),
                (obj.OUTPUT_CURRENT_LIMIT, self.output_current_limit_ma, "output current limit"),
            )
            # The knee encoder is counted 1:1 (the EPOS scales its digital position input).
            knee = (
                (obj.DIGITAL_POSITION_SCALING_NUMERATOR, 1, "digital position input scaling numerator"),
                (obj.DIGITAL_POSITION_SCALING_DENOMINATOR, 1, "digital position input scaling denominator"),
            )
        return (
            (obj.MODES_OF_OPERATION, profile.velocity_mode, "modes of operation"),
            (profile.velocity_setpoint, 0, "velocity set-point"),
            (obj.PRODUCER_HEARTBEAT, self.drive_heartbeat_ms, "producer heartbeat time"),
            (
                obj.CONSUMER_HEARTBEAT_1,
                (self.controller_node_id << 16) | self.consumer_heartbeat_ms,
                "consumer heartbeat time",
            ),
            (obj.MAX_PROFILE_VELOCITY, self.max_velocity_rpm, "max profile velocity"),
            *currents,
            (obj.MAX_FOLLOWING_ERROR, self.max_following_error_counts, "max following error"),
            (obj.QUICK_STOP_DECELERATION, self.quick_stop_deceleration_rpm_per_s, "quick stop deceleration"),
            *knee,
        )

    def optional(self, profile: DriveProfile = EPOS24) -> tuple[OptionalParameter, ...]:
        """Written after `parameters()`, only where the drive has them (optional_objects.py)."""
        quantised = profile.velocity_quantised_per_ms
        return (comm_cycle_parameter(self.loop_period_s), *optional_parameters(quantised))
