"""Gait progress (0..1 of the cycle) and the Perry phase, two ways.

* `TimedGaitPhase`: from the reference trajectory's own timing, as in CEP 2015 sec. 5.2 (the subject
  follows the orthosis's 2.2 s cycle).
* `OnlineGaitPhase`: for a patient who sets the pace. It anchors the cycle on the swing flexion peak,
  detected from the knee angle and velocity (velocity turning from flexion to extension while the
  angle is high in its recent range), which the normal-gait reference places at a known progress
  (about 72 %); the cycle time is the smoothed interval between peaks. Between peaks progress runs
  at the estimated rate, never goes backwards (phase-dependent schedules are not re-entered) and
  holds at the next peak's progress if the patient slows down, until that peak is seen; it starts
  again from 0 at `reset` (each ENABLE of the chain).
  It is confident (locked on) once two successive peak intervals agree within `LOCK_AGREEMENT` and
  the three peaks' heights within `LOCK_HEIGHT_AGREEMENT`: the first peak of a walk begun from
  standing is often the stance flexion (a weak first swing sets the range it is judged in), and one
  interval from it would lock on at about half the patient's cycle. Locked on, no peak
  `LOCK_LOST_AFTER_CYCLES` cycles after the last (the patient stopped or stumbled) and it lets go:
  progress holds until the resumed walk's first swing peak, and the first interval after that peak,
  if it agrees with the cycle time let go at (and the peaks' heights with the last one's), locks it
  on again (else the rule above).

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

#: Cycles after the last swing peak at which the online estimate, no peak seen, lets go of its lock:
#: half a cycle past the peak that was due. Held at that peak's progress, the reference stands at
#: the swing's flexion peak, and the spring would pull a patient who has stopped toward it.
LOCK_LOST_AFTER_CYCLES = 1.5
#: How closely two successive peak intervals must agree (a share of the first) to lock on: stride
#: time varies by about 2 % in healthy adults and a few times that after a stroke; a stance peak
#: taken for a swing peak gives intervals of about 40 % and 60 % of the cycle.
LOCK_AGREEMENT = 0.2
#: How closely three successive peaks' heights above the recent low must agree (a share of the larger
#: of each two) to lock on: two stance-to-swing intervals can agree by chance (1.61 and 1.59 s were
#: seen), but a stance flexion stands at a third or less of a swing's height once a swing has been
#: seen, and a walk's first, weak swing (0.42 rad) at about 0.7 of the next.
LOCK_HEIGHT_AGREEMENT = 0.25


@dataclass(frozen=True, slots=True)
class GaitEstimate:
    progress: float  # 0..1
    phase: GaitPhase
    cycle_time_s: float
    confident: bool  # False until the estimator has locked on to the patient's rhythm, and after a let-go


class TimedGaitPhase:
    """Progress from the reference timing: (t - t_start) / cycle_time mod 1."""

    __slots__ = ("_t0", "reference")

    def __init__(self, reference: GaitReference, start_time_s: float = 0.0) -> None:
        self.reference = reference
        self._t0 = start_time_s

    def restart(self, start_time_s: float) -> None:
        self._t0 = start_time_s

    def progress(self, t_s: float) -> float:
        """Progress 0..1 at t_s (what `update` reports, without building the estimate)."""
        # GaitReference.progress_at, inlined (same arithmetic).
        return ((t_s - self._t0) / self.reference.cycle_time_s) % 1.0

    def update(self, t_s: float) -> GaitEstimate:
        p = self.reference.progress_at(t_s - self._t0)
        return GaitEstimate(p, phase_at(p), self.reference.cycle_time_s, True)


class OnlineGaitPhase:
    """Progress estimated from the knee angle and velocity (see the module docstring)."""

    __slots__ = (
        "_alpha",
        "_anchor_p",
        "_anchor_t",
        "_armed",
        "_gate_cap",
        "_height",
        "_heights_agree",
        "_held",
        "_hi",
        "_interval",
        "_lo",
        "_locked",
        "_period",
        "_t_prev",
        "_tmax",
        "_tmin",
        "_unwrapped",
        "_v_prev",
        "peak_progress",
        "reference",
    )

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
        self._interval = 0.0  # the last peak interval, s (0: none to compare the next one with)
        self._locked = False
        self._held = False  # let go (the patient stopped): progress holds until the next peak
        self._height = 0.0  # the last peak's height above the recent low, rad (0: none)
        self._heights_agree = False  # the last peak's height agreed with the one before it
        # Not locked on, the peak gate's cycle time at most: the nominal one, or after a let-go the
        # cycle time it let go at (an unlocked interval may be a pause's).
        self._gate_cap = self.reference.cycle_time_s
        self._v_prev = 0.0
        self._hi = -math.inf
        self._lo = math.inf
        self._armed = False

    @property
    def cycle_time_s(self) -> float:
        """The estimated cycle time (the nominal one until a peak interval has been measured)."""
        return self._period

    @property
    def confident(self) -> bool:
        return self._locked

    def update(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> GaitEstimate:
        p = self.advance(t_s, knee_angle_rad, knee_velocity_rad_per_s)
        return GaitEstimate(p, phase_at(p), self._period, self._locked)

    def advance(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        """One sample: update the estimate and return the progress 0..1 (`update` without the record).

        The state is read into locals and written back once: this runs on every control tick.
        """
        isfinite = math.isfinite
        if not (isfinite(t_s) and isfinite(knee_angle_rad) and isfinite(knee_velocity_rad_per_s)):
            raise CommandRejected("gait phase: non-finite time, angle or velocity", field="knee_angle_rad")
        a = knee_angle_rad
        t_prev = self._t_prev
        if t_prev is None:
            t_prev = t_s
            self._unwrapped = 0.0
        unwrapped = self._unwrapped
        assert unwrapped is not None
        dt = t_s - t_prev
        if not dt > 0.0:  # as max(0.0, dt)
            dt = 0.0
        self._t_prev = t_s
        period = self._period
        # Recent range of the angle, forgetting over about two cycles.
        decay = math.exp(-dt / (2.0 * period))
        hi = self._hi
        lo = self._lo
        if isfinite(hi):
            mid = 0.5 * (hi + lo)
            h = mid + (hi - mid) * decay
            hi = h if h > a else a
        else:
            mid = a
            hi = a
        if isfinite(lo):
            low = mid + (lo - mid) * decay
            lo = low if low < a else a
        else:
            lo = a
        self._hi = hi
        self._lo = lo
        span = hi - lo
        high = span > 0.2 and a > lo + 0.75 * span
        if not high:
            self._armed = True
        anchor_t = self._anchor_t
        peak = (
            self._armed
            and high
            and self._v_prev > 0.0 >= knee_velocity_rad_per_s
            # Not locked on, the cycle time may be a pause's: `_gate_cap` bounds the gate.
            and (
                anchor_t is None
                or t_s - anchor_t > 0.5 * (period if self._locked else min(period, self._gate_cap))
            )
        )
        self._v_prev = knee_velocity_rad_per_s
        if peak:
            self._armed = False
            height = a - lo
            last_height = self._height
            heights_agree = self._heights_agree
            agrees = abs(height - last_height) <= LOCK_HEIGHT_AGREEMENT * max(height, last_height)
            self._height = height
            self._heights_agree = agrees
            if anchor_t is not None:
                interval = t_s - anchor_t
                if self._tmin <= interval <= self._tmax:
                    before = self._interval
                    if self._locked:
                        period = (1.0 - self._alpha) * period + self._alpha * interval
                    elif (
                        before > 0.0
                        and abs(interval - before) <= LOCK_AGREEMENT * before
                        and agrees
                        and heights_agree
                    ):
                        self._locked = True
                        period = 0.5 * (before + interval)
                    else:  # not locked on: the latest interval is the best guess
                        period = interval
                    self._period = period
                    self._interval = interval
                else:
                    self._interval = 0.0  # a gap: the next interval has none to agree with
            first = anchor_t is None
            anchor_t = t_s
            self._anchor_t = t_s
            if first:
                # First anchor: the peak's progress in the cycle nearest to the running estimate
                # (after a let-go, held just before the peak: it goes on from there).
                self._held = False
                running = unwrapped + dt / period
                self._anchor_p = round(running - self.peak_progress) + self.peak_progress
            else:
                # One swing peak per cycle: each peak is the next cycle's.
                self._anchor_p += 1.0
        if self._locked and anchor_t is not None and t_s - anchor_t > LOCK_LOST_AFTER_CYCLES * period:
            # Let go. The last cycle time is what the resumed walk's first interval must agree with
            # to lock on again; progress holds where it stood (no cycles counted while standing).
            anchor_t = None
            self._anchor_t = None
            self._interval = period
            self._locked = False
            self._held = True
            self._gate_cap = period
        if anchor_t is None:
            predicted = unwrapped if self._held else unwrapped + dt / period
        else:
            # A slower patient: hold just before the next peak rather than run into the next cycle.
            anchor_p = self._anchor_p
            predicted = anchor_p + (t_s - anchor_t) / period
            ceiling = anchor_p + 1.0 - 1e-6
            if ceiling < predicted:
                predicted = ceiling
        # Never step back: after a late peak, progress holds until the anchored estimate catches up.
        if predicted > unwrapped:
            unwrapped = predicted
        self._unwrapped = unwrapped
        return unwrapped % 1.0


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
