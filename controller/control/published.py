"""Published figures of the Genu actuator and its torque controller.

Sources: dos Santos, Caurin & Siqueira, "Design and control of an active knee orthosis driven by a
rotary series elastic actuator", Control Engineering Practice 2015 ("CEP 2015"), Tables 2-4 and
eq. 5-14; dos Santos & Siqueira, "Robust torque control based on H-infinity ... ", ICAR ("ICAR"),
eq. 14.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from controller.contract.orthosis import ORTHOSIS, SpringDescription
from controller.errors import ConfigurationError

#: Worm gear ratio (CEP 2015 Table 3).
GEAR_RATIO = ORTHOSIS.gear_ratio
#: Encoders after quadrature decoding (CEP 2015 sec. 3; controller/contract/orthosis.py).
MOTOR_ENCODER_COUNTS_PER_REV = ORTHOSIS.motor_counts_per_rev
OUTPUT_ENCODER_COUNTS_PER_REV = ORTHOSIS.knee_counts_per_rev
#: Worm-gear backlash half-width (CEP 2015 sec. 3.1: "± 0.0044 rad").
BACKLASH_RAD = 0.0044
#: Deflection at which the backlash-compensation lines meet the regression lines (CEP 2015 sec. 3.1).
BACKLASH_BLEND_DEFLECTION_RAD = 0.01
#: Torque estimate filter: 2nd-order Butterworth, 50 Hz (CEP 2015 sec. 4.1).
TORQUE_FILTER_CUTOFF_HZ = 50.0
#: Control loop rate of the paper (CEP 2015 sec. 4).
PUBLISHED_LOOP_RATE_HZ = 200.0

RPM_PER_RAD_PER_S = 60.0 / (2.0 * np.pi)


#: One custom torsion spring (CEP 2015 Table 2), as the orthosis description holds it.
SpringData = SpringDescription

SPRINGS: dict[int, SpringData] = {s.number: s for s in ORTHOSIS.springs}


def spring(number: int) -> SpringData:
    """Spring 1, 2 or 3 of CEP 2015 Table 2."""
    try:
        return SPRINGS[number]
    except KeyError:
        raise ConfigurationError(f"spring={number}: must be 1, 2 or 3 (CEP 2015 Table 2)") from None


@dataclass(frozen=True, slots=True)
class ActuatorModel:
    """Parameters of the SEA model (CEP 2015 Table 3, eq. 5-14).

    J_eq = J_ww + J_s + (J_m + J_wg) N^2 and B_eq = B_ww + B_m N^2 are reflected to the worm wheel.
    The EPOS velocity PI appears as tau_m = k_t (k_p + k_i/s)(omega_m^d - omega_m) (eq. 9).
    """

    stiffness_nm_per_rad: float
    inertia_kg_m2: float = 0.47
    damping_nm_s_per_rad: float = 60.0
    torque_constant: float = 0.03  # printed "A/N m" in Table 3; enters eq. 14 as k_t
    gear_ratio: float = GEAR_RATIO
    velocity_kp: float = 11.9
    velocity_ki: float = 1.19

    def fixed_load_plant(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """G(s) = tau_l / omega_m^d with the load held still (CEP 2015 eq. 14), highest power first.

        G(s) = [(N k_s k_t k_p / J) s + N k_s k_t k_i / J] /
               [s^3 + ((B + k_t k_p N^2)/J) s^2 + ((k_s + k_t k_i N^2)/J) s]
        omega_m^d in rad/s at the motor shaft, tau_l in N m.
        """
        n, ks, kt, j = self.gear_ratio, self.stiffness_nm_per_rad, self.torque_constant, self.inertia_kg_m2
        num = np.array([n * ks * kt * self.velocity_kp / j, n * ks * kt * self.velocity_ki / j])
        den = np.array(
            [
                1.0,
                (self.damping_nm_s_per_rad + kt * self.velocity_kp * n * n) / j,
                (ks + kt * self.velocity_ki * n * n) / j,
                0.0,
            ]
        )
        return num, den


def actuator_model(spring_number: int) -> ActuatorModel:
    """Table 3 model with the stiffness of spring 1, 2 or 3."""
    return ActuatorModel(stiffness_nm_per_rad=spring(spring_number).stiffness_model_nm_per_rad)


def fixed_load_plant(stiffness_nm_per_rad: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """CEP 2015 eq. 14 plant for a given k_s (other parameters from Table 3)."""
    return ActuatorModel(stiffness_nm_per_rad=stiffness_nm_per_rad).fixed_load_plant()


class WuConvention(StrEnum):
    """How W_u is written from (M_u, w_u, e_u): the two papers differ by the factor 1/e_u."""

    CEP = "cep"  # CEP 2015 sec. 4.3: W_u = (1/M_u)(s + w_u)/(s + w_u/e_u), gain 1/M_u at high frequency
    ICAR = "icar"  # ICAR sec. IV: W_u = (s + w_bc)/(M_u (e_1 s + w_bc)), gain 1/M_u at low frequency


@dataclass(frozen=True, slots=True)
class MixedSensitivityWeights:
    """CEP 2015 Table 4 weights.

    W_e = (1/M_s)(s + w_s)/(s + w_s e_s);  W_u = (1/M_u)(s + w_u)/(s + w_u/e_u) (CEP 2015), or with
    `WuConvention.ICAR` the same numbers in ICAR's form, 1/e_u times larger.
    """

    ms_db: float = 29.0
    ws_rad_per_s: float = 600.0
    es: float = 0.0012
    mu_db: float = 44.0
    wu_rad_per_s: float = 600.0
    eu: float = 0.01

    def we(self) -> tuple[list[float], list[float]]:
        ms = 10.0 ** (self.ms_db / 20.0)
        return [1.0 / ms, self.ws_rad_per_s / ms], [1.0, self.ws_rad_per_s * self.es]

    def wu(self, convention: WuConvention = WuConvention.CEP) -> tuple[list[float], list[float]]:
        mu = 10.0 ** (self.mu_db / 20.0)
        if convention is WuConvention.ICAR:
            mu *= self.eu  # (s + w)/(M (e s + w)) = (1/(M e)) (s + w)/(s + w/e)
        return [1.0 / mu, self.wu_rad_per_s / mu], [1.0, self.wu_rad_per_s / self.eu]


#: Attenuation level the paper reached with the Table 4 weights (CEP 2015 sec. 4.3).
PUBLISHED_GAMMA = 0.137


@dataclass(frozen=True, slots=True)
class PublishedController:
    """ICAR eq. 14: K(s) = (4420 s^2 + 4.42e8 s + 3.7e8) / (s^3 + 1920 s^2 + 1.34e6 s + 9.373e5).

    Input: torque error in N m; output: desired motor velocity in rad/s (the plant of eq. 14 takes
    omega_m^d in rad/s).
    """

    num: tuple[float, ...] = (4420.0, 4.42e8, 3.7e8)
    den: tuple[float, ...] = (1.0, 1920.0, 1.34e6, 9.373e5)


PUBLISHED_K = PublishedController()
