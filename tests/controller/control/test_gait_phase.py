import math

import numpy as np
import pytest

from controller.control.gait_phase import (
    LOCK_AGREEMENT,
    LOCK_HEIGHT_AGREEMENT,
    LOCK_LOST_AFTER_CYCLES,
    OnlineGaitPhase,
    TimedGaitPhase,
    circular_error,
    measure_accuracy,
)
from controller.control.gait_reference import GaitReference
from controller.modes import GaitPhase


def test_timed_phase_follows_the_reference_clock() -> None:
    g = TimedGaitPhase(GaitReference(cycle_time_s=2.0), start_time_s=1.0)
    e = g.update(2.5)
    assert e.progress == pytest.approx(0.75)
    assert e.phase is GaitPhase.MID_SWING


def test_circular_error() -> None:
    assert circular_error(0.02, 0.98) == pytest.approx(0.04)
    assert circular_error(0.98, 0.02) == pytest.approx(-0.04)


@pytest.mark.parametrize("cycle_time_s", [1.2, 3.0])
def test_online_estimator_locks_on_to_the_patients_pace(cycle_time_s: float) -> None:
    # The reference says 2.2 s; the patient walks at another pace, with sensor noise.
    rng = np.random.default_rng(7)
    walker = GaitReference(cycle_time_s=cycle_time_s)
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    estimates, truth = [], []
    for k in range(int(7 * cycle_time_s / dt)):
        t = k * dt
        p, a, v = walker.at_time(t + 0.3 * cycle_time_s)
        e = est.update(t, a + rng.normal(0, 0.003), v + rng.normal(0, 0.1))
        if t > 3 * cycle_time_s:
            estimates.append(e.progress)
            truth.append(p)
    acc = measure_accuracy(estimates, truth)
    # Measured: rms 0.004 / 0.003 cycles, phase agreement 0.97 / 0.98.
    assert acc.rms_progress_error < 0.015
    assert acc.max_progress_error < 0.03
    assert acc.phase_agreement > 0.93
    assert est.update(7 * cycle_time_s, 0.1, 0.0).cycle_time_s == pytest.approx(cycle_time_s, rel=0.02)


def test_online_progress_never_goes_backwards_when_the_patient_slows() -> None:
    est = OnlineGaitPhase(GaitReference(cycle_time_s=1.5))
    dt = 0.005
    t = 0.0
    last_unwrapped = 0.0
    previous = 0.0
    for cycle_time in (1.5, 1.5, 1.5, 2.5, 2.5):
        walker = GaitReference(cycle_time_s=cycle_time)
        for k in range(int(cycle_time / dt)):
            _, a, v = walker.at_time(k * dt)
            e = est.update(t, a, v)
            step = (e.progress - previous) % 1.0
            assert step < 0.5  # forward (mod 1), small
            last_unwrapped += step
            previous = e.progress
            t += dt
    assert last_unwrapped == pytest.approx(5.0, abs=0.3)


def test_no_walking_stays_unconfident() -> None:
    est = OnlineGaitPhase(GaitReference())
    e = None
    for k in range(1000):
        e = est.update(k * 0.005, 0.3, 0.0)
    assert e is not None and not e.confident


def test_a_patient_who_stops_walking_is_let_go_and_locked_on_afresh() -> None:
    # Locked on to a 2 s walk, the patient stands still at heel strike: the estimate lets go of its
    # lock 1.5 cycles after the last swing peak (the reference would hold at the swing's flexion
    # peak) and locks on again from new peaks when the walk resumes.
    walker = GaitReference(cycle_time_s=2.0)
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    t = 0.0
    peak_s = walker.cycle_time_s * est.peak_progress
    for k in range(int(3 * 2.0 / dt)):
        _, a, v = walker.at_time(k * dt)
        e = est.update(t, a, v)
        t += dt
    assert e.confident
    last_peak_s = 2 * 2.0 + peak_s
    stopped = walker.angle_rad(0.0)
    confident, progress = [], []
    while t < 12.0:
        e = est.update(t, stopped, 0.0)
        confident.append((t, e.confident))
        progress.append(e.progress)
        t += dt
    let_go = next(ts for ts, c in confident if not c)
    assert let_go == pytest.approx(last_peak_s + LOCK_LOST_AFTER_CYCLES * 2.0, abs=0.02)
    assert not confident[-1][1]
    held = [p for (ts, _), p in zip(confident, progress, strict=True) if ts >= let_go]
    assert max(held) - min(held) < 1e-6, (min(held), max(held))
    relocked = None
    for k in range(int(3 * 2.0 / dt)):
        _, a, v = walker.at_time(k * dt)
        e = est.update(t, a, v)
        progress.append(e.progress)
        if e.confident and relocked is None:
            relocked = k * dt
        t += dt
    # Through the let-go and the re-anchor at the resumed walk's first peak: forward, one tick's worth.
    steps = np.diff(progress) % 1.0
    assert steps.max() < 2 * dt / 2.0, steps.max()
    # The resumed walk's first interval agrees with the cycle time before the stop: at its second
    # swing peak. While it stood, progress held (no cycles counted).
    assert relocked == pytest.approx(2.0 + peak_s, abs=0.02)


