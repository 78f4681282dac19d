"""Assist-as-needed on the running controller against the simulated EPOS over CAN: the simulated
treadmill walker, then the walker who tires, each in a variable-impedance session it leads (online
gait timing, as the console runs it), ASSIST started on a two-phase schedule once the walk is
steady (`walk_until_steady`), as a therapist starts it. The walker's support
falls in both phases, holds when frozen and returns to the start on reset; the tiring walker's
rises in both phases as it tires (a 30 s time constant) until the upper bound holds it; every value
stays inside the bounds, and no torque step: the schedule follower ramps every change of stiffness
over the phase's 0.2 s transition, so no tick moves the recorded stiffness by more than the bounds'
width over 40 ticks, and the part of the desired torque's tick-to-tick change that the stiffness
change makes, |dk| |reference - knee|, stays within what walking itself moves the desired torque in
a tick (over the ticks the stiffness held, all but the largest 1 %: the gait estimate's re-anchoring
jumps). The stiffness the telemetry records (what the backend records) is the adapted one."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from controller.contract.enums import FaultCode
from controller.link.messages import CommandKind, TelemetrySample
from controller.modes import PatientBehaviour
from controller.plant.patient import WalkerParameters
from tests.integration.orthosis import Orthosis, calibrate, running_orthosis

pytestmark = pytest.mark.integration

START = 40.0
#: The tiring walker's: locked on a cycle later than usual (a loaded machine), it tracked 0.27 rad
#: rms at 40 N m/rad, about the 15 N m torque limit at its peaks (10-11 N m at 0.13-0.17 rad).
TIRING_START = 30.0
WALKER_CYCLE_S = WalkerParameters().gait.cycle_time_s
BOUNDS = [[10.0, 80.0], [10.0, 80.0]]
#: The most a tick may move the stiffness: the bounds' width ramped over 0.2 s at 200 Hz.
RAMPED_NM_PER_RAD_PER_TICK = (BOUNDS[0][1] - BOUNDS[0][0]) / 40.0


def _phase(start: float, end: float, stiffness_nm_per_rad: float) -> dict[str, object]:
    return {
        "start_percent": start, "end_percent": end, "stiffness_nm_per_rad": stiffness_nm_per_rad,
        "damping_nm_s_per_rad": 0.0, "reference": "trajectory", "equilibrium_angle_rad": None,
        "transition_s": 0.2,
    }  # fmt: skip


def schedule(stiffness_nm_per_rad: float) -> dict[str, object]:
    return {"phases": [_phase(0.0, 60.0, stiffness_nm_per_rad), _phase(60.0, 100.0, stiffness_nm_per_rad)]}


@pytest.fixture(scope="module")
def orthosis(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Orthosis]:
    calibration = calibrate(tmp_path_factory.mktemp("calibration"))
    with running_orthosis(
        tmp_path_factory.mktemp("orthosis"), calibration, behaviour=PatientBehaviour.HELD,
        extra_env={"GENU_TORQUE_LIMIT_NM": "15"},
    ) as o:  # fmt: skip
        o.start_console_heartbeat()
        yield o


def assist_status(o: Orthosis) -> dict[str, object]:
    status: dict[str, object] = o.ok(CommandKind.STATUS).data["assist"]
    return status


def stiffness(o: Orthosis) -> list[float]:
    values = assist_status(o)["stiffness_nm_per_rad"]
    assert isinstance(values, list)
    return [float(v) for v in values]


def walk(
    o: Orthosis,
    behaviour: PatientBehaviour,
    params: dict[str, float] | None = None,
    steady_error_rad: float | None = None,
    cycle_s: float | None = None,
    start_nm_per_rad: float = START,
) -> None:
    """A variable-impedance session on the held leg, then `behaviour` walks and sets the pace until
    the walk is steady (see `walk_until_steady`)."""
    # An earlier test on this orthosis that failed mid-session fails alone, not this one too.
    if assist_status(o)["active"]:
        o.ok(CommandKind.ASSIST, {"action": "stop"})
    if o.ok(CommandKind.STATUS).data["enabled"]:
        o.ok(CommandKind.STOP)
    o.sim.set_thigh_angle(0.0)
    o.sim.set_behaviour(PatientBehaviour.HELD)
    _until_stopped(o)  # an earlier session's STOP
    status = o.ok(CommandKind.STATUS).data
    if status["fault"] or status["drive_state"] in DRIVE_FAULT_STATES:
        _reset(o)
    o.ok(CommandKind.LOAD_SCHEDULE, {"schedule": schedule(start_nm_per_rad)})
    o.ok(CommandKind.SET_MODE, {"mode": "variable_impedance", "gait_timing": "online"})
    for attempt in range(WALK_ATTEMPTS):
        enabled_at_seq = int(o.ok(CommandKind.ENABLE).data["seq"])
        o.sim.set_behaviour(behaviour, params)
        try:
            walk_until_steady(o, steady_error_rad, cycle_s, enabled_at_seq)
            return
        except TimingFault as exc:
            # Counted and printed, never hidden: a second one fails the test.
            print(f"\nwalk {attempt + 1}: {exc}; reset and walked again")
            if attempt == WALK_ATTEMPTS - 1:
                raise AssertionError(f"timing faults in every walk, the last: {exc}") from exc
            o.sim.set_behaviour(PatientBehaviour.HELD)
            _until_stopped(o)
            _reset(o)


def _until_stopped(o: Orthosis) -> None:
    end = time.monotonic() + 5.0
    while o.ok(CommandKind.STATUS).data["safety_state"] == "stopping":
        assert time.monotonic() < end
        time.sleep(0.1)


DRIVE_FAULT_STATES = ("fault", "fault_reaction_active")


def _reset(o: Orthosis) -> None:
    """RESET_FAULT until the device is ready to enable, and stays so for 0.2 s: the drive reports
    its own fault of a bus hiccup (an EMCY) a few ticks after the controller's, which then latches
    anew. Every fault it clears is printed; three tries."""
    for attempt in range(3):
        status = o.ok(CommandKind.STATUS).data
        print(f"reset {attempt + 1}: {status['fault'] or status['drive_state']}: {status['fault_reason']}")
        o.ok(CommandKind.RESET_FAULT)
        end, ready_since = time.monotonic() + 2.0, None
        while time.monotonic() < end:
            status = o.ok(CommandKind.STATUS).data
            drive_clear = status["drive_state"] not in DRIVE_FAULT_STATES
            if status["safety_state"] == "ready" and drive_clear:
                ready_since = ready_since or time.monotonic()
                if time.monotonic() - ready_since >= 0.2:
                    return
            else:
                ready_since = None
                if status["fault"] and drive_clear:
                    break  # latched anew: reset again
            time.sleep(0.05)
    raise AssertionError({k: status[k] for k in ("safety_state", "drive_state", "fault")})


#: Faults a loaded machine latches with nothing injected (the loop or the bus late, this test's
#: console heartbeat late): with one, the walk stopped and no steady walk can follow. A drive EMCY
#: may be a real over-current, so it fails the test.
TIMING_FAULTS = frozenset({
    FaultCode.LOOP_OVERRUN, FaultCode.FEEDBACK_STALE, FaultCode.DRIVE_HEARTBEAT_LOST, FaultCode.CONSOLE_LOST,
})  # fmt: skip
WALK_ATTEMPTS = 2


class TimingFault(AssertionError):
    """A fault from TIMING_FAULTS stopped the walk."""


#: A steady walk, as a therapist waits for one before ASSIST starts: the gait estimate locked on and
#: the last `STEADY_CYCLES` gait cycles each within 10 % of the one before
#: (assist_as_needed.STEADY_CYCLE_CHANGE) and, for the walker, these and the one before within 10 %
#: of its own cycle and tracked within `WALKER_RMS_ERROR_RAD` (locked on to its rhythm it tracks
#: within 0.02-0.05 rad rms over CAN; locked on to a wrong one, 0.1-0.4).
STEADY_CYCLES = 2
WALKER_RMS_ERROR_RAD = 0.06
STEADY_WITHIN_S = 45.0


def walk_until_steady(
    o: Orthosis, error_rad: float | None, cycle_s: float | None, since_seq: int
) -> list[TelemetrySample]:
    """Walk until the walk is steady (see STEADY_CYCLES), each cycle tracked within `error_rad` and
    within 10 % of `cycle_s` if given, judged on the samples from tick `since_seq` on (the ENABLE's;
    the telemetry queue may still hold an earlier walk's); fails after `STEADY_WITHIN_S`.

    The walker's first swing, begun from a held leg, reaches a third of its range, and the stance
    flexion after it can pass for a swing peak: with one interval to go by, the estimate locked on
    at half the walker's cycle in about half the runs, the walker pulled along it for some cycles,
    and support adapted on those cycles rose two 5 N m/rad steps for a walker who needs none
    (ASSIST started after two cycles). Two agreeing intervals now lock it on; what is left of a
    walk's unsteady start is what the therapist waits out."""
    samples: list[TelemetrySample] = []
    deadline = time.monotonic() + STEADY_WITHIN_S
    cycles: list[tuple[float, float, bool]] = []
    while time.monotonic() < deadline:
        samples += [s for s in o.collect(1.0) if s.seq >= since_seq]
        faults = {s.fault for s in samples if s.fault}
        if faults:
            reason = o.ok(CommandKind.STATUS).data["fault_reason"]
            if faults <= TIMING_FAULTS:
                raise TimingFault(f"fault {sorted(faults)} while walking: {reason}")
            raise AssertionError(f"fault {sorted(faults)} while walking: {reason}")
        cycles = _whole_cycles(samples)
        last = cycles[-(STEADY_CYCLES + 1) :]
        if (
            len(last) == STEADY_CYCLES + 1
            and all(locked for _, _, locked in last)
            and all(abs(b[0] - a[0]) <= 0.1 * a[0] for a, b in itertools.pairwise(last))
            and all(
                (error_rad is None or rms <= error_rad)
                and (cycle_s is None or abs(seconds - cycle_s) <= 0.1 * cycle_s)
                for seconds, rms, _ in last
            )
        ):
            return samples
    status = o.ok(CommandKind.STATUS).data
    raise AssertionError(
        f"no steady walk within {STEADY_WITHIN_S} s: (seconds, rms error rad, locked on) {cycles}; "
        f"{len(samples)} samples; STATUS {({k: status[k] for k in ('safety_state', 'pace_locked', 'fault')})}"
    )


def _whole_cycles(samples: list[TelemetrySample]) -> list[tuple[float, float, bool]]:
    """(duration s, rms of reference - knee rad, locked on throughout) of each whole gait cycle the
    samples hold (while the estimate is not locked on, the reference is the knee itself: no spring)."""
    t = np.array([s.t_s for s in samples])
    progress = np.array([s.gait_progress for s in samples])
    error = np.array([s.reference_angle_rad - s.knee_angle_rad for s in samples])
    ends = np.flatnonzero(np.diff(progress) < -0.5) + 1  # heel strikes, as the assist finds them
    out = []
    for a, b in itertools.pairwise(ends):
        locked = not np.any(error[a:b] == 0.0)
        out.append((float(t[b] - t[a]), float(np.sqrt(np.mean(error[a:b] ** 2))), locked))
    return out


def adapt_until(o: Orthosis, done: Callable[[list[float]], bool], timeout_s: float) -> list[TelemetrySample]:
    """Telemetry from ASSIST start until `done(stiffness per phase)` (checked each second)."""
    o.ok(CommandKind.ASSIST, {"action": "start", "bounds": BOUNDS})
    samples: list[TelemetrySample] = []
    deadline = time.monotonic() + timeout_s
    while not done(stiffness(o)):
        status = o.ok(CommandKind.STATUS).data
        assert not status["fault"] and time.monotonic() < deadline, {
            k: status[k] for k in ("fault", "fault_reason", "safety_state", "assist")
        }
        samples += o.collect(1.0)
    faults = {s.fault for s in samples if s.fault}
    assert not faults, (faults, o.ok(CommandKind.STATUS).data["fault_reason"])
    return samples


def check_bounds_and_no_torque_step(samples: list[TelemetrySample]) -> tuple[float, float]:
    """Every recorded stiffness inside the bounds and ramped; returns the largest torque change a
    stiffness change made in a tick and walking's 99th percentile, N m."""
    seq = np.array([s.seq for s in samples])
    k = np.array([s.stiffness_nm_per_rad for s in samples])
    error = np.array([s.reference_angle_rad - s.knee_angle_rad for s in samples])
    tau = np.array([s.desired_torque_nm for s in samples])
    assert k.min() >= BOUNDS[0][0] - 1e-6 and k.max() <= BOUNDS[0][1] + 1e-6, (k.min(), k.max())
    ticks = np.diff(seq)
    assert ticks.min() >= 1
    moved = np.abs(np.diff(k)) / ticks
    assert moved.max() <= RAMPED_NM_PER_RAD_PER_TICK + 1e-6, moved.max()
    by_support = float((moved * np.abs(error[1:])).max())
    by_gait = float(np.percentile((np.abs(np.diff(tau)) / ticks)[moved == 0.0], 99.0))
    assert by_support <= by_gait, (by_support, by_gait)
    return by_support, by_gait


def report(
    who: str,
    o: Orthosis,
    start: float,
    final: list[float],
    seconds: float,
    by_support: float,
    by_gait: float,
) -> None:
    status = assist_status(o)
    print(
        f"\nassist on the {who} over CAN: {start} -> {[round(k, 1) for k in final]} N m/rad in "
        f"{seconds:.0f} s ({status['cycle']} cycles, {status['unsteady_cycles']} not steady); "
        f"torque change by a stiffness change <= {by_support:.3f} N m a tick (walking: {by_gait:.3f})"
    )


def test_walker_support_falls_within_bounds_freeze_and_reset(orthosis: Orthosis) -> None:
    o = orthosis
    refused = o.command(CommandKind.ASSIST, {"action": "start", "bounds": BOUNDS})
    assert not refused.ok and "variable_impedance" in refused.reason
    walk(o, PatientBehaviour.WALKER, steady_error_rad=WALKER_RMS_ERROR_RAD, cycle_s=WALKER_CYCLE_S)
    outside = o.command(CommandKind.ASSIST, {"action": "start", "bounds": [[50.0, 80.0], [10.0, 80.0]]})
    assert not outside.ok and "bounds" in outside.reason
    started = time.monotonic()
    walked = adapt_until(o, lambda ks: all(k < START - 10.0 for k in ks), timeout_s=60.0)
    final = stiffness(o)
    report("walker", o, START, final, time.monotonic() - started, *check_bounds_and_no_torque_step(walked))
    k = np.array([s.stiffness_nm_per_rad for s in walked])
    # At most one cycle's step above the start on the way down.
    assert k.max() <= START + 5.0 + 1e-6, (k.max(), assist_status(o)["recent_changes"])
    # The recorded stiffness in the last second is the adapted one, not the starting schedule.
    assert abs(float(np.median(k[-200:])) - float(np.mean(final))) < 10.0

    o.ok(CommandKind.ASSIST, {"action": "freeze"})
    held = assist_status(o)["changes"]
    o.collect(4.0)  # more than a gait cycle
    assert assist_status(o)["changes"] == held and assist_status(o)["frozen"] is True
    o.ok(CommandKind.ASSIST, {"action": "reset"})
    assert stiffness(o) == [START, START]
    recorded = o.collect(1.0)
    assert all(abs(s.stiffness_nm_per_rad - START) < 1e-6 for s in recorded[-100:])
    o.ok(CommandKind.ASSIST, {"action": "stop"})
    assert assist_status(o) == {"active": False}
    o.ok(CommandKind.STOP)


def test_tiring_walker_support_rises_within_bounds(orthosis: Orthosis) -> None:
    o = orthosis
    # Tiring from its first step, its tracking error grows as it walks (what ASSIST answers): only
    # its rhythm is waited for.
    walk(o, PatientBehaviour.FATIGUING, {"time_constant_s": 30.0}, start_nm_per_rad=TIRING_START)
    started = time.monotonic()
    top = BOUNDS[0][1]
    risen = TIRING_START + 10.0
    walked = adapt_until(o, lambda ks: max(ks) >= top - 1e-6 and min(ks) > risen, timeout_s=80.0)
    walked += o.collect(4.0)  # more than a gait cycle at the upper bound: it holds there
    final = stiffness(o)
    assert max(final) == top and min(final) > risen, final
    seconds = time.monotonic() - started
    report("tiring walker", o, TIRING_START, final, seconds, *check_bounds_and_no_torque_step(walked))
    o.ok(CommandKind.ASSIST, {"action": "stop"})
    o.ok(CommandKind.STOP)
