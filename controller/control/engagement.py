"""Engagement of a virtual spring: the reference taken from where the knee is to where the mode wants it.

When an impedance mode starts rendering its spring (an enable, a change into the mode, the online gait
estimate locking on) with the knee far from the mode's reference, the spring's first tick would ask
k |theta_d - theta|: 78 N m for the 90 N m/rad stance spring and a seated knee 50 deg from heel strike.
The supervisor's clamp holds that to the torque limit, so the knee would be dragged at the limit.
Instead the reference starts at the measured knee theta_0 and is blended into the mode's own one,

    theta_d = theta_0 + w(s) (theta_ref - theta_0),   w = 3 s^2 - 2 s^3,
    ds/dt = ENGAGEMENT_SPEED_RAD_PER_S / |theta_ref - theta_0|,

so the blend's own part of theta_d's motion, w'(s) ds/dt |theta_ref - theta_0|, is at most 1.5 times
the engagement speed, however far the knee starts and wherever the mode's reference moves meanwhile
(it carries its own motion in with the weight w). The spring's torque starts at zero and stays what
the knee's lag behind a slowly moving reference asks. A knee within ENGAGEMENT_TOLERANCE_RAD of the
reference engages at once, as without the blend (docs/safety.md, "Engaging the spring").
"""

from __future__ import annotations

import math

from controller.errors import ConfigurationError

#: The mean speed of the engaging reference: 0.6 rad/s (34 deg/s, the pace of a slow passive
#: range-of-motion stroke) takes a seated knee at 90 deg to heel strike's 5 deg in 2.5 s. The
#: smoothstep's peak is 1.5 times the mean, 0.9 rad/s, far inside the knee speed limit.
ENGAGEMENT_SPEED_RAD_PER_S = 0.6
#: Closer than this (3 deg) the spring engages at once: the stance spring pulls at most 5 N m there,
#: which the torque blend of a mode change and the supervisor's enable ramp already soften.
ENGAGEMENT_TOLERANCE_RAD = 0.05


class Engagement:
    """The blend of one engagement; `arm()` at each engagement, `blend()` every tick of a spring mode."""

    __slots__ = ("_from_rad", "_gap_rad", "_pending", "_s", "speed_rad_per_s")

    def __init__(self, speed_rad_per_s: float | None = ENGAGEMENT_SPEED_RAD_PER_S) -> None:
        if speed_rad_per_s is not None and not (math.isfinite(speed_rad_per_s) and speed_rad_per_s > 0.0):
            raise ConfigurationError(f"speed_rad_per_s={speed_rad_per_s}: must be finite and > 0 (or None)")
        #: None: no blend (a test rig whose reference is its excitation).
        self.speed_rad_per_s = speed_rad_per_s
        self._pending = False
        self._from_rad = 0.0
        self._s = 1.0  # the blend's progress, 0..1; 1 when none is under way
        self._gap_rad = 0.0  # |theta_ref - theta_0| at the last tick

    @property
    def active(self) -> bool:
        """An engagement armed or under way (the chain calls `blend` only then)."""
        return self._pending or self._s < 1.0

    @property
    def remaining_s(self) -> float:
        """Time left of the blend under way at its present gap, s (0 when none)."""
        speed = self.speed_rad_per_s
        if self._s >= 1.0 or speed is None:
            return 0.0
        return (1.0 - self._s) * self._gap_rad / speed

    def interrupt(self) -> None:
        """The spring stopped being rendered mid-blend (a stop, a fault, a mode without a spring, the
        gait estimate lost): the blend under way is over; an engagement armed stays armed, and
        every return to a spring arms a new one."""
        self._s = 1.0

    def arm(self) -> None:
        """The next spring tick engages: it measures the gap and starts the blend."""
        if self.speed_rad_per_s is not None:
            self._pending = True

    def blend(
        self, reference_rad: float, reference_velocity_rad_per_s: float, knee_rad: float, dt_s: float
    ) -> tuple[float, float]:
        """(theta_d, dtheta_d) of this tick: the mode's reference blended in from the engaging knee."""
        speed = self.speed_rad_per_s
        if speed is None:
            return reference_rad, reference_velocity_rad_per_s
        if self._pending:
            self._pending = False
            self._from_rad = knee_rad
            self._s = 0.0
            if abs(reference_rad - knee_rad) <= ENGAGEMENT_TOLERANCE_RAD:
                self._s = 1.0
        elif self._s < 1.0:
            self._s += speed * dt_s / max(self._gap_rad, ENGAGEMENT_TOLERANCE_RAD)
        start = self._from_rad
        span = reference_rad - start
        gap = abs(span)
        self._gap_rad = gap
        s = self._s
        if s >= 1.0 or gap <= ENGAGEMENT_TOLERANCE_RAD:
            self._s = 1.0
            return reference_rad, reference_velocity_rad_per_s
        w = s * s * (3.0 - 2.0 * s)
        dw_dt = 6.0 * s * (1.0 - s) * speed / gap
        return start + w * span, w * reference_velocity_rad_per_s + dw_dt * span
