"""Pure clamps on the commands that leave the controller: torque and motor velocity."""

from __future__ import annotations

import math

from controller.safety.limits import SafetyLimits
from controller.safety.states import LimitFlag

_TORQUE = int(LimitFlag.TORQUE)
_KNEE_MIN = int(LimitFlag.KNEE_MIN)
_KNEE_MAX = int(LimitFlag.KNEE_MAX)
_MOTOR_VELOCITY = int(LimitFlag.MOTOR_VELOCITY)
_NON_FINITE = int(LimitFlag.NON_FINITE)


def clamp_torque(desired_torque_nm: float, knee_angle_rad: float, limits: SafetyLimits) -> tuple[float, int]:
    """Desired torque limited to ±torque_limit_nm, with outward torque tapered to zero at the range limits.

    "Outward" is torque that pushes further beyond the nearer limit: flexing (positive) torque at the
    upper limit, extending (negative) torque at the lower one. It falls linearly to zero over the last
    `range_taper_rad` before the limit and is zero at and beyond it; inward torque is untouched.
    Non-finite inputs give zero torque. The flags are `LimitFlag` bits (plain int: this runs every tick).
    """
    if not (math.isfinite(desired_torque_nm) and math.isfinite(knee_angle_rad)):
        return 0.0, _NON_FINITE
    flags = 0
    limit = limits.torque_limit_nm
    torque = desired_torque_nm
    if torque > limit:
        torque, flags = limit, _TORQUE
    elif torque < -limit:
        torque, flags = -limit, _TORQUE
    if torque > 0.0:
        factor = _taper(limits.knee_max_rad - knee_angle_rad, limits.range_taper_rad)
        if factor < 1.0:
            torque, flags = torque * factor, flags | _KNEE_MAX
    elif torque < 0.0:
        factor = _taper(knee_angle_rad - limits.knee_min_rad, limits.range_taper_rad)
        if factor < 1.0:
            torque, flags = torque * factor, flags | _KNEE_MIN
    return torque, flags


def clamp_motor_velocity(command_rad_per_s: float, limits: SafetyLimits) -> tuple[float, int]:
    """Motor velocity command limited to ±motor_velocity_limit_rad_per_s; non-finite gives zero."""
    if not math.isfinite(command_rad_per_s):
        return 0.0, _NON_FINITE
    limit = limits.motor_velocity_limit_rad_per_s
    if command_rad_per_s > limit:
        return limit, _MOTOR_VELOCITY
    if command_rad_per_s < -limit:
        return -limit, _MOTOR_VELOCITY
    return command_rad_per_s, 0


def _taper(room_rad: float, taper_rad: float) -> float:
    """1 far from the limit, falling linearly to 0 at it, 0 beyond it."""
    if room_rad <= 0.0:
        return 0.0
    if room_rad >= taper_rad:
        return 1.0
    return room_rad / taper_rad
