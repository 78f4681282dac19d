"""Impedance law of the outer loop (CEP 2015 eq. 17, sec. 4.4).

tau_d = k_v (theta_d - theta) + b_v (dtheta_d - dtheta): a virtual spring and damper about the
reference, in cascade with the torque loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.contract.limits import LIMITS
from controller.errors import CommandRejected

#: Stiffness and damping a schedule or a live command may ask for (controller/contract/limits.py).
MAX_STIFFNESS_NM_PER_RAD = LIMITS.stiffness_nm_per_rad.high
MAX_DAMPING_NM_S_PER_RAD = LIMITS.damping_nm_s_per_rad.high


@dataclass(frozen=True, slots=True)
class ImpedanceParameters:
    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float

    def __post_init__(self) -> None:
        validate_impedance(self.stiffness_nm_per_rad, self.damping_nm_s_per_rad)


def validate_impedance(stiffness_nm_per_rad: float, damping_nm_s_per_rad: float) -> None:
    """Raise CommandRejected naming the field and its limit."""
    if not (math.isfinite(stiffness_nm_per_rad) and 0.0 <= stiffness_nm_per_rad <= MAX_STIFFNESS_NM_PER_RAD):
        raise CommandRejected(
            f"stiffness_nm_per_rad={stiffness_nm_per_rad}: must lie in "
            f"[0, {MAX_STIFFNESS_NM_PER_RAD}] N m/rad",
            field="stiffness_nm_per_rad",
        )
    if not (math.isfinite(damping_nm_s_per_rad) and 0.0 <= damping_nm_s_per_rad <= MAX_DAMPING_NM_S_PER_RAD):
        raise CommandRejected(
            f"damping_nm_s_per_rad={damping_nm_s_per_rad}: must lie in "
            f"[0, {MAX_DAMPING_NM_S_PER_RAD}] N m s/rad",
            field="damping_nm_s_per_rad",
        )


def impedance_torque_nm(
    stiffness_nm_per_rad: float,
    damping_nm_s_per_rad: float,
    reference_angle_rad: float,
    knee_angle_rad: float,
    reference_velocity_rad_per_s: float,
    knee_velocity_rad_per_s: float,
) -> float:
    """CEP 2015 eq. 17: tau_d = k_v (theta_d - theta) + b_v (dtheta_d - dtheta)."""
    return stiffness_nm_per_rad * (reference_angle_rad - knee_angle_rad) + damping_nm_s_per_rad * (
        reference_velocity_rad_per_s - knee_velocity_rad_per_s
    )
