import json
import math

import numpy as np
import pytest

from controller.contract.limits import LIMITS
from controller.control.gait_reference import PERRY_PHASES, GaitReference
from controller.control.schedule import PhaseSpec, ReferenceKind, ScheduleFollower, StiffnessSchedule
from controller.errors import CommandRejected


def test_template_is_the_papers() -> None:
    s = StiffnessSchedule.template()
    assert [(p.start_percent, p.end_percent, p.stiffness_nm_per_rad) for p in s.phases] == [
        (0.0, 60.0, 100.0),
        (60.0, 100.0, 25.0),
    ]
    assert all(p.damping_nm_s_per_rad == 0.0 for p in s.phases)
    assert s.index_at(0.59) == 0 and s.index_at(0.6) == 1 and s.index_at(0.999) == 1


def test_round_trip_through_json() -> None:
    s = StiffnessSchedule(
        (
            PhaseSpec(0.0, 12.0, 80.0, 1.0),
            PhaseSpec(12.0, 62.0, 100.0, 0.5, ReferenceKind.EQUILIBRIUM, 0.2, transition_s=0.3),
            PhaseSpec(62.0, 100.0, 25.0, 0.0),
        )
    )
    back = StiffnessSchedule.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back == s


@pytest.mark.parametrize(
    ("phases", "field", "text"),
    [
        ([], "phases", "at least one"),
        (
            [{"start_percent": 5, "end_percent": 100, "stiffness_nm_per_rad": 1, "damping_nm_s_per_rad": 0}],
            "phases[0].start_percent",
            "start at 0",
        ),
        (
            [
                {"start_percent": 0, "end_percent": 50, "stiffness_nm_per_rad": 1, "damping_nm_s_per_rad": 0},
                {
                    "start_percent": 55,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                },
            ],
            "phases[1].start_percent",
            "gap",
        ),
        (
            [
                {"start_percent": 0, "end_percent": 60, "stiffness_nm_per_rad": 1, "damping_nm_s_per_rad": 0},
                {
                    "start_percent": 55,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                },
            ],
            "phases[1].start_percent",
            "overlap",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 500,
                    "damping_nm_s_per_rad": 0,
                }
            ],
            "phases[0].stiffness_nm_per_rad",
            str(LIMITS.stiffness_nm_per_rad.high),
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": "x",
                    "damping_nm_s_per_rad": 0,
                }
            ],
            "phases[0].stiffness_nm_per_rad",
            "number",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": math.nan,
                }
            ],
            "phases[0].damping_nm_s_per_rad",
            "finite",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                    "reference": "equilibrium",
                }
            ],
            "phases[0].equilibrium_angle_rad",
            "required",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                    "reference": "wobble",
                }
            ],
            "phases[0].reference",
            "one of",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                    "colour": "red",
                }
            ],
            "phases[0].colour",
            "unknown",
        ),
        (
            [
                {
                    "start_percent": 0,
                    "end_percent": 100,
                    "stiffness_nm_per_rad": 1,
                    "damping_nm_s_per_rad": 0,
                    "transition_s": 0.0,
                }
            ],
            "phases[0].transition_s",
            "0.02",
        ),
    ],
)
def test_bad_schedules_name_the_field(phases: list[dict[str, object]], field: str, text: str) -> None:
    with pytest.raises(CommandRejected, match=text) as e:
        StiffnessSchedule.from_dict({"phases": phases})
    assert e.value.field == field


def test_follower_ramps_stiffness_without_a_torque_step() -> None:
    ref = GaitReference(cycle_time_s=2.2)
    f = ScheduleFollower(StiffnessSchedule.template(), ref)
    dt = 0.005
    ks, thetas = [], []
    for k in range(int(2.2 / dt)):
        out = f.follow((k * dt / 2.2) % 1.0, dt)
        ks.append(out.stiffness_nm_per_rad)
        thetas.append(out.reference_angle_rad)
    ks_a = np.array(ks)
    assert ks_a[0] == 100.0
    # Stance -> swing at 60 %: from 100 to 25 over 0.1 s (20 ticks), never in one jump.
    assert np.max(np.abs(np.diff(ks_a))) <= 75.0 * dt / 0.1 + 1e-9
    i60 = int(0.6 * 2.2 / dt)
    assert ks_a[i60 + 30] == 25.0
    # Trajectory reference follows the normal-gait curve.
    i72 = round(0.72 * 2.2 / dt)
    assert thetas[i72] == pytest.approx(ref.angle_rad(i72 * dt / 2.2), abs=1e-9)


def test_follower_blends_reference_to_an_equilibrium() -> None:
    ref = GaitReference()
    sched = StiffnessSchedule(
        (
            PhaseSpec(0.0, 50.0, 50.0, 0.0),
            PhaseSpec(50.0, 100.0, 50.0, 0.0, ReferenceKind.EQUILIBRIUM, 1.0, transition_s=0.2),
        )
    )
    f = ScheduleFollower(sched, ref)
    dt = 0.005
    theta = []
    for k in range(int(2.2 / dt)):
        theta.append(f.follow(k * dt / 2.2, dt).reference_angle_rad)
    jumps = np.abs(np.diff(theta))
    assert np.max(jumps) < 0.05  # the 0.85 rad change is spread over 40 ticks
    assert theta[int(0.5 * 2.2 / dt) + 50] == 1.0


def test_new_schedule_transitions_from_present_values() -> None:
    f = ScheduleFollower(StiffnessSchedule.template(), GaitReference())
    f.follow(0.1, 0.005)
    f.set_schedule(StiffnessSchedule.constant(10.0, 0.0))
    out = f.follow(0.1 + 0.005 / 2.2, 0.005)
    assert 10.0 < out.stiffness_nm_per_rad <= 100.0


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
