"""Fault injection across processes: the safety supervisor and the drive's own layer (issue 5).

Every test runs a real `genu sim` and `genu controller` connected over python-can-remote on
loopback (tests/integration/orthosis.py), injects a fault from the outside and times the reaction
from the outside: the simulator's status over its control endpoint, a passive CAN monitor on the
simulator's bus (tests/integration/can_monitor.py) and the controller's telemetry. Each test prints
its figures.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zmq

from controller.control.drive_units import RPM_PER_RAD_PER_S
from controller.device.cia402 import POWERED_STATES, Command, DriveState, decode_statusword
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import SimFault
from controller.link import codec
from controller.link.keys import load_keys
from controller.link.messages import CommandKind, Reply, TelemetrySample
from controller.link.subscriber import TelemetrySubscriber
from controller.modes import DriveKind, PatientBehaviour
from controller.safety.drive_protection import CONTROLLER_HEARTBEAT_SIZING_MS, HEARTBEAT_PERIODS_TO_TIMEOUT
from controller.safety.faults import FaultCode
from controller.safety.limits import knee_speed_to_motor_rad_per_s
from tests.integration.can_monitor import CanMonitor, gaps, percentile
from tests.integration.orthosis import DEFAULT_DRIVE, Orthosis, calibrate, running_orthosis
from tests.integration.sim_watch import SimWatch

pytestmark = pytest.mark.integration

TICK_S = 1.0 / 200.0
#: The supervisor trips on the 6th consecutive tick without a fresh TPDO set (docs/safety.md).
STALE_TICKS = 6
#: Tries to enable when faults latch with nothing injected (each one is counted and printed).
ASSIST_ATTEMPTS = 6


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _assist(
    o: Orthosis,
    signal: dict[str, object],
    min_torque_nm: float,
    spurious: list[str] | None = None,
    timeout_s: float = 8.0,
) -> TelemetrySample:
    """Torque tracking on the held leg, enabled, until the measured torque reaches min_torque_nm.

    A fault that latched with nothing injected (feedback_stale on a loaded machine) is recorded in
    `spurious` and reset, up to ASSIST_ATTEMPTS times: the tests count such faults, they never hide them.
    """
    refusals: list[str] = []
    for attempt in range(ASSIST_ATTEMPTS):
        status = o.ok(CommandKind.STATUS).data
        if status["fault"]:
            if spurious is None or attempt == ASSIST_ATTEMPTS - 1:
                raise AssertionError(f"fault {status['fault']} latched with nothing injected")
            spurious.append(str(status["fault"]))
            _reset(o, spurious=spurious)
            continue
        o.ok(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": signal})
        reply = o.command(CommandKind.ENABLE)
        if not reply.ok:
            refusals.append(reply.reason)
            time.sleep(0.1)
            continue  # e.g. a fault latched between STATUS and ENABLE: recorded on the next attempt
        try:
            return _wait_torque(o, min_torque_nm, timeout_s, int(reply.data["seq"]))
        except _Spurious:
            continue  # recorded and reset on the next attempt
    raise AssertionError(f"could not assist: spurious faults {spurious}, enable refused: {refusals}")


class _Spurious(Exception):
    pass


def _wait_torque(o: Orthosis, min_torque_nm: float, timeout_s: float, from_seq: int) -> TelemetrySample:
    """The first sample from `from_seq` on (older ones may still carry the previous fault)."""
    sample = o.wait_for(
        lambda s: (
            s.seq >= from_seq
            and (
                s.fault != ""
                or (s.drive_state == "operation_enabled" and abs(s.measured_torque_nm) >= min_torque_nm)
            )
        ),
        timeout_s,
    )
    if sample.fault:
        raise _Spurious(sample.fault)
    return sample


def _reset(o: Orthosis, timeout_s: float = 2.0, spurious: list[str] | None = None) -> None:
    """RESET_FAULT, then wait until the drive has left its fault state.

    With `spurious`, a drive that faulted again while the reset went through (its heartbeat
    consumer, just after a controller restart on a loaded machine) is counted there and reset
    again, twice at most; without it, that is a failure.
    """
    for attempt in range(3 if spurious is not None else 1):
        o.ok(CommandKind.RESET_FAULT)
        end = time.monotonic() + timeout_s
        while o.ok(CommandKind.STATUS).data["drive_state"] in ("fault", "fault_reaction_active"):
            if time.monotonic() > end:
                break
            time.sleep(0.02)
        else:
            return
        if spurious is not None:
            spurious.append(f"drive fault again after reset {attempt + 1}")
    raise AssertionError("the drive stayed in fault after a reset")


def _first_fault(o: Orthosis, timeout_s: float) -> TelemetrySample:
    return o.wait_for(lambda s: s.fault != "", timeout_s)


# ---------------------------------------------------------------------------------------- kill -9


@pytest.mark.every_drive
def test_kill_9_of_the_controller_at_15_nm_zeroes_the_drive_current_within_150_ms(
    tmp_path: Path, calibration_dir: Path, drive: DriveKind
) -> None:
    # Twelve kills per run (about 3.5 s each) keep the suite within its time; every run adds its own.
    # The other drive's heartbeat consumer is the same code: four kills there check its wiring.
    trials = 12 if drive is DEFAULT_DRIVE else 4
    env = {"GENU_TORQUE_LIMIT_NM": "15"}
    with running_orthosis(
        tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD, extra_env=env, drive=drive
    ) as o:
        o.start_console_heartbeat()
        watch = SimWatch(o.sim.endpoint)
        monitor = CanMonitor(o.can_channel)
        to_zero_ms: list[float] = []
        since_heartbeat_ms: list[float] = []
        currents_a: list[float] = []
        spurious: list[str] = []
        warm: subprocess.Popen[bytes] | None = None
        to_trip_ms: list[float] = []
        # Where a late stop comes from: a heartbeat put on the bus after the kill (sent late), or a trip
        # long after the last heartbeat on the bus (the simulated drive read it late: sim.log names the
        # delay it saw, its 0x1016 window after the heartbeat it last processed).
        late_beat_ms: list[float] = []
        trip_after_beat_ms: list[float] = []
        # How long after the power stage switched off this process first read it off: its own lateness,
        # which the figures above exclude (they are the drive's stamps, not the time of the reading).
        read_late_ms: list[float] = []
        try:
            for trial in range(trials):
                if warm is not None:
                    o.start_controller(warm, timeout_s=60.0)
                    warm = None
                    end = time.monotonic() + 2.0  # until the first TPDO set told the new controller the state
                    while o.ok(CommandKind.STATUS).data["drive_state"] == "not_ready_to_switch_on":
                        assert time.monotonic() < end, "no drive state after the restart"
                        time.sleep(0.01)
                    # The drive is still in the fault its heartbeat consumer latched: the new
                    # controller does not clear it on its own, a clinician's reset does.
                    _reset(o, spurious=spurious)
                if trial < trials - 1:
                    warm = o.warm_controller()  # imports while this trial runs; boots after the kill
                # Oscillating near the limit keeps the motor working (a held step needs almost no current).
                _assist(o, {"kind": "sine", "amplitude_nm": 14.5, "frequency_hz": 2.0}, 10.0, spurious)
                _, before = watch.until(lambda r: r.power_stage_on and abs(r.current_a) > 0.05, 2.0)
                currents_a.append(max(abs(r.current_a) for r in before))
                t_kill = o.kill_controller()
                zero, _ = watch.until(lambda r: not r.power_stage_on and r.current_a == 0.0, 2.0)
                # Timed by the drive, not by when this process got to look (on a loaded machine it is
                # descheduled for hundreds of ms): the consumer's EMCY on the bus, stamped as it was sent,
                # and the drive's own record of when its power stage switched off.
                t_trip = _emcy_after(monitor, t_kill, EposErrorCode.CAN_LIFE_GUARD)
                t_zero = zero.power_off_t_s
                assert t_kill < t_trip <= t_zero + 1e-3 and t_zero <= zero.t_s, (t_kill, t_trip, t_zero, zero)
                to_trip_ms.append((t_trip - t_kill) * 1e3)
                to_zero_ms.append((t_zero - t_kill) * 1e3)
                read_late_ms.append((zero.t_s - t_zero) * 1e3)
                # The monitor has seen the EMCY, so every heartbeat before it too (one channel, in order).
                beats = list(monitor.controller_heartbeat_t_s)
                last_beat = max(beats, default=math.nan)
                late_beat_ms.append(max(0.0, (last_beat - t_kill) * 1e3))
                trip_after_beat_ms.append((t_trip - last_beat) * 1e3)
                hb = [t for t in beats if t <= t_kill]
                since_heartbeat_ms.append((t_zero - hb[-1]) * 1e3 if hb else math.nan)
        finally:
            if warm is not None and warm.poll() is None:
                warm.kill()
                warm.wait()
            monitor.close()
            watch.close()
    window_ms = HEARTBEAT_PERIODS_TO_TIMEOUT * CONTROLLER_HEARTBEAT_SIZING_MS
    print(
        f"kill -9 at 15 N m limit ({drive.value}): {len(to_zero_ms)}/{trials} trials, kill -> zero current "
        f"median {percentile(to_zero_ms, 50):.1f} ms, max {max(to_zero_ms):.1f} ms (limit 150 ms); "
        f"kill -> consumer trip (EMCY 0x8130 on the bus) median {percentile(to_trip_ms, 50):.1f} "
        f"max {max(to_trip_ms):.1f} ms; "
        f"last controller heartbeat -> zero max {max(since_heartbeat_ms):.1f} ms "
        f"(consumer window {window_ms} ms); controller heartbeats on the bus after the kill up to "
        f"{max(late_beat_ms):.1f} ms, drive trip after the last heartbeat on the bus "
        f"max {max(trip_after_beat_ms):.1f} ms; "
        f"this process first read the current zero up to {max(read_late_ms):.1f} ms after it was; "
        f"current before the kill >= {min(currents_a):.2f} A; "
        f"faults latched with nothing injected: {spurious}"
    )
    assert len(to_zero_ms) == trials
    assert max(to_zero_ms) < 150.0, to_zero_ms


def _emcy_after(monitor: CanMonitor, t0: float, code: EposErrorCode, timeout_s: float = 2.0) -> float:
    """Bus time of the first EMCY with `code` after t0 (waiting for the monitor to receive it)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        times = [e.t_s for e in list(monitor.emcy) if e.t_s > t0 and e.code == int(code)]
        if times:
            return min(times)
        time.sleep(0.01)
    raise AssertionError(f"no EMCY 0x{int(code):04X} on the bus within {timeout_s} s")


