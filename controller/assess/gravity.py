"""The gravity torque of a seated patient's shank and foot, removed from every assessment figure.

Winter's anthropometry (Winter 2009, Biomechanics and Motor Control of Human Movement, 4th ed.,
Table 4.1): foot and leg together weigh 0.061 of the body mass, their centre of mass 0.606 of the
knee-to-malleolus length from the knee. Seated, the thigh is horizontal (pi/2 from the vertical) and
the shank's gravity moment is m g l sin(thigh - knee), positive when it flexes the knee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.contract.anthropometry import SHANK_LENGTH_PER_HEIGHT
from controller.errors import ConfigurationError

SHANK_FOOT_MASS_FRACTION = 0.061
SHANK_FOOT_COM_FRACTION = 0.606
GRAVITY_M_PER_S2 = 9.81
#: Thigh from the vertical when seated (hip flexed 90 degrees).
SEATED_THIGH_RAD = math.pi / 2.0


@dataclass(frozen=True, slots=True)
class LegGravity:
    """m g l of shank and foot about the knee, and the thigh's angle from the vertical."""

    moment_nm: float
    thigh_angle_rad: float = SEATED_THIGH_RAD

    def __post_init__(self) -> None:
        if not (math.isfinite(self.moment_nm) and 0.0 <= self.moment_nm <= 60.0):
            raise ConfigurationError(f"moment_nm={self.moment_nm}: must be finite, within [0, 60] N m")
        if not (math.isfinite(self.thigh_angle_rad) and 0.0 <= self.thigh_angle_rad <= math.pi):
            raise ConfigurationError(f"thigh_angle_rad={self.thigh_angle_rad}: must be within [0, pi] rad")

    @classmethod
    def from_anthropometry(cls, body_mass_kg: float, shank_length_m: float) -> LegGravity:
        """Winter's fractions applied to the patient's body mass and knee-to-malleolus length."""
        if not (math.isfinite(body_mass_kg) and 20.0 <= body_mass_kg <= 250.0):
            raise ConfigurationError(f"body_mass_kg={body_mass_kg}: must be within [20, 250] kg")
        if not (math.isfinite(shank_length_m) and 0.1 <= shank_length_m <= 0.7):
            raise ConfigurationError(f"shank_length_m={shank_length_m}: must be within [0.1, 0.7] m")
        mass = SHANK_FOOT_MASS_FRACTION * body_mass_kg
        return cls(mass * GRAVITY_M_PER_S2 * SHANK_FOOT_COM_FRACTION * shank_length_m)

    @classmethod
    def from_body(cls, body_mass_kg: float, height_m: float) -> LegGravity:
        """From a patient record's body mass and height (shank length 0.246 of the height)."""
        return cls.from_anthropometry(body_mass_kg, SHANK_LENGTH_PER_HEIGHT * height_m)

    def torque_nm(self, knee_angle_rad: float) -> float:
        """Gravity on the shank, positive when it flexes the knee."""
        return self.moment_nm * math.sin(self.thigh_angle_rad - knee_angle_rad)

    def shape(self, knee_angle_rad: float) -> float:
        """The gravity torque per N m of moment (the regressor of a fitted moment)."""
        return math.sin(self.thigh_angle_rad - knee_angle_rad)
