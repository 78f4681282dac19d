"""Assist-as-needed within a variable-impedance session: each phase's stiffness adapts once per
gait cycle from what the orthosis had to do for the patient in that phase.

The update is the error-driven law with a forgetting factor of Emken et al. (2007, "Motor
adaptation as a greedy optimization of error and effort", J. Neurophysiol. 97: 3997), applied to
stiffness: k_{n+1} = f k_n + g e_n. The forgetting factor f < 1 takes support away; the error term
gives it back. e_n is the error the orthosis made up, not the whole tracking error: the rms over
the phase of (reference - knee) on the ticks where the interaction torque does positive work on the
knee (torque and knee velocity of one sign: the orthosis pulls the knee along), zero on the others.
A patient who does the work leads the reference or moves with it, and the orthosis then holds the
knee back or does nothing; that error is the patient's own pace (with online gait timing the
reference is only an estimate of where the patient is), not a need for support. A patient who
cannot keep up is pulled along.

Only steady gait cycles adapt: one whose duration differs from the cycle before by more than
`STEADY_CYCLE_CHANGE` is a start, a stop, a stumble or a gait estimate still finding the patient's
rhythm; the reference was then not where the patient was, and the error of that cycle says nothing
about the support the phase needs. Nor does a cycle with a tick that rendered no spring (the
reference is then the knee itself: the online gait estimate not locked on, or let go while the
patient stood; also the first tick of an engagement, at an ENABLE): its error is nought by
construction, and neither it nor the next cycle adapts.
Each change is at most `max_step_nm_per_rad` a cycle and within the phase's [min, max] the therapist
set; the schedule follower then ramps the stiffness over the
phase's transition time (controller/control/schedule.py), so the torque never steps. The whole
tracking error and the effort (mean |interaction torque| over the phase) are kept beside each change
for the therapist. Freeze holds the present values; reset goes back to the schedule the session
started with.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from controller.control.chain import TickOutput
from controller.control.schedule import StiffnessSchedule
from controller.errors import CommandRejected

#: The largest change of a gait cycle's duration from the one before for the cycle to adapt the
#: support. Healthy adults' stride time varies by about 2 % (coefficient of variation; Hausdorff
#: 2005, J. NeuroEng. Rehabil. 2: 19), so a 10 % change is several times a steady walker's.
STEADY_CYCLE_CHANGE = 0.1


@dataclass(frozen=True, slots=True)
class PhaseBounds:
    min_nm_per_rad: float
    max_nm_per_rad: float

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.min_nm_per_rad)
            and math.isfinite(self.max_nm_per_rad)
            and 0.0 <= self.min_nm_per_rad <= self.max_nm_per_rad
        ):
            raise CommandRejected(
                f"bounds [{self.min_nm_per_rad}, {self.max_nm_per_rad}] N m/rad: need 0 <= min <= max",
                field="bounds",
            )


@dataclass(frozen=True, slots=True)
class AssistSettings:
    #: f: the share of last cycle's stiffness kept when the error is zero.
    forgetting: float = 0.9
    #: g: stiffness given back per radian of rms tracking error, N m/rad per rad.
    error_gain_nm_per_rad2: float = 150.0
    #: Largest change of one phase's stiffness per gait cycle, N m/rad.
    max_step_nm_per_rad: float = 5.0

    def __post_init__(self) -> None:
        checks = (
            ("forgetting", self.forgetting, 0.5, 1.0),
            ("error_gain_nm_per_rad2", self.error_gain_nm_per_rad2, 0.0, 5000.0),
            ("max_step_nm_per_rad", self.max_step_nm_per_rad, 0.1, 50.0),
        )
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise CommandRejected(f"{name}={value}: must be finite, within [{low}, {high}]", field=name)


@dataclass(frozen=True, slots=True)
class AssistChange:
    cycle: int
    phase: int
    t_s: float
    from_nm_per_rad: float
    to_nm_per_rad: float
    #: The phase's whole rms tracking error in the cycle, rad.
    rms_error_rad: float
    #: What the update used: the rms error over the ticks the orthosis pulled the knee along, rad.
    assisted_error_rad: float
    mean_effort_nm: float


class _PhaseStats:
    __slots__ = ("assisted", "effort", "n", "sq")

    def __init__(self) -> None:
        self.n, self.sq, self.assisted, self.effort = 0, 0.0, 0.0, 0.0

    def rms(self) -> float:
        return math.sqrt(self.sq / self.n) if self.n else 0.0


class AssistAsNeeded:
    """Per-tick observer of a variable-impedance session; `observe` returns the new schedule at the
    end of a gait cycle (or None)."""

    def __init__(
        self, schedule: StiffnessSchedule, bounds: tuple[PhaseBounds, ...], settings: AssistSettings
    ) -> None:
        if len(bounds) != len(schedule.phases):
            raise CommandRejected(
                f"bounds: {len(bounds)} given for {len(schedule.phases)} phases", field="bounds"
            )
        for i, (b, p) in enumerate(zip(bounds, schedule.phases, strict=True)):
            if not b.min_nm_per_rad <= p.stiffness_nm_per_rad <= b.max_nm_per_rad:
                raise CommandRejected(
                    f"bounds[{i}]: the phase's stiffness {p.stiffness_nm_per_rad} N m/rad lies outside "
                    f"[{b.min_nm_per_rad}, {b.max_nm_per_rad}]",
                    field="bounds",
                )
        self.initial = schedule
        self.schedule = schedule
        self.bounds = bounds
        self.settings = settings
        self.frozen = False
        self.cycle = 0
        self.changes: list[AssistChange] = []
        self._stats = [_PhaseStats() for _ in schedule.phases]
        self._last_progress: float | None = None
        self._cycle_start_s: float | None = None
        self._last_duration_s: float | None = None
        self._spring_off = False  # a tick of this cycle rendered no spring (reference = knee)
        #: Whole cycles that did not adapt the support: not steady (see STEADY_CYCLE_CHANGE), or with
        #: a tick that rendered no spring, or the cycle after one.
        self.unsteady_cycles = 0
        #: Each phase's rms tracking error over the last whole cycle, rad.
        self.last_errors_rad: list[float] = [0.0] * len(schedule.phases)

    def freeze(self, frozen: bool) -> None:
        self.frozen = frozen

    def reset(self) -> StiffnessSchedule:
        """Back to the starting schedule (ramped by the follower like any change)."""
        self.schedule = self.initial
        self._stats = [_PhaseStats() for _ in self.schedule.phases]
        return self.schedule

    def stiffness(self) -> list[float]:
        return [p.stiffness_nm_per_rad for p in self.schedule.phases]

    def observe(self, out: TickOutput) -> StiffnessSchedule | None:
        progress = out.gait_progress
        last = self._last_progress
        self._last_progress = progress
        if last is not None and progress < last - 0.5:  # heel strike: a cycle ended
            return self._cycle_end(out.t_s)
        stats = self._stats[self.schedule.index_at(progress)]
        error = out.reference_angle_rad - out.knee_angle_rad
        if error == 0.0:  # exactly: theta_d taken from the knee, no spring about a reference
            self._spring_off = True
        torque = out.measured_torque_nm
        squared = error * error
        stats.n += 1
        stats.sq += squared
        if torque * out.knee_velocity_rad_per_s > 0.0:  # positive work on the knee: pulled along
            stats.assisted += squared
        stats.effort += abs(torque)
        return None

    def _cycle_end(self, t_s: float) -> StiffnessSchedule | None:
        stats, self._stats = self._stats, [_PhaseStats() for _ in self.schedule.phases]
        # The first cycle is not a whole one (the session started within it); the first whole one
        # has none before it to be steady against.
        start, before = self._cycle_start_s, self._last_duration_s
        duration = None if start is None else t_s - start
        spring_off, self._spring_off = self._spring_off, False
        if spring_off:  # this cycle does not adapt, nor the next (it has none to be steady against)
            before = None
        self._cycle_start_s, self._last_duration_s = t_s, None if spring_off else duration
        steady = (
            duration is not None
            and before is not None
            and abs(duration - before) <= STEADY_CYCLE_CHANGE * before
        )
        if duration is not None and not steady:
            self.unsteady_cycles += 1
        self.cycle += 1
        self.last_errors_rad = [st.rms() for st in stats]
        if self.frozen or not steady:
            return None
        s = self.settings
        phases = list(self.schedule.phases)
        changed = False
        for i, (phase, st, b) in enumerate(zip(phases, stats, self.bounds, strict=True)):
            if st.n == 0:
                continue
            assisted = math.sqrt(st.assisted / st.n)
            k = phase.stiffness_nm_per_rad
            target = s.forgetting * k + s.error_gain_nm_per_rad2 * assisted
            step = max(-s.max_step_nm_per_rad, min(s.max_step_nm_per_rad, target - k))
            new = max(b.min_nm_per_rad, min(b.max_nm_per_rad, k + step))
            if abs(new - k) < 1e-9:
                continue
            phases[i] = dataclasses.replace(phase, stiffness_nm_per_rad=new)
            effort = st.effort / st.n
            self.changes.append(AssistChange(self.cycle, i, t_s, k, new, st.rms(), assisted, effort))
            changed = True
        if not changed:
            return None
        self.schedule = StiffnessSchedule(tuple(phases))
        return self.schedule

    def status(self) -> dict[str, Any]:
        return {
            "active": True,
            "frozen": self.frozen,
            "cycle": self.cycle,
            "stiffness_nm_per_rad": self.stiffness(),
            "bounds": [[b.min_nm_per_rad, b.max_nm_per_rad] for b in self.bounds],
            "changes": len(self.changes),
            "unsteady_cycles": self.unsteady_cycles,
            "recent_changes": [dataclasses.asdict(c) for c in self.changes[-20:]],
        }
