"""The shank and foot on the knee: inertia, gravity, passive damping and the orthosis' hard stops.

Kong 2009 eq. 5: I_H theta_H'' + C_H theta_H' = tau_spring + tau_H - m g l sin(theta_H), with the
body segment's angle from the vertical; here the shank's angle from the vertical is
phi = thigh_angle - knee_angle (thigh angle from the vertical, hip flexion positive; knee flexion
positive), so gravity flexes the knee with m g l sin(phi). When the joint is grounded or held
(stance, or the torque-tracking tests of CEP 2015 Fig. 19a), I_H -> infinity (Kong 2009 Case 2):
the knee does not move whatever the torque.
"""

from __future__ import annotations

import math

from controller.errors import ConfigurationError
from controller.plant.parameters import LegParameters

#: Thigh orientations used by the experiments, rad from the vertical.
THIGH_STANDING_RAD = 0.0
THIGH_SEATED_RAD = math.pi / 2.0


class Leg:
    """Joint dynamics of the knee; the state lives in the orthosis, this holds the pose and laws."""

    __slots__ = ("_mgl", "constrained", "params", "thigh_angle_rad")

    def __init__(
        self, params: LegParameters, *, thigh_angle_rad: float = THIGH_SEATED_RAD, constrained: bool = False
    ) -> None:
        self.params = params
        self.set_thigh_angle(thigh_angle_rad)
        self._mgl = params.mass_kg * params.gravity_m_per_s2 * params.com_distance_m
        self.constrained = constrained

    def set_thigh_angle(self, thigh_angle_rad: float) -> None:
        if not (math.isfinite(thigh_angle_rad) and -math.pi <= thigh_angle_rad <= math.pi):
            raise ConfigurationError(f"thigh_angle_rad={thigh_angle_rad}: must be finite, within [-pi, pi]")
        self.thigh_angle_rad = thigh_angle_rad

    def gravity_torque_nm(self, knee_angle_rad: float) -> float:
        """Gravity on shank and foot, positive when it flexes the knee: m g l sin(thigh - knee)."""
        return self._mgl * math.sin(self.thigh_angle_rad - knee_angle_rad)

    def hard_stop_torque_nm(self, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        """Stiff, damped contact beyond the mechanism range; damping only while pressing into the stop."""
        p = self.params
        if knee_angle_rad < p.hard_stop_min_rad:
            tau = p.hard_stop_stiffness_nm_per_rad * (p.hard_stop_min_rad - knee_angle_rad)
            if knee_velocity_rad_per_s < 0.0:
                tau -= p.hard_stop_damping_nm_s_per_rad * knee_velocity_rad_per_s
            return tau
        if knee_angle_rad > p.hard_stop_max_rad:
            tau = -p.hard_stop_stiffness_nm_per_rad * (knee_angle_rad - p.hard_stop_max_rad)
            if knee_velocity_rad_per_s > 0.0:
                tau -= p.hard_stop_damping_nm_s_per_rad * knee_velocity_rad_per_s
            return tau
        return 0.0

    def passive_torque_nm(self, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        """Gravity + joint damping + hard stops: everything on the knee but the spring and the muscles."""
        return (
            self._mgl * math.sin(self.thigh_angle_rad - knee_angle_rad)
            - self.params.passive_damping_nm_s_per_rad * knee_velocity_rad_per_s
            + self.hard_stop_torque_nm(knee_angle_rad, knee_velocity_rad_per_s)
        )

    def gravity_rest_angle_rad(self) -> float:
        """Knee angle at which gravity alone holds the shank (shank vertical), clipped to the stops."""
        p = self.params
        return min(max(self.thigh_angle_rad, p.hard_stop_min_rad), p.hard_stop_max_rad)
