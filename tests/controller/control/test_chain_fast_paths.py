"""The tick's shortcuts give the results of the functions they replace.

* chain._phase_at (a bisection on the Perry phase ends) and gait_reference.phase_at (a loop);
* ScheduleFollower.follow on a seven-phase schedule, against the phases' own values and
  StiffnessSchedule.index_at.
"""

from __future__ import annotations

import math
import random

from controller.control.chain import _phase_at
from controller.control.gait_reference import PERRY_PHASES, GaitReference, phase_at
from controller.control.schedule import PhaseSpec, ReferenceKind, ScheduleFollower, StiffnessSchedule


def test_phase_at_by_bisection_matches_the_loop() -> None:
    rng = random.Random(7)
    ends = [end / 100.0 for _phase, _start, end in PERRY_PHASES]
    edges = [0.0, -0.0, 1.0, math.nan, math.inf, -0.01, 2.999]
    edges += [e + d for e in ends for d in (-1e-12, 0.0, 1e-12)]
    for p in edges + [rng.uniform(-3.0, 3.0) for _ in range(20_000)]:
        if math.isinf(p):
            continue  # progress % 1.0 of an infinity is NaN: covered by the NaN case
        assert _phase_at(p) is phase_at(p), p


def test_follower_targets_come_from_the_active_phase() -> None:
    bounds = [(start, end) for _phase, start, end in PERRY_PHASES]
    phases = tuple(
        PhaseSpec(
            start,
            end,
            10.0 * (i + 1),
            0.5 * i,
            ReferenceKind.EQUILIBRIUM if i == 3 else ReferenceKind.TRAJECTORY,
            0.4 if i == 3 else None,
            0.05,
        )
        for i, (start, end) in enumerate(bounds)
    )
    schedule = StiffnessSchedule(phases)
    reference = GaitReference(cycle_time_s=1.5)
    follower = ScheduleFollower(schedule, reference)
    dt = 0.001
    index = None
    since_change_s = 0.0
    for k in range(4000):
        progress = (k * dt / reference.cycle_time_s) % 1.0
        target = follower.follow(progress, dt)
        expected_index = schedule.index_at(progress)
        assert target.phase_index == expected_index
        since_change_s = 0.0 if expected_index != index else since_change_s + dt
        index = expected_index
        phase = phases[expected_index]
        if k > 0 and since_change_s < phase.transition_s - 1e-9:
            continue  # ramping between phases
        assert target.stiffness_nm_per_rad == phase.stiffness_nm_per_rad
        assert target.damping_nm_s_per_rad == phase.damping_nm_s_per_rad
        if phase.reference is ReferenceKind.EQUILIBRIUM:
            assert (target.reference_angle_rad, target.reference_velocity_rad_per_s) == (0.4, 0.0)
        else:
            assert target.reference_angle_rad == reference.angle_rad(progress)
            assert target.reference_velocity_rad_per_s == reference.velocity_rad_per_s(progress)
