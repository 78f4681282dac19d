"""Normal-gait knee-angle reference and the seven gait phases.

The profile is a smooth periodic fit (Fourier series, 6 harmonics, least squares) through key points of
the normative sagittal knee-flexion curve of healthy adults at natural cadence, as tabulated by Winter
(D. A. Winter, "The biomechanics and motor control of human gait", 2nd ed., 1991) and reproduced by
Kirtley (C. Kirtley, "Clinical gait analysis: theory and practice", 2006), the source CEP 2015 sec. 5.2
interpolated for its impedance trials: about 5° at heel strike, a loading-response flexion peak of
about 18° near 15 %, about 5° at mid/terminal stance near 40 %, about 61° peak swing flexion near
72 % and back to about 5° at 100 %. The points are read from the published mean curve (± 2°); they
shape a reference for therapy, not a gait-lab norm.

Phase boundaries are those of Perry (J. Perry, "Gait analysis: normal and pathological function",
1992), initial contact merged into loading response: 0-12 % loading response, 12-31 % mid stance,
31-50 % terminal stance, 50-62 % pre-swing, 62-75 % initial swing, 75-87 % mid swing, 87-100 % terminal
swing.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from controller.errors import ConfigurationError
from controller.modes import GaitPhase

#: (percent of gait cycle, knee flexion in degrees), normative mean curve (Winter 1991 / Kirtley 2006).
NORMAL_GAIT_KEY_POINTS_DEG: tuple[tuple[float, float], ...] = (
    (0.0, 5.0),
    (5.0, 11.0),
    (10.0, 16.5),
    (15.0, 18.5),
    (20.0, 17.0),
    (25.0, 13.5),
    (30.0, 10.0),
    (35.0, 7.0),
    (40.0, 5.0),
    (45.0, 5.5),
    (50.0, 9.0),
    (55.0, 17.0),
    (60.0, 30.0),
    (65.0, 46.0),
    (70.0, 58.5),
    (72.0, 61.0),
    (75.0, 60.0),
    (80.0, 52.0),
    (85.0, 39.0),
    (90.0, 23.0),
    (95.0, 10.0),
)

HARMONICS = 6

#: Perry 1992 boundaries, percent of the gait cycle: (phase, start, end).
PERRY_PHASES: tuple[tuple[GaitPhase, float, float], ...] = (
    (GaitPhase.LOADING_RESPONSE, 0.0, 12.0),
    (GaitPhase.MID_STANCE, 12.0, 31.0),
    (GaitPhase.TERMINAL_STANCE, 31.0, 50.0),
    (GaitPhase.PRE_SWING, 50.0, 62.0),
    (GaitPhase.INITIAL_SWING, 62.0, 75.0),
    (GaitPhase.MID_SWING, 75.0, 87.0),
    (GaitPhase.TERMINAL_SWING, 87.0, 100.0),
)

#: Toe-off, the stance/swing boundary in the Perry table, percent.
TOE_OFF_PERCENT = 62.0


def _fit() -> tuple[float, tuple[float, ...], tuple[float, ...]]:
    pts = np.array(NORMAL_GAIT_KEY_POINTS_DEG)
    p = pts[:, 0] / 100.0
    y = np.radians(pts[:, 1])
    cols = [np.ones_like(p)]
    for k in range(1, HARMONICS + 1):
        cols += [np.cos(2 * np.pi * k * p), np.sin(2 * np.pi * k * p)]
    coef = np.linalg.lstsq(np.column_stack(cols), y, rcond=None)[0]
    a = tuple(float(v) for v in coef[1::2])
    b = tuple(float(v) for v in coef[2::2])
    return float(coef[0]), a, b


_A0, _A, _B = _fit()


def _raw_angle_and_slope(progress: float) -> tuple[float, float]:
    """(angle, d(angle)/d(progress) in rad per cycle) of the fitted series, from one set of harmonics.

    The impedance modes need both every tick: cos(k w) and sin(k w) are evaluated once for the two
    sums (12 trigonometric calls, not 24)."""
    w = 2.0 * math.pi * progress
    y = _A0
    slope = 0.0
    for k in range(HARMONICS):
        c = math.cos((k + 1) * w)
        s = math.sin((k + 1) * w)
        y += _A[k] * c + _B[k] * s
        slope += 2.0 * math.pi * (k + 1) * (-_A[k] * s + _B[k] * c)
    return y, slope


def _raw_angle(progress: float) -> float:
    return _raw_angle_and_slope(progress)[0]


_GRID = np.linspace(0.0, 1.0, 2001)
_RAW = np.array([_raw_angle(float(p)) for p in _GRID])
NATIVE_MIN_RAD = float(_RAW.min())
NATIVE_MAX_RAD = float(_RAW.max())
NATIVE_RANGE_RAD = NATIVE_MAX_RAD - NATIVE_MIN_RAD


def normal_knee_angle_rad(progress: float) -> float:
    """Knee flexion of the normative curve at gait progress 0..1 (periodic)."""
    return _raw_angle(progress % 1.0)


@dataclass(frozen=True, slots=True)
class GaitReference:
    """The normal-gait profile scaled to a range of motion and a cycle time.

    angle(p) = minimum_angle_rad + (raw(p) - raw_min) x range_of_motion_rad / raw_range.
    CEP 2015 sec. 5.2 used the unscaled curve with a 2.2 s cycle.
    """

    cycle_time_s: float = 2.2
    range_of_motion_rad: float = NATIVE_RANGE_RAD
    minimum_angle_rad: float = NATIVE_MIN_RAD

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cycle_time_s) and 0.5 <= self.cycle_time_s <= 20.0):
            raise ConfigurationError(f"cycle_time_s={self.cycle_time_s}: must lie in [0.5, 20] s")
        if not (math.isfinite(self.range_of_motion_rad) and 0.0 <= self.range_of_motion_rad <= 2.0):
            raise ConfigurationError(
                f"range_of_motion_rad={self.range_of_motion_rad}: must lie in [0, 2] rad"
            )
        if not (math.isfinite(self.minimum_angle_rad) and -0.09 <= self.minimum_angle_rad <= 1.5):
            raise ConfigurationError(
                f"minimum_angle_rad={self.minimum_angle_rad}: must lie in [-0.09, 1.5] rad"
            )

    @property
    def _scale(self) -> float:
        return self.range_of_motion_rad / NATIVE_RANGE_RAD

    def angle_rad(self, progress: float) -> float:
        """Knee flexion at gait progress 0..1 (wraps)."""
        return self.angle_and_velocity(progress)[0]

    def velocity_rad_per_s(self, progress: float) -> float:
        """d(angle)/dt at progress, for the configured cycle time."""
        return self.angle_and_velocity(progress)[1]

    def angle_and_velocity(self, progress: float) -> tuple[float, float]:
        """(knee flexion rad, its rate rad/s) at gait progress 0..1 (wraps), in one evaluation."""
        raw_angle, raw_slope = _raw_angle_and_slope(progress % 1.0)
        scale = self._scale
        return (
            self.minimum_angle_rad + (raw_angle - NATIVE_MIN_RAD) * scale,
            raw_slope * scale / self.cycle_time_s,
        )

    def progress_at(self, t_s: float) -> float:
        return (t_s / self.cycle_time_s) % 1.0

    def at_time(self, t_s: float) -> tuple[float, float, float]:
        """(progress, angle_rad, velocity_rad_per_s) at time t_s from the start of a cycle."""
        p = self.progress_at(t_s)
        return p, self.angle_rad(p), self.velocity_rad_per_s(p)


#: The Perry phases' end points (increasing) and the phase each bisection index names: past the last
#: end (or NaN) it is terminal swing.
_PERRY_ENDS_PERCENT = tuple(end for _phase, _start, end in PERRY_PHASES)
_PERRY_BY_INDEX = (*(phase for phase, _start, _end in PERRY_PHASES), GaitPhase.TERMINAL_SWING)


def phase_at(progress: float) -> GaitPhase:
    """Perry phase at gait progress 0..1 (wraps): the first phase whose end exceeds the progress.

    A bisection on the end points (the control chain asks every tick)."""
    return _PERRY_BY_INDEX[bisect_right(_PERRY_ENDS_PERCENT, (progress % 1.0) * 100.0)]


def phase_bounds_percent(phase: GaitPhase) -> tuple[float, float]:
    for p, start, end in PERRY_PHASES:
        if p is phase:
            return start, end
    raise ConfigurationError(f"phase={phase}: not a gait phase")  # pragma: no cover


def is_stance(phase: GaitPhase) -> bool:
    return phase in (
        GaitPhase.LOADING_RESPONSE,
        GaitPhase.MID_STANCE,
        GaitPhase.TERMINAL_STANCE,
        GaitPhase.PRE_SWING,
    )
