"""Assist-as-needed on the simulated orthosis (lockstep twin), 150 s of treadmill walking each: the
walker who follows gets less support in both phases, the walker who tires gets it back once the
tiring shows, every value inside the therapist's bounds, and no torque step when a value changes.

No torque step: each change is at most 5 N m/rad a cycle and the schedule follower ramps it over
the phase's 0.2 s transition, so over the 0.3 s after a change the desired torque may move tick to
tick no faster than it did over the same part of the cycle before (within 25 % and 0.05 N m: the
gait itself is the same from cycle to cycle, the patient's effort is not quite)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.assist.assist_as_needed import AssistAsNeeded, AssistSettings, PhaseBounds
from controller.assist.twin import BOUNDS, CYCLE_S, START_NM_PER_RAD, AssistedRun, run_assisted, two_phase
from controller.errors import CommandRejected
from controller.plant.fatiguing_walker import FatiguingWalkerPatient
from controller.plant.patient import WalkerPatient

SECONDS = 150.0


@pytest.fixture(scope="module")
def walker() -> AssistedRun:
    return run_assisted(WalkerPatient(), SECONDS)


@pytest.fixture(scope="module")
def tiring() -> AssistedRun:
    return run_assisted(FatiguingWalkerPatient(), SECONDS)


def _inside_bounds(run: AssistedRun) -> None:
    for change in run.assist.changes:
        assert BOUNDS.min_nm_per_rad <= change.to_nm_per_rad <= BOUNDS.max_nm_per_rad, change
    k = run.stiffness_nm_per_rad[run.t_s > 1.0]  # after the mode's start blend
    assert k.min() >= BOUNDS.min_nm_per_rad - 1e-6 and k.max() <= BOUNDS.max_nm_per_rad + 1e-6


def _no_torque_step(run: AssistedRun) -> None:
    rate = 1.0 / float(np.median(np.diff(run.t_s)))
    step = np.abs(np.diff(run.desired_torque_nm))
    window = round(0.3 * rate)
    cycle = round(CYCLE_S * rate)
    for t_c in sorted({c.t_s for c in run.assist.changes}):
        i = int(np.searchsorted(run.t_s, t_c))
        if i - cycle < 0 or i + window >= step.size:
            continue
        after = step[i : i + window].max()
        before = step[i - cycle : i - cycle + window].max()
        assert after <= 1.25 * before + 0.05, (t_c, after, before)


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


def test_every_change_is_kept_with_its_error_and_effort(tiring: AssistedRun) -> None:
    changes = tiring.assist.changes
    assert changes and all(abs(c.to_nm_per_rad - c.from_nm_per_rad) <= 5.0 + 1e-9 for c in changes)
    assert all(c.rms_error_rad > 0.0 and c.mean_effort_nm > 0.0 for c in changes)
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
