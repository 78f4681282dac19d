"""How long a compliant stop may run its zero-torque loop, and when its torque is the loop's own
(docs/safety.md, "Reactions")."""

from __future__ import annotations

#: A compliant stop left alone ends with the power stage off after this long: it is for the moments
#: after the stop (the leg is not held against a loaded spring), not a state to stay in (docs/safety.md).
COMPLIANT_STOP_MAX_S = 3.0
#: A free-running stop whose measured torque stays beyond the trip level this long (the trip came from
#: the torque loop itself, e.g. an unstable one) escalates to the drive's quick stop ...
COMPLIANT_STOP_TORQUE_ESCALATION_S = 0.05
#: ... unless the torque opposes a knee moving faster than this: then the leg drives the zero-torque
#: loop, which lags it (a walker: 1-8 N m on 70-80 % of the ticks after the stop, every one opposing),
#: and a quick stop would halt the wheel under the walking leg (23.6 N m, docs/safety.md).
COMPLIANT_STOP_YIELDING_KNEE_SPEED_RAD_PER_S = 0.1


def leg_drives_the_loop(measured_torque_nm: float, knee_velocity_rad_per_s: float) -> bool:
    """The torque opposes the knee's motion: the device yields to the leg, it does not push it."""
    return (
        measured_torque_nm * knee_velocity_rad_per_s < 0.0
        and abs(knee_velocity_rad_per_s) > COMPLIANT_STOP_YIELDING_KNEE_SPEED_RAD_PER_S
    )
