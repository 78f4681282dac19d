"""What the simulated walker loads onto the orthosis (lockstep twin), the figures docs/safety.md
gives for how close a walking session comes to its torque trip: the walker's swing alone, through
the SEA's transparency, puts most of it there, so a softer schedule buys little; the browser tests'
schedules keep well clear of the trip of the limit their stack configures (15 N m, trip 18)."""

from __future__ import annotations

import pytest

from controller.errors import ConfigurationError
from controller.identify.walk_load import WalkLoad, walk_load
from controller.settings import DEVICE_TORQUE_LIMIT_NM

#: The browser tests' schedules: the therapy session's 6 / 2, the assessment's 8 / 3 N m/rad.
SCHEDULES = ((6.0, 2.0), (8.0, 3.0))


@pytest.fixture(scope="module")
def unassisted() -> WalkLoad:
    return walk_load(0.0, 0.0, torque_limit_nm=10.0)


def test_the_walkers_swing_alone_loads_the_orthosis_several_newton_metres(unassisted: WalkLoad) -> None:
    # Against a 10 N m limit's 12 N m trip: with nothing asked of it, the torque loop leaves this
    # much of the walker's swing on the spring.
    assert 6.0 <= max(unassisted.cycle_peaks_nm) <= unassisted.trip_nm - 2.0, unassisted
    assert unassisted.trip_nm == pytest.approx(12.0)


@pytest.mark.parametrize(("stance", "swing"), SCHEDULES)
def test_a_schedule_adds_little_to_what_the_walker_puts_there(
    unassisted: WalkLoad, stance: float, swing: float
) -> None:
    with_spring = walk_load(stance, swing, torque_limit_nm=10.0)
    peak = max(with_spring.cycle_peaks_nm)
    assert max(unassisted.cycle_peaks_nm) < peak <= max(unassisted.cycle_peaks_nm) + 3.0, (
        with_spring,
        unassisted,
    )


@pytest.mark.parametrize(("stance", "swing"), SCHEDULES)
def test_the_browser_tests_schedules_walk_clear_of_the_trip_of_their_stacks_limit(
    stance: float, swing: float
) -> None:
    load = walk_load(stance, swing, torque_limit_nm=DEVICE_TORQUE_LIMIT_NM)
    assert load.trip_nm == pytest.approx(18.0)
    assert max(load.cycle_peaks_nm) <= load.trip_nm - 5.0, load


def test_a_walk_too_short_to_settle_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="cycles=3"):
        walk_load(6.0, 2.0, torque_limit_nm=10.0, cycles=3)
