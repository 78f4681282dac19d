"""One validated description of the orthosis: its encoders and gear (CEP 2015 sec. 3).

The drive layer, the sensing and the safety limits take these facts from here (their module
constants are this description's values), so a different build changes one place, and a value no
orthosis can have is refused at import with the field named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.errors import ConfigurationError


@dataclass(frozen=True, slots=True)
class OrthosisDescription:
    #: Motor encoder after quadrature decoding: 1024-line magneto-resistive encoder, x4.
    motor_counts_per_rev: int = 4096
    #: Knee (output) encoder after quadrature decoding: HEDS 5540, 500 lines, x4.
    knee_counts_per_rev: int = 2000
    #: Worm gear N (HPC M1-150).
    gear_ratio: float = 150.0

    def __post_init__(self) -> None:
        for name, value in (
            ("motor_counts_per_rev", self.motor_counts_per_rev),
            ("knee_counts_per_rev", self.knee_counts_per_rev),
        ):
            whole = isinstance(value, int) and not isinstance(value, bool)
            if not whole or not 4 <= value <= 1 << 24 or value % 4:
                raise ConfigurationError(
                    f"OrthosisDescription.{name}={value!r}: must be a whole multiple of 4 "
                    "(quadrature counts) in [4, 2^24]"
                )
        if not (math.isfinite(self.gear_ratio) and 1.0 <= self.gear_ratio <= 1000.0):
            raise ConfigurationError(
                f"OrthosisDescription.gear_ratio={self.gear_ratio}: must lie in [1, 1000]"
            )

    @property
    def motor_rad_per_count(self) -> float:
        return 2.0 * math.pi / self.motor_counts_per_rev

    @property
    def knee_rad_per_count(self) -> float:
        return 2.0 * math.pi / self.knee_counts_per_rev


#: The orthosis of CEP 2015.
ORTHOSIS = OrthosisDescription()
