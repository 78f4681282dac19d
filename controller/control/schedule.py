"""Stiffness schedules over the gait cycle and the per-tick follower (CEP 2015 sec. 5.2).

A schedule is a list of contiguous phases covering 0-100 % of the gait cycle, each with a virtual
stiffness and damping and a reference: the normal-gait trajectory or a fixed equilibrium angle. The
paper's template is stance (0-60 %) at 100 N m/rad and swing (60-100 %) at 25 N m/rad, b_v = 0, about
the normal-gait trajectory.

The follower changes k_v, b_v and theta_d gradually over the new phase's `transition_s`, so that
entering a phase (or loading a new schedule) never steps the desired torque.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from controller.contract.gait_phases import DEFAULT_TRANSITION_S, phase_index
from controller.contract.limits import LIMITS
from controller.control.gait_reference import GaitReference
from controller.control.impedance import MAX_DAMPING_NM_S_PER_RAD, MAX_STIFFNESS_NM_PER_RAD
from controller.errors import CommandRejected
from controller.records import builder
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD

MIN_TRANSITION_S = LIMITS.transition_s.low
MAX_TRANSITION_S = LIMITS.transition_s.high
MAX_PHASES = LIMITS.schedule_phases_max
_PERCENT_TOLERANCE = 1e-6


class ReferenceKind(StrEnum):
    TRAJECTORY = "trajectory"  # follow the normal-gait reference (gait_reference.py)
    EQUILIBRIUM = "equilibrium"  # a fixed angle: a spring about a set point


def _finite_in(value: object, field: str, lo: float, hi: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRejected(f"{field}={value!r}: must be a number", field=field)
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise CommandRejected(f"{field}={v}: must be finite, within [{lo}, {hi}] {unit}", field=field)
    return v


@dataclass(frozen=True, slots=True)
class PhaseSpec:
    start_percent: float
    end_percent: float
    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    reference: ReferenceKind = ReferenceKind.TRAJECTORY
    equilibrium_angle_rad: float | None = None
    transition_s: float = DEFAULT_TRANSITION_S

    def __post_init__(self) -> None:
        _finite_in(self.start_percent, "start_percent", 0.0, 100.0, "%")
        _finite_in(self.end_percent, "end_percent", 0.0, 100.0, "%")
        if not self.end_percent > self.start_percent:
            raise CommandRejected(
                f"end_percent={self.end_percent}: must exceed start_percent={self.start_percent}",
                field="end_percent",
            )
        _finite_in(
            self.stiffness_nm_per_rad, "stiffness_nm_per_rad", 0.0, MAX_STIFFNESS_NM_PER_RAD, "N m/rad"
        )
        _finite_in(
            self.damping_nm_s_per_rad, "damping_nm_s_per_rad", 0.0, MAX_DAMPING_NM_S_PER_RAD, "N m s/rad"
        )
        if not isinstance(self.reference, ReferenceKind):
            raise CommandRejected(
                f"reference={self.reference!r}: must be one of {[k.value for k in ReferenceKind]}",
                field="reference",
            )
        if self.reference is ReferenceKind.EQUILIBRIUM:
            if self.equilibrium_angle_rad is None:
                raise CommandRejected(
                    "equilibrium_angle_rad: required when reference is 'equilibrium'",
                    field="equilibrium_angle_rad",
                )
            _finite_in(
                self.equilibrium_angle_rad,
                "equilibrium_angle_rad",
                DEVICE_KNEE_MIN_RAD,
                DEVICE_KNEE_MAX_RAD,
                "rad",
            )
        elif self.equilibrium_angle_rad is not None:
            raise CommandRejected(
                "equilibrium_angle_rad: must be null when reference is 'trajectory'",
                field="equilibrium_angle_rad",
            )
        _finite_in(self.transition_s, "transition_s", MIN_TRANSITION_S, MAX_TRANSITION_S, "s")

    def to_dict(self) -> dict[str, Any]:
        return {
            "start_percent": self.start_percent,
            "end_percent": self.end_percent,
            "stiffness_nm_per_rad": self.stiffness_nm_per_rad,
            "damping_nm_s_per_rad": self.damping_nm_s_per_rad,
            "reference": self.reference.value,
            "equilibrium_angle_rad": self.equilibrium_angle_rad,
            "transition_s": self.transition_s,
        }


_PHASE_KEYS = frozenset(PhaseSpec.__dataclass_fields__)


@dataclass(frozen=True, slots=True)
class StiffnessSchedule:
    """Contiguous phases covering 0-100 % of the gait cycle, in order."""

    phases: tuple[PhaseSpec, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.phases, tuple) or not self.phases:
            raise CommandRejected("phases: at least one phase is required", field="phases")
        if len(self.phases) > MAX_PHASES:
            raise CommandRejected(f"phases: {len(self.phases)} phases, at most {MAX_PHASES}", field="phases")
        if abs(self.phases[0].start_percent) > _PERCENT_TOLERANCE:
            raise CommandRejected(
                f"phases[0].start_percent={self.phases[0].start_percent}: the schedule must start at 0 %",
                field="phases[0].start_percent",
            )
        last = len(self.phases) - 1
        if abs(self.phases[last].end_percent - 100.0) > _PERCENT_TOLERANCE:
            raise CommandRejected(
                f"phases[{last}].end_percent={self.phases[last].end_percent}: the schedule must end at 100 %",
                field=f"phases[{last}].end_percent",
            )
        for i in range(last):
            end, start = self.phases[i].end_percent, self.phases[i + 1].start_percent
            if abs(end - start) > _PERCENT_TOLERANCE:
                kind = "overlap" if start < end else "gap"
                raise CommandRejected(
                    f"phases[{i + 1}].start_percent={start}: {kind} with phases[{i}].end_percent={end}; "
                    "phases must be contiguous",
                    field=f"phases[{i + 1}].start_percent",
                )

    @classmethod
    def template(cls) -> StiffnessSchedule:
        """CEP 2015 sec. 5.2: stance 0-60 % at K1 = 100 N m/rad, swing 60-100 % at K2 = 25, b_v = 0."""
        return cls(
            (
                PhaseSpec(0.0, 60.0, 100.0, 0.0),
                PhaseSpec(60.0, 100.0, 25.0, 0.0),
            )
        )

    @classmethod
    def constant(
        cls,
        stiffness_nm_per_rad: float,
        damping_nm_s_per_rad: float,
        equilibrium_angle_rad: float | None = None,
    ) -> StiffnessSchedule:
        """One phase over the whole cycle (fixed impedance, or position hold about an angle)."""
        ref = ReferenceKind.TRAJECTORY if equilibrium_angle_rad is None else ReferenceKind.EQUILIBRIUM
        return cls(
            (PhaseSpec(0.0, 100.0, stiffness_nm_per_rad, damping_nm_s_per_rad, ref, equilibrium_angle_rad),)
        )

    def index_at(self, progress: float) -> int:
        return phase_index([p.end_percent for p in self.phases], progress)

    def to_dict(self) -> dict[str, Any]:
        return {"phases": [p.to_dict() for p in self.phases]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StiffnessSchedule:
        """Build from the link's plain dict; every refusal names the offending field."""
        if not isinstance(data, Mapping):
            raise CommandRejected("schedule: must be an object with a 'phases' list", field="phases")
        extra = set(data) - {"phases"}
        if extra:
            raise CommandRejected(f"schedule: unknown field(s) {sorted(extra)}", field=sorted(extra)[0])
        raw = data.get("phases")
        if not isinstance(raw, Sequence) or isinstance(raw, str | bytes):
            raise CommandRejected("phases: must be a list", field="phases")
        phases: list[PhaseSpec] = []
        for i, item in enumerate(raw):
            phases.append(_phase_from_dict(item, i))
        return cls(tuple(phases))