# ------------------------------------------------------------------------------ drive and bus faults


def _stop_after(monitor: CanMonitor, t0: float, timeout_s: float = 2.0) -> float:
    """Bus time of the first sign of a stop after t0: an RPDO1 with the quick-stop controlword, or a
    TPDO1 whose statusword shows the power stage off or the drive quick-stopping."""
    stopped = {DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE} | (
        set(DriveState) - set(POWERED_STATES)
    )
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        tpdo1, _, rpdo1, _ = monitor.snapshot()
        times = [f.t_s for f in rpdo1 if f.t_s >= t0 and f.controlword == int(Command.QUICK_STOP)]
        times += [f.t_s for f in tpdo1 if f.t_s >= t0 and decode_statusword(f.statusword) in stopped]
        if times:
            return min(times)
        time.sleep(0.01)
    raise AssertionError("no stop seen on the bus")


def _run_fault(
    o: Orthosis, monitor: CanMonitor, fault: SimFault, value: float | None, spurious: list[str]
) -> tuple[TelemetrySample, float, float, float]:
    """Assist, inject, wait for the latched fault; (fault sample, t_inject, t_quick_stop, t_last_tpdo)."""
    _assist(o, {"kind": "sine", "amplitude_nm": 8.0, "frequency_hz": 1.0}, 3.0, spurious)
    o.telemetry.receive(0.0)
    t_inject = time.time()  # before the request: the reaction measured from here is an upper bound
    o.sim.inject(fault, value)
    try:
        sample = _first_fault(o, 3.0)
        t_stop = _stop_after(monitor, t_inject) if sample.fault != FaultCode.TORQUE_LIMIT else math.nan
        tpdo_before = [f.t_s for f in monitor.snapshot()[1] if f.t_s <= t_stop]
        t_last = tpdo_before[-1] if tpdo_before else math.nan
    finally:
        o.sim.clear(fault)
        time.sleep(0.1)
    _reset(o)
    return sample, t_inject, t_stop, t_last


