"""The compliant stop's escalation watch on its own (controller/safety/compliant_stop.py); the
supervisor's use of it: test_safety_reactions.py."""

from __future__ import annotations

from controller.safety.compliant_stop import (
    COMPLIANT_STOP_ESCALATION_WINDOW_S,
    COMPLIANT_STOP_TORQUE_ESCALATION_S,
    TorquePushWatch,
)

TRIP_NM = 2.0
TICK_S = 0.005


def _ticks_to_escalate(watch: TorquePushWatch, start_s: float, torque_nm: float, velocity: float) -> int:
    for k in range(1000):
        if watch.escalates(start_s + k * TICK_S, torque_nm, velocity, TRIP_NM):
            return k
    raise AssertionError("never escalated")


def test_a_push_escalates_after_the_escalation_time_and_a_yield_only_pauses_it() -> None:
    watch = TorquePushWatch()
    # The first tick credits nothing: 50 ms of pushing is ten periods after it.
    assert _ticks_to_escalate(watch, 0.0, 3.0, 0.0) == round(COMPLIANT_STOP_TORQUE_ESCALATION_S / TICK_S)
    watch.reset()
    t = 0.0
    for k in range(6):  # 25 ms of pushing, then yielding to the leg for a while
        assert not watch.escalates(t := k * TICK_S, 3.0, 0.0, TRIP_NM)
    for k in range(1, 8):
        assert not watch.escalates(t + k * TICK_S, -3.0, 1.0, TRIP_NM)
    # The pushing before the yield still counts within the window: 25 ms more (five periods) escalates.
    assert _ticks_to_escalate(watch, t + 8 * TICK_S, 3.0, 0.0) == 4


def test_pushing_older_than_the_window_ages_out() -> None:
    watch = TorquePushWatch()
    for k in range(9):  # 40 ms of pushing
        assert not watch.escalates(k * TICK_S, 3.0, 0.0, TRIP_NM)
    quiet_until = 8 * TICK_S + COMPLIANT_STOP_ESCALATION_WINDOW_S
    t = 9 * TICK_S
    while t <= quiet_until:
        assert not watch.escalates(t, 0.5, 0.0, TRIP_NM)  # below the trip
        t += TICK_S
    assert _ticks_to_escalate(watch, t, 3.0, 0.0) == 9  # all 50 ms anew: ten periods


def test_a_stalled_loop_or_a_clock_that_goes_back_does_not_escalate_at_once() -> None:
    watch = TorquePushWatch()
    assert not watch.escalates(0.0, 3.0, 0.0, TRIP_NM)
    assert not watch.escalates(0.06, 3.0, 0.0, TRIP_NM)  # 60 ms later: credits at most 10 ms
    assert not watch.escalates(0.03, 3.0, 0.0, TRIP_NM)  # back in time: the record is void
    assert _ticks_to_escalate(watch, 0.035, 3.0, 0.0) == 9  # 50 ms from the voided record