def _phase_from_dict(item: object, i: int) -> PhaseSpec:
    where = f"phases[{i}]"
    if not isinstance(item, Mapping):
        raise CommandRejected(f"{where}: must be an object", field=where)
    extra = set(item) - _PHASE_KEYS
    if extra:
        raise CommandRejected(
            f"{where}: unknown field(s) {sorted(extra)}", field=f"{where}.{sorted(extra)[0]}"
        )
    required = ("start_percent", "end_percent", "stiffness_nm_per_rad", "damping_nm_s_per_rad")
    for key in required:
        if key not in item:
            raise CommandRejected(f"{where}.{key}: required", field=f"{where}.{key}")
    ref_raw = item.get("reference", ReferenceKind.TRAJECTORY.value)
    try:
        ref = ReferenceKind(ref_raw)
    except ValueError:
        raise CommandRejected(
            f"{where}.reference={ref_raw!r}: must be one of {[k.value for k in ReferenceKind]}",
            field=f"{where}.reference",
        ) from None
    try:
        return PhaseSpec(
            start_percent=item["start_percent"],
            end_percent=item["end_percent"],
            stiffness_nm_per_rad=item["stiffness_nm_per_rad"],
            damping_nm_s_per_rad=item["damping_nm_s_per_rad"],
            reference=ref,
            equilibrium_angle_rad=item.get("equilibrium_angle_rad"),
            transition_s=item.get("transition_s", DEFAULT_TRANSITION_S),
        )
    except CommandRejected as exc:
        field = f"{where}.{exc.field}" if exc.field else where
        raise CommandRejected(f"{where}.{exc.reason}", field=field) from None


