"""Gait progress (0..1 of the cycle) and the Perry phase, two ways.

* `TimedGaitPhase`: from the reference trajectory's own timing, as in CEP 2015 sec. 5.2 (the subject
  follows the orthosis's 2.2 s cycle).
* `OnlineGaitPhase`: for a patient who sets the pace. It anchors the cycle on the swing flexion peak,
  detected from the knee angle and velocity (velocity turning from flexion to extension while the
  angle is high in its recent range), which the normal-gait reference places at a known progress
  (about 72 %); the cycle time is the smoothed interval between peaks. Between peaks progress runs
  at the estimated rate, never goes backwards (phase-dependent schedules are not re-entered) and
  holds at the next peak's progress if the patient slows down or stops, until that peak is seen.

`measure_accuracy` compares either estimator with ground-truth progress.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.control.gait_reference import GaitReference, phase_at
from controller.errors import CommandRejected
from controller.modes import GaitPhase


@dataclass(frozen=True, slots=True)
class GaitEstimate:
    progress: float  # 0..1
    phase: GaitPhase
    cycle_time_s: float
    confident: bool  # False until the estimator has locked on to the patient's rhythm


class TimedGaitPhase:
    """Progress from the reference timing: (t - t_start) / cycle_time mod 1."""

    def __init__(self, reference: GaitReference, start_time_s: float = 0.0) -> None:
        self.reference = reference
        self._t0 = start_time_s

    def restart(self, start_time_s: float) -> None:
        self._t0 = start_time_s

    def update(self, t_s: float) -> GaitEstimate:
        p = self.reference.progress_at(t_s - self._t0)
        return GaitEstimate(p, phase_at(p), self.reference.cycle_time_s, True)


class OnlineGaitPhase:
    """Progress estimated from the knee angle and velocity (see the module docstring)."""

    def __init__(
        self,
        reference: GaitReference,
        *,
        period_smoothing: float = 0.5,
        min_cycle_time_s: float = 0.5,
        max_cycle_time_s: float = 20.0,
    ) -> None:
        if not 0.0 < period_smoothing <= 1.0:
            raise CommandRejected(
                f"period_smoothing={period_smoothing}: must lie in (0, 1]", field="period_smoothing"
            )
        self.reference = reference
        grid = np.linspace(0.0, 1.0, 1001)
        angles = np.array([reference.angle_rad(float(p)) for p in grid])
        swing = grid >= 0.5
        self.peak_progress = float(grid[swing][np.argmax(angles[swing])])
        self._alpha = period_smoothing
        self._tmin = min_cycle_time_s
        self._tmax = max_cycle_time_s
        self.reset()

    def reset(self) -> None:
        self._period = self.reference.cycle_time_s
        self._unwrapped: float | None = None  # progress in cycles, non-decreasing
        self._t_prev: float | None = None
        self._anchor_t: float | None = None
        self._anchor_p = 0.0
        self._peaks = 0
        self._v_prev = 0.0
        self._hi = -math.inf
        self._lo = math.inf
        self._armed = False

    def update(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> GaitEstimate:
        if not (
            math.isfinite(t_s) and math.isfinite(knee_angle_rad) and math.isfinite(knee_velocity_rad_per_s)
        ):
            raise CommandRejected("gait phase: non-finite time, angle or velocity", field="knee_angle_rad")
        if self._t_prev is None:
            self._t_prev = t_s
            self._unwrapped = 0.0
        dt = max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        assert self._unwrapped is not None
        # Recent range of the angle, forgetting over about two cycles.
        decay = math.exp(-dt / (2.0 * self._period))
        mid = 0.5 * (self._hi + self._lo) if math.isfinite(self._hi) else knee_angle_rad
        self._hi = (
            max(knee_angle_rad, mid + (self._hi - mid) * decay) if math.isfinite(self._hi) else knee_angle_rad
        )
        self._lo = (
            min(knee_angle_rad, mid + (self._lo - mid) * decay) if math.isfinite(self._lo) else knee_angle_rad
        )
        span = self._hi - self._lo
        high = span > 0.2 and knee_angle_rad > self._lo + 0.75 * span
        if not high:
            self._armed = True
        peak = (
            self._armed
            and high
            and self._v_prev > 0.0 >= knee_velocity_rad_per_s
            and (self._anchor_t is None or t_s - self._anchor_t > 0.5 * self._period)
        )
        self._v_prev = knee_velocity_rad_per_s
        if peak:
            self._armed = False
            if self._anchor_t is not None:
                interval = t_s - self._anchor_t
                if self._tmin <= interval <= self._tmax:
                    # The first measured interval replaces the nominal cycle time outright.
                    alpha = 1.0 if self._peaks == 1 else self._alpha
                    self._period = (1.0 - alpha) * self._period + alpha * interval
            self._anchor_t = t_s
            self._peaks += 1
            if self._peaks == 1:
                # First anchor: the peak's progress in the cycle nearest to the running estimate.
                running = self._unwrapped + dt / self._period
                self._anchor_p = round(running - self.peak_progress) + self.peak_progress
            else:
                # One swing peak per cycle: each peak is the next cycle's.
                self._anchor_p += 1.0
        if self._anchor_t is None:
            predicted = self._unwrapped + dt / self._period
        else:
            # A slower patient: hold just before the next peak rather than run into the next cycle.
            predicted = min(
                self._anchor_p + (t_s - self._anchor_t) / self._period, self._anchor_p + 1.0 - 1e-6
            )
        # Never step back: after a late peak, progress holds until the anchored estimate catches up.
        self._unwrapped = max(self._unwrapped, predicted)
        p = self._unwrapped % 1.0
        return GaitEstimate(p, phase_at(p), self._period, self._peaks >= 2)


@dataclass(frozen=True, slots=True)
class PhaseAccuracy:
    rms_progress_error: float  # cycles, circular difference
    max_progress_error: float
    phase_agreement: float  # fraction of samples with the right Perry phase


def circular_error(estimate: float, truth: float) -> float:
    """Signed difference of two progress values on the unit circle, in (-0.5, 0.5]."""
    d = (estimate - truth) % 1.0
    return d - 1.0 if d > 0.5 else d


def measure_accuracy(estimates: Sequence[float], truth: Sequence[float]) -> PhaseAccuracy:
    """Progress error and phase agreement of an estimator against ground truth."""
    if len(estimates) != len(truth) or not estimates:
        raise CommandRejected("estimates and truth must be non-empty and of equal length", field="estimates")
    err = np.array([circular_error(e, t) for e, t in zip(estimates, truth, strict=True)])
    agree = np.mean([phase_at(e) is phase_at(t) for e, t in zip(estimates, truth, strict=True)])
    return PhaseAccuracy(float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err))), float(agree))
