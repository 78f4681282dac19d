"""How long a compliant stop may run its zero-torque loop, and when its torque is the loop's own
(docs/safety.md, "Reactions")."""

from __future__ import annotations

from collections import deque

from controller.contract.orthosis import ORTHOSIS

#: A compliant stop left alone ends with the power stage off after this long: it is for the moments
#: after the stop (the leg is not held against a loaded spring), not a state to stay in (docs/safety.md).
COMPLIANT_STOP_MAX_S = 3.0
#: A free-running stop whose measured torque stands beyond the trip level this long within any
#: `COMPLIANT_STOP_ESCALATION_WINDOW_S` (the trip came from the torque loop itself, e.g. an unstable
#: one, oscillating or not) escalates to the drive's quick stop ...
COMPLIANT_STOP_TORQUE_ESCALATION_S = 0.05
COMPLIANT_STOP_ESCALATION_WINDOW_S = 0.15
#: ... not counting the ticks its torque, below the design torque, opposes a knee moving faster than
#: this: the leg drives the zero-torque loop, which lags it (a walker: 1-8 N m on 70-80 % of the
#: ticks after the stop, every one opposing), and a quick stop would halt the wheel under the walking
#: leg (23.6 N m, docs/safety.md). One output count per tick is 0.63 rad/s at 200 Hz: a count of
#: dither yields a few ticks, too few to hide a loop that pushes a held knee.
COMPLIANT_STOP_YIELDING_KNEE_SPEED_RAD_PER_S = 0.1
#: Sums of tick periods in float: 10 periods of 5 ms may fall short of 50 ms by an ulp.
_SUM_TOLERANCE_S = 1e-9
#: The most one tick credits: two periods at 200 Hz (a stalled loop's next sample is one sample).
_MAX_CREDIT_S = 0.01


def leg_drives_the_loop(measured_torque_nm: float, knee_velocity_rad_per_s: float) -> bool:
    """The torque, within the design torque, opposes the knee's motion: the device yields to the leg."""
    return (
        measured_torque_nm * knee_velocity_rad_per_s < 0.0
        and abs(knee_velocity_rad_per_s) > COMPLIANT_STOP_YIELDING_KNEE_SPEED_RAD_PER_S
        and abs(measured_torque_nm) < ORTHOSIS.design_torque_nm
    )


class TorquePushWatch:
    """The time within the last window that a compliant stop's torque stood beyond the trip without
    yielding to the leg (its ticks and their periods)."""

    __slots__ = ("_last_s", "_ticks")

    def __init__(self) -> None:
        self._ticks: deque[tuple[float, float]] = deque()  # (time, credit > 0): a window's worth
        self._last_s: float | None = None

    def reset(self) -> None:
        self._ticks.clear()
        self._last_s = None

    def escalates(
        self, now_s: float, torque_nm: float, knee_velocity_rad_per_s: float, trip_nm: float
    ) -> bool:
        """One tick of the stop: True once the torque has pushed for the escalation time."""
        last, self._last_s = self._last_s, now_s
        ticks = self._ticks
        if last is not None and now_s < last:  # a clock that went back: the record is void
            ticks.clear()
            last = None
        while ticks and ticks[0][0] <= now_s - COMPLIANT_STOP_ESCALATION_WINDOW_S:
            ticks.popleft()
        # NaN is the NON_FINITE check's.
        credit_s = 0.0 if last is None else min(now_s - last, _MAX_CREDIT_S)
        pushing = abs(torque_nm) > trip_nm and not leg_drives_the_loop(torque_nm, knee_velocity_rad_per_s)
        if pushing and credit_s > 0.0:  # a tick that credits nothing (a repeated clock) is not kept
            ticks.append((now_s, credit_s))
        pushed_s = sum(period for _, period in ticks)
        return pushed_s >= COMPLIANT_STOP_TORQUE_ESCALATION_S - _SUM_TOLERANCE_S