@dataclass(frozen=True, slots=True)
class ImpedanceTarget:
    """What the impedance law uses this tick."""

    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    reference_angle_rad: float
    reference_velocity_rad_per_s: float
    phase_index: int


_make_target = builder(ImpedanceTarget)
_EQUILIBRIUM = ReferenceKind.EQUILIBRIUM
_isfinite = math.isfinite


class ScheduleFollower:
    """Per tick: the active phase's (k_v, b_v, theta_d, dtheta_d), with rate-limited transitions.

    On a phase change (or a new schedule) k_v and b_v move linearly to the new values and theta_d
    blends from where it was to the new reference, both over the new phase's `transition_s`.
    """

    # `follow` runs every tick: one evaluation of the reference for angle and velocity, the target
    # built with records.builder.
    __slots__ = (
        "_b",
        "_b_from",
        "_duration_s",
        "_elapsed_s",
        "_index",
        "_k",
        "_k_from",
        "_last",
        "_schedule",
        "_theta_from",
        "reference",
    )

    def __init__(self, schedule: StiffnessSchedule, reference: GaitReference) -> None:
        self._schedule = schedule
        self.reference = reference
        self._index: int | None = None
        self._k = 0.0
        self._b = 0.0
        self._theta_from = 0.0
        self._k_from = 0.0
        self._b_from = 0.0
        self._elapsed_s = 0.0
        self._duration_s = 0.0
        self._last: ImpedanceTarget | None = None

    @property
    def schedule(self) -> StiffnessSchedule:
        return self._schedule

    def set_schedule(self, schedule: StiffnessSchedule) -> None:
        """Replace the schedule; the next tick transitions from the present values."""
        self._schedule = schedule
        self._index = None if self._last is None else -1

    def reset(self) -> None:
        """Forget the history: the next tick starts at the active phase's values, without a ramp."""
        self._index = None
        self._last = None

    def follow(self, progress: float, dt_s: float) -> ImpedanceTarget:
        if not (_isfinite(progress) and _isfinite(dt_s) and dt_s >= 0.0):
            raise CommandRejected(
                f"progress={progress}, dt_s={dt_s}: must be finite (dt_s >= 0)", field="progress"
            )
        schedule = self._schedule
        index = schedule.index_at(progress)
        phase = schedule.phases[index]
        if phase.reference is _EQUILIBRIUM:
            theta_t = phase.equilibrium_angle_rad
            assert theta_t is not None  # validated by PhaseSpec
            dtheta_t = 0.0
        else:
            theta_t, dtheta_t = self.reference.angle_and_velocity(progress)
        last = self._last
        if self._index is None or last is None:
            # First tick: start at the phase's values.
            self._index = index
            self._duration_s = 0.0
            self._elapsed_s = 0.0
            out = _make_target(
                phase.stiffness_nm_per_rad, phase.damping_nm_s_per_rad, theta_t, dtheta_t, index
            )
            self._last = out
            return out
        if index != self._index:
            self._index = index
            self._k_from, self._b_from = last.stiffness_nm_per_rad, last.damping_nm_s_per_rad
            self._theta_from = last.reference_angle_rad
            elapsed = self._elapsed_s = 0.0
            duration = self._duration_s = phase.transition_s
        else:
            elapsed = self._elapsed_s = self._elapsed_s + dt_s
            duration = self._duration_s
        if duration > 0.0 and elapsed < duration:
            w = elapsed / duration
            k_from = self._k_from
            b_from = self._b_from
            theta_from = self._theta_from
            k = k_from + w * (phase.stiffness_nm_per_rad - k_from)
            b = b_from + w * (phase.damping_nm_s_per_rad - b_from)
            theta = theta_from + w * (theta_t - theta_from)
            # The blend's own rate plus the weighted target rate.
            dtheta = w * dtheta_t + (theta_t - theta_from) / duration
            out = _make_target(k, b, theta, dtheta, index)
        else:
            out = _make_target(
                phase.stiffness_nm_per_rad, phase.damping_nm_s_per_rad, theta_t, dtheta_t, index
            )
        self._last = out
        return out
