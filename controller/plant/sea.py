"""The series elastic element: custom torsion spring behind the worm-gear backlash (CEP 2015 sec. 3.1).

The worm wheel is taken as massless between the backlash and the spring (its inertia is lumped into
J_eq at the motor), so the spring carries torque only once the motor has taken up the play:
tau_l = k (d - b sgn d) for |d| > b, else 0, with d = theta_m / N - theta_l the deflection the
encoders see and k the compression or extension stiffness of CEP 2015 Table 2.
"""

from __future__ import annotations

from controller.plant.parameters import SpringParameters


def spring_deflection_rad(measured_deflection_rad: float, backlash_rad: float) -> float:
    """Deflection of the spring itself: the measured one minus the backlash play (dead zone)."""
    if measured_deflection_rad > backlash_rad:
        return measured_deflection_rad - backlash_rad
    if measured_deflection_rad < -backlash_rad:
        return measured_deflection_rad + backlash_rad
    return 0.0


def spring_torque_nm(measured_deflection_rad: float, spring: SpringParameters) -> float:
    """Torque on the knee (positive flexes) for the deflection theta_m/N - theta_l (CEP 2015 Fig. 7)."""
    d = spring_deflection_rad(measured_deflection_rad, spring.backlash_rad)
    if d > 0.0:
        return spring.stiffness_compression_nm_per_rad * d
    return spring.stiffness_extension_nm_per_rad * d


def spring_energy_j(measured_deflection_rad: float, spring: SpringParameters) -> float:
    """Elastic energy stored in the spring, 0.5 k d^2 (the backlash stores none)."""
    d = spring_deflection_rad(measured_deflection_rad, spring.backlash_rad)
    k = spring.stiffness_compression_nm_per_rad if d > 0.0 else spring.stiffness_extension_nm_per_rad
    return 0.5 * k * d * d