def test_a_stride_40_percent_long_or_a_gradual_slowing_keeps_the_lock() -> None:
    # Locked on to 2 s cycles: one stride 40 % long from swing peak to swing peak (2.8 s: a 3.1 s
    # cycle, its peak at 73 % of it), then a slowing by 10 % a cycle to 2.9 s.
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    t = 0.0
    lost = []
    for i, cycle_time in enumerate((2.0, 2.0, 2.0, 2.0, 3.1, 2.0, 2.0, 2.2, 2.42, 2.66, 2.9, 2.9)):
        walker = GaitReference(cycle_time_s=cycle_time)
        for k in range(round(cycle_time / dt)):
            _, a, v = walker.at_time(k * dt)
            e = est.update(t, a, v)
            if i >= 3 and not e.confident:
                lost.append(round(t, 3))
            t += dt
    assert not lost, lost[:3]


def test_a_stance_peak_taken_for_the_first_swing_peak_does_not_lock_on_at_half_the_cycle() -> None:
    # A walk begun from standing: the first detected peak is the stance flexion (0.3 s into a 2 s
    # walk), the first interval 1.17 s. Locked on only when two intervals agree: on the 2 s cycle.
    walker = GaitReference(cycle_time_s=2.0)
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    first = None
    for k in range(round(8.0 / dt)):
        _, a, v = walker.at_time(k * dt)
        e = est.update(k * dt, a, v)
        if e.confident and first is None:
            first = (k * dt, e.cycle_time_s)
    assert first is not None and first[1] == pytest.approx(2.0, abs=0.02), first


def test_intervals_that_agree_by_chance_do_not_lock_on_without_peaks_of_one_height() -> None:
    # A weak first swing (0.42 rad), a stance flexion taken for a swing peak (0.34), then the swing
    # (1.05): the two intervals agree (1.6 s each), the heights do not. Locked on at the 3 s walk.
    bumps = [(1.0, 0.42), (2.6, 0.34), (4.2, 1.05), (7.2, 1.05), (10.2, 1.05), (13.2, 1.05)]
    width_s = 0.25
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    first = None
    for k in range(round(14.0 / dt)):
        t = k * dt
        a = sum(h * math.exp(-(((t - c) / width_s) ** 2)) for c, h in bumps)
        v = sum(-2.0 * (t - c) / width_s**2 * h * math.exp(-(((t - c) / width_s) ** 2)) for c, h in bumps)
        e = est.update(t, a, v)
        if e.confident and first is None:
            first = (round(t, 2), e.cycle_time_s)
    assert first is not None and first[1] == pytest.approx(3.0, abs=0.02), first


def _peaks_then_confident(bumps: list[tuple[float, float]], until_s: float) -> bool:
    """Gaussian flexion bumps (time s, height rad) on a still knee; locked on at `until_s`?"""
    width_s = 0.25
    est = OnlineGaitPhase(GaitReference(cycle_time_s=2.2))
    dt = 0.005
    confident = False
    for k in range(round(until_s / dt)):
        t = k * dt
        a = sum(h * math.exp(-(((t - c) / width_s) ** 2)) for c, h in bumps)
        v = sum(-2.0 * (t - c) / width_s**2 * h * math.exp(-(((t - c) / width_s) ** 2)) for c, h in bumps)
        confident = est.update(t, a, v).confident
    return confident


@pytest.mark.parametrize(("share", "locks"), [(0.9, True), (1.1, False)])
def test_two_intervals_lock_on_only_within_the_lock_agreement(share: float, locks: bool) -> None:
    # Three peaks of one height, the second interval longer than the first by `share` of the
    # agreement allowed: just inside it locks on at the third peak, just outside it does not.
    second_s = 3.0 * (1.0 + share * LOCK_AGREEMENT)
    bumps = [(1.0, 1.0), (4.0, 1.0), (4.0 + second_s, 1.0)]
    assert _peaks_then_confident(bumps, until_s=bumps[-1][0] + 0.5) is locks


@pytest.mark.parametrize(("share", "locks"), [(0.9, True), (1.1, False)])
def test_three_peaks_lock_on_only_within_the_height_agreement(share: float, locks: bool) -> None:
    # Intervals that agree; the third peak lower than the two before by `share` of the agreement.
    third_rad = 1.0 - share * LOCK_HEIGHT_AGREEMENT
    bumps = [(1.0, 1.0), (4.0, 1.0), (7.0, third_rad)]
    assert _peaks_then_confident(bumps, until_s=7.5) is locks
