"""Assist-as-needed on the simulated orthosis (lockstep twin), 150 s of treadmill walking each on
the reference's timing: the walker who follows gets less support in both phases, the walker who
tires gets it back once the tiring shows, every value inside the therapist's bounds, and no torque
step when a value changes. With online gait timing (the walker sets the pace, as on the running
controller: tests/integration/test_assist_on_controller.py) 45 s show the same both ways.

No torque step: the schedule follower ramps every change of stiffness (the assist's, and between
phases of different support) over the phase's 0.2 s transition, so no tick moves the stiffness by
more than the bounds' width over 40 ticks, and the share of the desired torque's tick-to-tick change
that the stiffness change makes, |dk| |reference - knee|, stays within what walking itself moves
the desired torque in a tick (over the ticks the stiffness held, all but the largest 1 %: with
online timing the gait estimate's re-anchoring jumps)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.assist.assist_as_needed import AssistAsNeeded, AssistSettings, PhaseBounds
from controller.assist.twin import (
    BOUNDS,
    CYCLE_S,
    START_NM_PER_RAD,
    AssistedRun,
    run_assisted,
    two_phase,
)
from controller.contract.enums import GaitTiming
from controller.errors import CommandRejected
from controller.plant.fatigue import FatigueParameters
from controller.plant.patient import FatiguingParameters, WalkerPatient, fatiguing_walker

SECONDS = 150.0
#: The most a tick may move the stiffness: the widest difference the bounds allow, ramped over the
#: phase's 0.2 s transition (40 ticks at 200 Hz). A step would move it all in one tick.
RAMPED_NM_PER_RAD_PER_TICK = (BOUNDS.max_nm_per_rad - BOUNDS.min_nm_per_rad) / 40.0


@pytest.fixture(scope="module")
def walker() -> AssistedRun:
    return run_assisted(WalkerPatient(), SECONDS)


@pytest.fixture(scope="module")
def tiring() -> AssistedRun:
    return run_assisted(fatiguing_walker(), SECONDS)


def _inside_bounds(run: AssistedRun) -> None:
    for change in run.assist.changes:
        assert BOUNDS.min_nm_per_rad <= change.to_nm_per_rad <= BOUNDS.max_nm_per_rad, change
    k = run.stiffness_nm_per_rad[run.t_s > 1.0]  # after the mode's start blend
    assert k.min() >= BOUNDS.min_nm_per_rad - 1e-6 and k.max() <= BOUNDS.max_nm_per_rad + 1e-6


def _no_torque_step(run: AssistedRun) -> None:
    after = run.t_s[1:] > 1.0  # after the mode's start
    moved = np.abs(np.diff(run.stiffness_nm_per_rad))[after]
    by_support = moved * np.abs(run.error_rad[1:][after])
    by_gait = np.percentile(np.abs(np.diff(run.desired_torque_nm))[after][moved == 0.0], 99.0)
    assert moved.max() <= RAMPED_NM_PER_RAD_PER_TICK + 1e-9, moved.max()
    assert by_support.max() <= by_gait, (by_support.max(), by_gait)


def test_support_falls_while_the_walker_follows(walker: AssistedRun) -> None:
    final = walker.assist.stiffness()
    assert all(k < START_NM_PER_RAD - 5.0 for k in final), final
    _inside_bounds(walker)
    _no_torque_step(walker)


def test_support_rises_as_the_walker_tires(tiring: AssistedRun) -> None:
    changes = tiring.assist.changes
    for phase in (0, 1):
        values = [c.to_nm_per_rad for c in changes if c.phase == phase]
        lowest = min(values)
        # It first falls, as for the fresh walker, then rises well above where it was lowest.
        assert lowest < START_NM_PER_RAD and values[-1] > lowest + 20.0, (phase, lowest, values[-1])
    _inside_bounds(tiring)
    _no_torque_step(tiring)


def test_with_online_timing_the_walker_needs_less_and_the_tiring_walker_more() -> None:
    # The walker leads the estimated reference by some 40 ms: 0.04 rad rms error in swing, which
    # the update does not count (the orthosis holds the knee back there); the estimate's first
    # cycles, some seconds apart, do not adapt.
    walker = run_assisted(WalkerPatient(), 45.0, timing=GaitTiming.ONLINE)
    assert all(k < START_NM_PER_RAD - 10.0 for k in walker.assist.stiffness()), walker.assist.stiffness()
    assert walker.assist.unsteady_cycles >= 1
    tiring = run_assisted(
        fatiguing_walker(FatiguingParameters(fatigue=FatigueParameters(time_constant_s=30.0))),
        45.0,
        timing=GaitTiming.ONLINE,
    )
    assert all(k > START_NM_PER_RAD + 20.0 for k in tiring.assist.stiffness()), tiring.assist.stiffness()
    for run in (walker, tiring):
        _inside_bounds(run)
        _no_torque_step(run)


def test_every_change_is_kept_with_its_error_and_effort(tiring: AssistedRun) -> None:
    changes = tiring.assist.changes
    assert changes and all(abs(c.to_nm_per_rad - c.from_nm_per_rad) <= 5.0 + 1e-9 for c in changes)
    assert all(c.rms_error_rad > 0.0 and c.mean_effort_nm > 0.0 for c in changes)
    # What the update used is the part of the tracking error the orthosis made up.
    assert all(0.0 <= c.assisted_error_rad <= c.rms_error_rad for c in changes)
    status = tiring.assist.status()
    assert status["changes"] == len(changes) and status["stiffness_nm_per_rad"] == tiring.assist.stiffness()


def test_freeze_holds_and_reset_returns_to_the_start() -> None:
    frozen = run_assisted(WalkerPatient(), 30.0, adapt=False)
    assert frozen.assist.changes == [] and frozen.assist.stiffness() == [START_NM_PER_RAD] * 2
    moved = run_assisted(WalkerPatient(), 30.0)
    assert moved.assist.stiffness() != [START_NM_PER_RAD] * 2
    assert [p.stiffness_nm_per_rad for p in moved.assist.reset().phases] == [START_NM_PER_RAD] * 2


def test_bounds_must_hold_the_starting_stiffness_and_settings_are_checked() -> None:
    with pytest.raises(CommandRejected, match="bounds"):
        AssistAsNeeded(two_phase(40.0, 40.0), (PhaseBounds(50.0, 80.0), BOUNDS), AssistSettings())
    with pytest.raises(CommandRejected, match="bounds"):
        AssistAsNeeded(two_phase(40.0, 40.0), (BOUNDS,), AssistSettings())
    with pytest.raises(CommandRejected, match="forgetting"):
        AssistSettings(forgetting=1.5)
    with pytest.raises(CommandRejected, match="bounds"):
        PhaseBounds(30.0, 10.0)


def test_no_cycle_without_a_spring_adapts() -> None:
    # ASSIST from the start of an online session (the console allows it): the cycles before the
    # estimate locks on render no spring, their error nought by construction, and take nothing
    # away. Then the walker stops: the estimate lets go and the support holds while it stands.
    stops_at_s = 35.0
    run = run_assisted(
        WalkerPatient(), 50.0, timing=GaitTiming.ONLINE, assist_after_s=0.0, stops_at_s=stops_at_s
    )
    spring = np.flatnonzero(run.error_rad != 0.0)
    locked_s = float(run.t_s[spring[0]])
    changes = run.assist.changes
    # Not the cycle the lock-on came in, nor the one after it (it has none to be steady against).
    first = min(c.t_s for c in changes)
    assert first > locked_s + 2 * CYCLE_S - 0.5, (locked_s, changes[0])
    stopped_s = float(run.t_s[np.searchsorted(run.t_s, run.t_s[0] + stops_at_s)])
    # The cycle it stopped in may still adapt; none after it. The recorded stiffness is then one
    # phase's: progress holds while it stands (running on, it would cross into the other phase).
    assert all(c.t_s <= stopped_s + 3.0 for c in changes), [c.t_s for c in changes if c.t_s > stopped_s]
    held = run.stiffness_nm_per_rad[run.t_s > stopped_s + 3.0 + 0.2]  # a cycle, then the 0.2 s ramp
    stance, swing = run.assist.stiffness()
    assert abs(stance - swing) > 1.0, (stance, swing)  # else one phase's would not show the hold
    assert held.min() == held.max(), (held.min(), held.max())
