"""The drive's own protections, written to the EPOS at boot: the second safety layer.

The controller's checks come first; the drive's limits sit slightly above them so that in normal
operation the controller trips first, and they still hold when the controller is dead or wrong.

Torque to current (CEP 2015 eq. 9 and sec. 3): the output torque of the geared motor is
tau_out = N * k_t * i * eta, with N = 150, k_t = 30.2 mN m/A (maxon RE 40, 24 V winding, datasheet)
and eta the worm-gear efficiency. The paper gives no efficiency; it designs with a safety factor of
1.8 on the lossless 27.15 N m, which needs eta >= 1/1.8 = 0.56 to reach 15 N m. Genu takes
eta = 0.7 as the nominal efficiency: the current limit is the current that gives the controller's
torque limit at eta = 0.7, times 1.1. The limit is checked against the worst case, eta = 1 (a gear
with no losses at all): even then the torque at the current limit must stay within what the springs
are built to carry (15 N m x 1.8 = 27 N m, CEP 2015 sec. 3.1). If the real efficiency is below 0.7
the drive may clip torque a little before the controller's limit; that errs on the safe side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.control.drive_units import RAD_PER_S_PER_RPM
from controller.device.drive_configuration import DriveConfiguration
from controller.errors import ConfigurationError
from controller.safety.limits import (
    GEAR_RATIO,
    MOTOR_COUNTS_PER_REV,
    MOTOR_MAX_SPEED_RPM,
    SPRING_TORQUE_CAPACITY_NM,
    SafetyLimits,
)
from controller.settings import ControllerSettings

#: The drive limits sit this far above the controller's own.
DRIVE_LIMIT_MARGIN = 1.1
#: The drive declares the controller dead after this many missed heartbeat periods.
HEARTBEAT_PERIODS_TO_TIMEOUT = 3
#: The controller heartbeat period `genu controller` sizes the drive's consumer window on, ms.
CONTROLLER_HEARTBEAT_SIZING_MS = 20


@dataclass(frozen=True, slots=True)
class ActuatorConstants:
    """What the torque-to-current and speed conversions need to know about the actuator."""

    gear_ratio: float = GEAR_RATIO  # N, worm gear 150:1 (CEP 2015 sec. 3)
    torque_constant_nm_per_a: float = 0.0302  # maxon RE 40, 24 V winding (datasheet)
    gear_efficiency: float = 0.7  # nominal worm-gear efficiency (assumed, see module docstring)
    motor_max_speed_rpm: float = MOTOR_MAX_SPEED_RPM  # RE 40 (CEP 2015 sec. 3)
    motor_counts_per_rev: int = MOTOR_COUNTS_PER_REV  # quadrature (CEP 2015 sec. 3)
    drive_peak_current_ma: int = 10_000  # EPOS 24/5: 5 A continuous, 10 A peak

    def __post_init__(self) -> None:
        if not 0.0 < self.gear_efficiency <= 1.0:
            raise ConfigurationError(f"gear_efficiency={self.gear_efficiency}: must lie in (0, 1]")
        for name in ("gear_ratio", "torque_constant_nm_per_a", "motor_max_speed_rpm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f"{name}={value}: must be a positive finite number")

    def output_torque_nm(self, current_a: float, efficiency: float | None = None) -> float:
        """tau_out = N k_t i eta (CEP 2015 eq. 9 with the gear's efficiency)."""
        eta = self.gear_efficiency if efficiency is None else efficiency
        return self.gear_ratio * self.torque_constant_nm_per_a * current_a * eta

    def current_for_torque_a(self, torque_nm: float) -> float:
        """The motor current giving `torque_nm` at the output at the nominal efficiency."""
        return torque_nm / (self.gear_ratio * self.torque_constant_nm_per_a * self.gear_efficiency)


@dataclass(frozen=True, slots=True)
class DriveProtection:
    """Values the EPOS master writes and reads back at boot."""

    current_limit_ma: int  # output current limit
    max_velocity_rpm: int  # maximal motor speed
    max_following_error: int  # motor counts; checked by the EPOS in its position modes
    heartbeat_consumer_ms: int  # the drive stops if the controller's heartbeat is missing this long

    def heartbeat_consumer_entry(self, producer_node_id: int) -> int:
        """The 0x1016 consumer heartbeat entry: producer node id in bits 16-23, time in ms below (CiA 301)."""
        if not 1 <= producer_node_id <= 127:
            raise ConfigurationError(f"producer_node_id={producer_node_id}: must lie in [1, 127]")
        return (producer_node_id << 16) | self.heartbeat_consumer_ms


def drive_protection_parameters(
    limits: SafetyLimits,
    constants: ActuatorConstants | None = None,
    *,
    controller_heartbeat_period_ms: int = 50,
) -> DriveProtection:
    """The drive-side limits matching `limits`; ConfigurationError if they could not be safe."""
    constants = constants or ActuatorConstants()
    current_a = DRIVE_LIMIT_MARGIN * constants.current_for_torque_a(limits.torque_limit_nm)
    current_limit_ma = math.ceil(current_a * 1000.0)
    worst_case_nm = constants.output_torque_nm(current_limit_ma / 1000.0, efficiency=1.0)
    if worst_case_nm > SPRING_TORQUE_CAPACITY_NM:
        raise ConfigurationError(
            f"current limit {current_limit_ma} mA could produce {worst_case_nm:.1f} N m "
            f"with a lossless gear, beyond the springs' {SPRING_TORQUE_CAPACITY_NM:.1f} N m: "
            "lower torque_limit_nm"
        )
    if current_limit_ma > constants.drive_peak_current_ma:
        raise ConfigurationError(
            f"current limit {current_limit_ma} mA exceeds the drive's peak "
            f"{constants.drive_peak_current_ma} mA"
        )
    # 0x607F is in the drive's rpm: the supervisor's limit in rad/s, converted as for the set-point.
    max_velocity_rpm = min(
        math.ceil(DRIVE_LIMIT_MARGIN * limits.motor_velocity_limit_rad_per_s / RAD_PER_S_PER_RPM),
        math.floor(constants.motor_max_speed_rpm),
    )
    # If the motor lags its demand by more than the spring can deflect, the gear is blocked.
    max_deflection_rad = max(-limits.deflection_min_rad, limits.deflection_max_rad)
    counts_per_wheel_rad = constants.gear_ratio * constants.motor_counts_per_rev / (2.0 * math.pi)
    max_following_error = math.ceil(max_deflection_rad * counts_per_wheel_rad)
    if not 1 <= controller_heartbeat_period_ms <= 1000:
        raise ConfigurationError(
            f"controller_heartbeat_period_ms={controller_heartbeat_period_ms}: must lie in [1, 1000]"
        )
    return DriveProtection(
        current_limit_ma=current_limit_ma,
        max_velocity_rpm=max_velocity_rpm,
        max_following_error=max_following_error,
        heartbeat_consumer_ms=HEARTBEAT_PERIODS_TO_TIMEOUT * controller_heartbeat_period_ms,
    )


#: EPOS 24/5 continuous output current rating, mA.
EPOS_CONTINUOUS_CURRENT_MA = 5000


def drive_configuration(settings: ControllerSettings, limits: SafetyLimits) -> DriveConfiguration:
    """The drive's own protections, derived from the controller's limits (second safety layer)."""
    # The drive's consumer window is three 20 ms periods (60 ms) while the master sends its heartbeat
    # every 10 ms from its SCHED_FIFO loop: six chances per window. A dead controller leaves the motor
    # without current after the window plus the quick-stop ramp (a few ms from the low motor speeds
    # of a held or assisted knee, 57 ms at most from the velocity limit).
    protection = drive_protection_parameters(
        limits, controller_heartbeat_period_ms=CONTROLLER_HEARTBEAT_SIZING_MS
    )
    return DriveConfiguration(
        loop_period_s=1.0 / settings.loop_rate_hz,
        max_velocity_rpm=protection.max_velocity_rpm,
        # The EPOS 24/5 rates 5 A continuous; the output limit carries the torque-limit equivalent.
        continuous_current_limit_ma=min(protection.current_limit_ma, EPOS_CONTINUOUS_CURRENT_MA),
        output_current_limit_ma=protection.current_limit_ma,
        max_following_error_counts=protection.max_following_error,
        controller_heartbeat_ms=10,
        consumer_heartbeat_ms=protection.heartbeat_consumer_ms,
    )