def test_bus_loss_encoder_and_spring_faults_stop_the_device_in_bounded_time(
    tmp_path: Path, calibration_dir: Path
) -> None:
    lines: list[str] = []
    spurious: list[str] = []
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        o.start_console_heartbeat()
        with CanMonitor(o.can_channel) as monitor:
            for fault, value in ((SimFault.BUS_SILENCE, None), (SimFault.DROP_FRAMES, 1.0)):
                sample, t_inject, t_stop, t_last = _run_fault(o, monitor, fault, value, spurious)
                assert sample.fault == FaultCode.FEEDBACK_STALE, sample.fault
                # The loss is detectable once STALE_TICKS ticks passed without an answer to SYNC.
                ticks = (t_stop - t_last) / TICK_S - STALE_TICKS
                lines.append(
                    f"{fault.value}: {sample.fault}, quick stop {ticks:.1f} ticks after the loss was "
                    f"detectable ({(t_stop - t_last) * 1e3:.1f} ms after the last TPDO; limit 3 ticks)"
                )
                print(lines[-1])
                # Below -1 the stop came before the loss could be seen: a spurious stop, not this one.
                assert -1.0 <= ticks <= 3.0, lines[-1]
            for fault in (SimFault.MOTOR_ENCODER_FROZEN, SimFault.OUTPUT_ENCODER_FROZEN):
                sample, t_inject, t_stop, _ = _run_fault(o, monitor, fault, None, spurious)
                reaction_ms = (t_stop - t_inject) * 1e3
                lines.append(
                    f"{fault.value}: {sample.fault}, drive stopped (bus) {reaction_ms:.1f} ms after the "
                    f"injection request (limit 20 ms); fault in telemetry after "
                    f"{(sample.unix_time_s - t_inject) * 1e3:.1f} ms"
                )
                assert sample.fault in (FaultCode.DRIVE_EMCY, FaultCode.MOTOR_ENCODER_FROZEN,
                                        FaultCode.OUTPUT_ENCODER_FROZEN), sample.fault  # fmt: skip
                print(lines[-1])
                assert reaction_ms < 20.0, lines[-1]
    print(f"faults latched with nothing injected: {spurious}")


