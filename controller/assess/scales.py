"""The clinical scales the velocity-resistance figures map to, and what the mapping cannot say.

Tardieu scale (Tardieu 1954; Boyd & Graham 1999): the angle of catch R1 at the fastest speed (V3),
the slow passive range R2 and the quality of the muscle reaction X (0 no resistance, 1 slight
resistance without a clear catch, 2 a clear catch at a precise angle then release, 3 fatigable
clonus, 4 unfatigable clonus, 5 joint immobile). Modified Ashworth scale (Bohannon & Smith 1987):
0, 1, 1+, 2, 3, 4 from the resistance felt on one passive move. Genu's thresholds are its own,
chosen on the torque estimate's resolution; they are not a validated conversion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.assess.analysis import CATCH_DETECT_NM, StrokeFigures, VelocityFit

#: A resistance growth below this over the speeds tested counts as none (N m).
SLIGHT_NM = 0.5
#: A range below this is an immobile joint (Tardieu X = 5, Ashworth 4), rad (10 degrees).
IMMOBILE_RAD = math.radians(10.0)

LIMITS = (
    "A robotic analogue, not the clinical test: the speeds are imposed by the orthosis, not by a "
    "clinician's hand; clonus (Tardieu X 3 and 4) is not detected; the modified Ashworth grade "
    "mixes neural and non-neural resistance and agrees poorly between raters, so the grade here is "
    "a pointer to the measured figures, which are what to follow over time."
)


@dataclass(frozen=True, slots=True)
class ScaleGrades:
    tardieu_x: int
    tardieu_r1_rad: float | None  # catch angle at the fastest speed
    tardieu_r2_rad: float  # slow passive limit in the stretching direction
    ashworth: str
    reason: str


def grade(
    fit: VelocityFit, fastest: StrokeFigures, extension_limit_rad: float, flexion_limit_rad: float
) -> ScaleGrades:
    """Grades for strokes that flex the knee (stretching the knee extensors)."""
    span = flexion_limit_rad - extension_limit_rad
    growth = fastest.mean_resistance_nm
    if span < IMMOBILE_RAD:
        return ScaleGrades(5, None, flexion_limit_rad, "4", f"range {math.degrees(span):.0f} deg: immobile")
    catch = fastest.catch_angle_rad
    if fit.threshold_rad_per_s is not None and catch is not None:
        # Where in the range the catch came, and how much resistance followed it.
        where = (catch - extension_limit_rad) / span
        if fastest.peak_resistance_nm < 2.0 * CATCH_DETECT_NM + SLIGHT_NM and where > 0.75:
            ashworth = "1"
        elif where > 0.5:
            ashworth = "1+"
        elif fastest.peak_resistance_nm < 5.0:
            ashworth = "2"
        else:
            ashworth = "3"
        reason = (
            f"catch at {math.degrees(catch):.0f} deg ({where:.0%} into the range), "
            f"{fastest.peak_resistance_nm:.1f} N m peak velocity-dependent resistance"
        )
        return ScaleGrades(2, catch, flexion_limit_rad, ashworth, reason)
    if growth >= SLIGHT_NM:
        reason = f"resistance grows {growth:.1f} N m at the fastest speed without a catch"
        return ScaleGrades(1, None, flexion_limit_rad, "1", reason)
    return ScaleGrades(0, None, flexion_limit_rad, "0", "no velocity-dependent resistance")
