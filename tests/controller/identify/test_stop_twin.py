"""The knee torque a stop leaves, on the lockstep twin, against the design torque.

For each reaction that serves a fault class (the supervisor's table `faults.REACTIONS`, the drive's
own power-off on over-current, the drive's heartbeat-consumer reaction to a dead controller) and each
of the bench's patients, the stop is caused at phases spread over the exercise's cycle and the
physics' own spring torque is watched for the bench's 2 s. Each must stay within the orthosis'
design torque. Where the physics says it cannot (a stop that halts the worm wheel while the walker
keeps swinging: docs/safety.md, "The safe state of a stop, measured"), the case is a strict
expected failure: it fails the day such a stop stays within the design torque, so the documented
finding is re-examined.
"""

from __future__ import annotations

import pytest

from controller.contract.orthosis import ORTHOSIS
from controller.control.chain import TickOutput
from controller.identify.stop_twin import (
    CONSUMER_WINDOW_S,
    EXERCISES,
    STOP_OF_REACTION,
    TwinStop,
    run_stop,
    worst_over_cycle,
)
from controller.safety.faults import REACTIONS, FaultCode

DESIGN_TORQUE_NM = ORTHOSIS.design_torque_nm
#: Phases per cycle: the walker's third of a cycle is where a halted wheel meets the swing.
PHASES = {"walker": 3, "resisting": 2, "spastic": 2}
#: Stops that halt the worm wheel under a leg that keeps moving (docs/safety.md).
HALTS_THE_WHEEL = frozenset({TwinStop.QUICK_STOP, TwinStop.POWER_OFF, TwinStop.CONTROLLER_LOST})


def _served() -> dict[TwinStop, list[str]]:
    """Each twin stop and the fault classes it serves."""
    served: dict[TwinStop, list[str]] = {}
    for code in FaultCode:
        stop = STOP_OF_REACTION.get(REACTIONS[code])
        if stop is not None:  # the protective stop is not modelled on the twin
            served.setdefault(stop, []).append(code.value)
    served.setdefault(TwinStop.POWER_OFF, []).append("the drive's own over-current reaction")
    served.setdefault(TwinStop.CONTROLLER_LOST, []).append("controller crash (the drive's consumer)")
    return served


def _cases() -> list[object]:
    cases: list[object] = []
    for stop, faults in _served().items():
        for exercise in EXERCISES:
            marks = []
            if exercise == "walker" and stop in HALTS_THE_WHEEL:
                marks.append(
                    pytest.mark.xfail(
                        strict=True,
                        reason=f"a halted wheel under the swinging walker exceeds {DESIGN_TORQUE_NM} N m "
                        f"(serves {', '.join(faults)})",
                    )
                )
            cases.append(pytest.param(exercise, stop, id=f"{exercise}-{stop.value}", marks=marks))
    return cases


@pytest.mark.parametrize(("exercise", "stop"), _cases())
def test_the_chosen_reaction_leaves_at_most_the_design_torque_on_the_knee(
    exercise: str, stop: TwinStop
) -> None:
    worst, runs = worst_over_cycle(exercise, stop, PHASES[exercise])
    figures = ", ".join(f"{r.peak_after_nm:.1f}" for r in runs)
    assert worst.peak_after_nm <= DESIGN_TORQUE_NM, (
        f"{exercise}, {stop.value}: {worst.peak_after_nm:.1f} N m after the stop at "
        f"{worst.fault_at_s:.2f} s (phases: {figures}) > {DESIGN_TORQUE_NM} N m"
    )


@pytest.mark.parametrize("exercise", list(EXERCISES))
def test_a_second_master_taking_over_after_the_consumer_window_keeps_the_design_torque(exercise: str) -> None:
    worst, _ = worst_over_cycle(exercise, TwinStop.GUARD, PHASES[exercise])
    assert worst.peak_after_nm <= DESIGN_TORQUE_NM, (
        f"{exercise}: {worst.peak_after_nm:.1f} N m with a zero-torque loop from {CONSUMER_WINDOW_S} s on"
    )


def test_the_compliant_stop_ending_powered_off_meets_a_walker_who_keeps_walking() -> None:
    """The compliant stop's own end (power off after 3 s) halts the wheel under the walker too."""
    within = run_stop("walker", TwinStop.COMPLIANT_STOP, 1.0 / 3.0)
    beyond = run_stop("walker", TwinStop.COMPLIANT_STOP, 1.0 / 3.0, watch_s=5.0)
    assert within.peak_after_nm <= DESIGN_TORQUE_NM
    assert beyond.peak_after_nm > DESIGN_TORQUE_NM, f"{beyond.peak_after_nm:.1f} N m in 5 s"


@pytest.mark.parametrize("phase", [0.0, 1.0 / 3.0, 2.0 / 3.0])
def test_a_walkers_compliant_stop_is_not_escalated_though_its_torque_passes_a_low_trip(phase: float) -> None:
    # The zero-torque loop lags the walking leg: beyond a 0.1 N m limit's trip (1.1 N m) on most ticks,
    # always against the knee's motion; the escalation watch yields to it until the 3 s bound.
    from controller.safety.compliant_stop import COMPLIANT_STOP_MAX_S, TorquePushWatch

    trip_nm = 1.1
    watch, beyond, escalated = TorquePushWatch(), [], []

    def observe(t_s: float, tick: TickOutput) -> None:
        beyond.append(abs(tick.measured_torque_nm) > trip_nm)
        if watch.escalates(t_s, tick.measured_torque_nm, tick.knee_velocity_rad_per_s, trip_nm):
            escalated.append(t_s)

    run_stop("walker", TwinStop.COMPLIANT_STOP, phase, watch_s=COMPLIANT_STOP_MAX_S - 0.1, observe=observe)
    assert sum(beyond) > 0.5 * len(beyond), sum(beyond) / len(beyond)  # the trip is passed, often
    assert not escalated, escalated[:3]