def test_spring_break_under_torque_tracking_stops_the_device(tmp_path: Path, calibration_dir: Path) -> None:
    """With the leg held a broken spring leaves the sensed deflection inside its plausible span; the
    motor current the loading takes does not (the spring consistency check, docs/safety.md)."""
    spurious: list[str] = []
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        o.start_console_heartbeat()
        _assist(o, {"kind": "sine", "amplitude_nm": 8.0, "frequency_hz": 1.0}, 3.0, spurious)
        o.telemetry.receive(0.0)
        t_inject = time.time()
        o.sim.inject(SimFault.SPRING_BREAK)
        sample = _first_fault(o, 3.0)
        # The protective stop ramps the torque scale to zero within stop_ramp_s (0.5 s).
        stopped = o.wait_for(lambda s: s.seq > sample.seq and s.motor_velocity_command_rpm == 0.0, 2.0)
        print(
            f"spring_break: {sample.fault} {(sample.unix_time_s - t_inject) * 1e3:.1f} ms after the "
            f"injection request, motor command zero after {(stopped.unix_time_s - t_inject) * 1e3:.1f} ms; "
            f"faults latched with nothing injected: {spurious}"
        )
        assert sample.fault == FaultCode.SPRING_TORQUE_MISMATCH, sample.fault
        assert stopped.unix_time_s - sample.unix_time_s <= 0.5 + 0.2
        status = o.ok(CommandKind.STATUS).data
        assert status["fault"] == FaultCode.SPRING_TORQUE_MISMATCH and not status["enabled"]


# ---------------------------------------------------------------------------------------- bad commands


def _not_none(value: object) -> object:
    """A patient limit may be None (no patient limit): that one is valid, so it becomes 50."""
    return 50.0 if value is None else value


def _bad_commands(count: int, seed: int) -> list[bytes]:
    """`count` requests that must all be refused: limits exceeded, non-finite, wrong types, garbage."""
    rng = random.Random(seed)
    nasty: list[object] = [
        50.0,
        -50.0,
        math.nan,
        math.inf,
        -math.inf,
        1e308,
        "10",
        [1.0],
        {"x": 1},
        True,
        None,
    ]
    makers: list[Callable[[object], dict[str, object]]] = [
        lambda v: {"kind": "set_mode", "args": {"mode": "torque_tracking",
                                                "signal": {"kind": "step", "amplitude_nm": v}}},
        lambda v: {"kind": "set_mode", "args": {"mode": "torque_tracking",
                                                "signal": {"kind": "sine", "amplitude_nm": v,
                                                           "frequency_hz": 1.0}}},
        lambda v: {"kind": "set_impedance", "args": {"stiffness_nm_per_rad": v, "damping_nm_s_per_rad": 0.5}},
        lambda v: {"kind": "set_impedance",
                   "args": {"stiffness_nm_per_rad": -5.0, "damping_nm_s_per_rad": v}},
        lambda v: {"kind": "set_limits", "args": {"torque_limit_nm": _not_none(v)}},
        lambda v: {"kind": "set_mode", "args": {"mode": "fixed_impedance", "stiffness_nm_per_rad": 1e7,
                                                "damping_nm_s_per_rad": v}},
        lambda v: {"kind": "set_mode", "args": {"mode": v}},
        lambda v: {"kind": v, "args": {}},
        lambda v: {"kind": "set_impedance", "args": v},
        lambda v: {"kind": "set_limits", "args": {"knee_speed_limit_rad_per_s": _not_none(v)}},
    ]  # fmt: skip
    out: list[bytes] = []
    for i in range(count):
        if i % 10 == 9:  # garbled bytes: random, truncated msgpack, or a map missing its id
            choice = rng.randrange(3)
            if choice == 0:
                out.append(rng.randbytes(rng.randrange(1, 64)))
            elif choice == 1:
                out.append(msgpack.packb({"id": i, "kind": "enable", "args": {}})[: rng.randrange(1, 10)])
            else:
                out.append(msgpack.packb({"kind": "set_limits", "args": {"torque_limit_nm": 50.0}}))
            continue
        message = {"id": i + 1, **rng.choice(makers)(rng.choice(nasty))}
        out.append(msgpack.packb(message))
    return out


def test_ten_thousand_bad_commands_are_refused_with_reasons_and_never_reach_the_bus(
    tmp_path: Path, calibration_dir: Path
) -> None:
    count = 10_000
    requests = _bad_commands(count, seed=5)
    limit_rpm = (
        knee_speed_to_motor_rad_per_s(4.0) * RPM_PER_RAD_PER_S
    )  # the default knee speed limit, 5730 rpm
    replies: list[Reply] = []
    samples: list[TelemetrySample] = []
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        o.start_console_heartbeat()
        with CanMonitor(o.can_channel) as monitor:
            _assist(o, {"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.5}, 2.0)
            ctx: Any = zmq.Context()
            dealer: Any = ctx.socket(zmq.DEALER)
            load_keys().connect(dealer)
            dealer.setsockopt(zmq.LINGER, 0)
            dealer.connect(o.endpoints.command)
            t0 = time.monotonic()
            sent = 0
            try:
                while len(replies) < count:
                    assert time.monotonic() - t0 < 60.0, f"only {len(replies)} replies"
                    while sent < count and sent - len(replies) < 40:  # a window within the server's HWM
                        dealer.send_multipart([b"", requests[sent]])
                        sent += 1
                    if dealer.poll(50, zmq.POLLIN):
                        while True:
                            try:
                                frames = dealer.recv_multipart(zmq.NOBLOCK)
                            except zmq.Again:
                                break
                            replies.append(codec.decode_reply(frames[-1])[1])
                    samples += o.telemetry.receive(0.0)
                flood_s = time.monotonic() - t0
                samples += o.collect(0.2)
                alive_after_commands = o.ok(CommandKind.STATUS).data
                # Garbled bytes on the emergency-stop socket: any message there is a stop request.
                estop: Any = ctx.socket(zmq.DEALER)
                load_keys().connect(estop)
                estop.setsockopt(zmq.LINGER, 0)
                estop.connect(o.endpoints.estop)
                for _ in range(200):
                    estop.send_multipart([b"", random.randbytes(random.randrange(0, 48))])
                estop_replies = 0
                end = time.monotonic() + 10.0
                while estop_replies < 200 and time.monotonic() < end:
                    if estop.poll(100, zmq.POLLIN):
                        estop.recv_multipart()
                        estop_replies += 1
                estop.close()
            finally:
                dealer.close()
                ctx.term()
            after_estop = o.ok(CommandKind.STATUS).data
            samples += o.collect(0.2)
            rpdo = monitor.snapshot()[2]
        assert o.controller_proc.poll() is None, "the controller died"
    refused = [r for r in replies if not r.ok]
    without_reason = [r for r in refused if not r.reason]
    internal = [r.reason for r in replies if "internal error" in r.reason]
    controlwords = {int(c) for c in Command}
    beyond = [f for f in rpdo if abs(f.target_velocity_rpm) > limit_rpm or f.controlword not in controlwords]
    enabled = [s for s in samples if s.drive_state == "operation_enabled"]
    torque_limit = float(alive_after_commands["torque_limit_nm"])
    over_torque = [s for s in samples if abs(s.desired_torque_nm) > torque_limit + 1e-9]
    print(
        f"bad commands: {len(replies)}/{count} answered in {flood_s:.1f} s, {len(refused)} refused, "
        f"{len(without_reason)} without a reason, {len(internal)} internal errors; {len(rpdo)} RPDO1 frames "
        f"on the bus, {len(beyond)} beyond {limit_rpm:.0f} rpm or not a CiA 402 command; "
        f"{len(over_torque)} samples with |tau_d| > {torque_limit} N m; {estop_replies}/200 garbled estops "
        f"answered, state after them {after_estop['safety_state']}/{after_estop['drive_state']}"
    )
    accepted = [msgpack.unpackb(requests[i]) for i, r in enumerate(replies) if r.ok][:5]
    assert len(replies) == count and len(refused) == count, accepted
    assert not without_reason and not internal, internal[:3]
    assert rpdo and enabled and not beyond and not over_torque
    assert alive_after_commands["safety_state"] == "active" and not alive_after_commands["fault"]
    assert estop_replies == 200 and after_estop["fault"] == FaultCode.EMERGENCY_STOP


# ---------------------------------------------------------------------------------------- backend killed


def test_backend_killed_during_a_session_stops_in_bounded_time_and_replay_recovers_every_sample(
    tmp_path: Path, calibration_dir: Path
) -> None:
    state_file = tmp_path / "backend.json"
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        e = o.endpoints
        backend = subprocess.Popen(
            [sys.executable, "-m", "tests.integration.backend_standin", e.command, e.telemetry, e.estop,
             str(state_file)],
            env={**o.env, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
        )  # fmt: skip
        try:
            end = time.monotonic() + 10.0
            while not state_file.exists() or json.loads(state_file.read_text())["last_seq"] < 0:
                assert backend.poll() is None and time.monotonic() < end, "the backend stand-in did not start"
                time.sleep(0.05)
            _assist(o, {"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.5}, 2.0)
            time.sleep(1.0)
            t_kill = time.time()
            backend.kill()
        finally:
            backend.kill()
            backend.wait()
        stored = json.loads(state_file.read_text())
        fault = _first_fault(o, 4.0)
        # A compliant stop: no torque from the fault's tick on (the torque loop keeps the knee free).
        stopped = o.wait_for(lambda s: s.desired_torque_nm == 0.0 and s.fault != "", 3.0)
        # A restarted backend resumes from what the killed one stored.
        resumed = TelemetrySubscriber(
            e.telemetry, expect_seq=stored["last_seq"] + 1, expect_stream=stored["stream_id"]
        )
        try:
            got = []
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                got += resumed.receive(0.05)
            got += resumed.fill_gaps(o.link)
            missing, lost = resumed.missing_ranges(), resumed.lost_ranges()
        finally:
            resumed.close()
    seqs = sorted(s.seq for s in got)
    expected = list(range(stored["last_seq"] + 1, seqs[-1] + 1)) if seqs else []
    fault_s = fault.unix_time_s - stored["heartbeat_s"]
    stop_s = stopped.unix_time_s - t_kill
    print(
        f"backend killed: {fault.fault} {fault_s:.2f} s after its last heartbeat (console timeout 1 s), "
        f"torque zero {stop_s:.2f} s after the kill (bound 1 s + 0.5 s); "
        f"new subscriber resumed at seq {stored['last_seq'] + 1}: {len(seqs)} samples, "
        f"{len(expected) - len(set(seqs))} missing, lost ranges {lost}, unfilled {missing}"
    )
    assert fault.fault in (FaultCode.CONSOLE_LOST, FaultCode.BACKEND_LOST)
    assert fault_s <= 1.0 + 3 * TICK_S + 0.2  # + one heartbeat period: the last may not have arrived
    assert stop_s <= 1.5 + 0.2 + 5 * TICK_S
    assert seqs == expected and not lost and not missing


# ------------------------------------------------------------------------ where stale feedback comes from


def _align(sync_t_s: list[float], samples: list[TelemetrySample]) -> list[float]:
    """Bus time of each SYNC minus the end of the controller tick that sent it, seconds.

    One SYNC per tick, one sample per tick, both contiguous: the k-th SYNC the monitor saw belongs to
    the sample seq = k + offset. The offset is the one whose median difference is smallest (the
    true one gives the transport delay, a fraction of a tick; a wrong one is off by whole ticks).
    """
    by_seq = {s.seq: s.unix_time_s for s in samples}
    first = min(by_seq)
    best: tuple[float, list[float]] = (math.inf, [])
    for offset in range(first - 400, first + 400):
        diffs = [t - by_seq[k + offset] for k, t in enumerate(sync_t_s) if k + offset in by_seq]
        if len(diffs) > len(sync_t_s) // 2:
            median = abs(percentile(diffs, 50))
            if median < best[0]:
                best = (median, diffs)
    return best[1]


def test_origin_of_stale_feedback_under_load_sync_and_tpdo_timing(
    tmp_path: Path, calibration_dir: Path
) -> None:
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        o.start_console_heartbeat()
        with CanMonitor(o.can_channel) as monitor:
            o.collect(0.2)
            monitor.clear()
            samples = o.collect(8.0)
            _, tpdo2, _, syncs = monitor.snapshot()
    assert len(syncs) > 0.9 * 8.0 * 200, f"the monitor saw only {len(syncs)} SYNCs in 8 s"
    sync_gap_ms = [g * 1e3 for g in gaps(syncs)]
    answer_ms: list[float] = []
    j = 0
    for k, t_sync in enumerate(syncs):  # the sim answers each SYNC with TPDO1 then TPDO2
        while j < len(tpdo2) and tpdo2[j].t_s < t_sync:
            j += 1
        nxt = syncs[k + 1] if k + 1 < len(syncs) else math.inf
        if j < len(tpdo2) and tpdo2[j].t_s < nxt:
            answer_ms.append((tpdo2[j].t_s - t_sync) * 1e3)
    transport_ms = [d * 1e3 for d in _align(syncs, samples)]
    period_ms = [s.period_us / 1e3 for s in samples]
    stale = sorted({s.seq for s in samples if s.fault == FaultCode.FEEDBACK_STALE})
    print(
        "stale feedback origin (8 s, 200 Hz): controller tick period p99 "
        f"{percentile(period_ms, 99):.2f} max {max(period_ms):.2f} ms; controller -> simulator bus "
        f"(SYNC) delay p50 {percentile(transport_ms, 50):.2f} p99 {percentile(transport_ms, 99):.2f} "
        f"max {max(transport_ms):.2f} ms; SYNC gaps at the simulator p99 {percentile(sync_gap_ms, 99):.2f} "
        f"max {max(sync_gap_ms):.2f} ms, {sum(g > 2 * TICK_S * 1e3 for g in sync_gap_ms)} over 2 ticks; "
        f"simulator SYNC -> TPDO2 p50 {percentile(answer_ms, 50):.2f} p99 {percentile(answer_ms, 99):.2f} "
        f"max {max(answer_ms):.2f} ms, {len(syncs) - len(answer_ms)} SYNCs answered only after the next; "
        f"feedback_stale samples: {len(stale)}"
    )
    assert transport_ms and answer_ms
