"""Loop-thread time of each link command on the real controller, beside the tick period.

The controller's commands are handled on the control loop's thread (runtime `tick()` ->
`LinkServer.poll` -> `ControllerRuntime.handle`), so a command that computes, builds or starts
something stalls the tick. As bench/bench_loop.py does, `genu sim` runs as a subprocess (a held leg)
and this process builds what `genu controller` builds (controller/app.py: EposMaster,
`connect_and_boot`, LinkServer, `build_runtime`) and runs `runtime.tick` on the DeadlineLoop in a
thread of its own. A LinkClient sends a session's commands in rounds, each kind several times:
STATUS (with a finished torque-bandwidth result in the controller, a synthetic payload of the size a
real test stores), HEARTBEAT, SET_LIMITS, LOAD_SCHEDULE with 7 phases, SET_MODE in every mode and
gait timing, SET_IMPEDANCE, SET_TORQUE_CONTROLLER to every kind, ENABLE and DISABLE, ESTOP and
RESET_FAULT, START_TEST {result} (the frequency response travels in the reply) and CALIBRATE (then
STOP).

Per command kind: the loop thread's CPU time (thread_time) in `handle()`, p50 and max, and the
whole `poll()` that carried it (take it from the link thread's queue, handle, queue the reply and
wake the link thread, which decodes requests and encodes and sends replies itself), p50 and max; wall
times are left out (the client runs in this process and takes the interpreter from the loop
thread). Anchor: one tick period; a tenth of it is the budget the issue sets for a command.

Run: `.venv/bin/genu bench commands [--seconds S]`.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.loop_stack import controller, simulated_epos
from controller.identify.controller_characterization import RESULT_FRF_POINTS, CharacterizationTest
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind, Reply
from controller.loop import DeadlineLoop

Figure = dict[str, Any]
BENCH = "commands"

#: Seven phases of the gait cycle (Perry's), percent and stiffness.
_PHASES_7 = ((0, 2, 100), (2, 12, 90), (12, 31, 80), (31, 50, 70), (50, 62, 40), (62, 87, 25), (87, 100, 30))
_SCHEDULE_7 = {
    "phases": [
        {"start_percent": a, "end_percent": b, "stiffness_nm_per_rad": k, "damping_nm_s_per_rad": 0.5}
        for a, b, k in _PHASES_7
    ]
}
_SINE = {"kind": "sine", "amplitude_nm": 2.0, "frequency_hz": 0.5}


def _round() -> list[tuple[str, CommandKind, dict[str, Any]]]:
    """One round of commands: (label, kind, args)."""
    r: list[tuple[str, CommandKind, dict[str, Any]]] = [
        ("status (with a test result)", CommandKind.STATUS, {}),
        ("heartbeat", CommandKind.HEARTBEAT, {"source": "console"}),
        ("set_limits", CommandKind.SET_LIMITS,
         {"torque_limit_nm": 10.0, "knee_min_rad": 0.0, "knee_max_rad": 1.6}),
        ("load_schedule (7 phases)", CommandKind.LOAD_SCHEDULE, {"schedule": _SCHEDULE_7}),
        ("set_mode transparent", CommandKind.SET_MODE, {"mode": "transparent"}),
        ("set_mode torque_tracking", CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": _SINE}),
        ("set_mode fixed_impedance", CommandKind.SET_MODE,
         {"mode": "fixed_impedance", "stiffness_nm_per_rad": 20.0, "damping_nm_s_per_rad": 0.5}),
        ("set_impedance", CommandKind.SET_IMPEDANCE,
         {"stiffness_nm_per_rad": 30.0, "damping_nm_s_per_rad": 0.5}),
        ("set_mode position_hold", CommandKind.SET_MODE, {"mode": "position_hold"}),
        ("set_mode variable_impedance", CommandKind.SET_MODE, {"mode": "variable_impedance"}),
        ("set_mode variable_impedance online", CommandKind.SET_MODE,
         {"mode": "variable_impedance", "gait_timing": "online"}),
    ]  # fmt: skip
    for kind in ("pi", "dob", "hinf"):
        r.append((f"set_torque_controller {kind}", CommandKind.SET_TORQUE_CONTROLLER, {"kind": kind}))
    r += [
        ("set_mode transparent", CommandKind.SET_MODE, {"mode": "transparent"}),
        ("enable", CommandKind.ENABLE, {}),
        ("disable", CommandKind.DISABLE, {}),
        ("estop", CommandKind.ESTOP, {"reason": "bench"}),
        ("reset_fault", CommandKind.RESET_FAULT, {}),
        ("start_test result (FRF in the reply)", CommandKind.START_TEST, {"result": "torque_bandwidth"}),
        ("calibrate backlash", CommandKind.CALIBRATE, {"procedure": "backlash"}),
        ("stop", CommandKind.STOP, {}),
    ]
    return r


def _synthetic_result() -> dict[str, Any]:
    n = RESULT_FRF_POINTS
    f = [0.1 * 1.03**i for i in range(n)]
    return {
        "test": "torque_bandwidth", "finished_unix_s": time.time(), "torque_controller": "hinf",
        "spring": 3, "loop_rate_hz": 200.0, "bandwidth_hz": 8.0, "frequency_hz": f,
        "magnitude_db": [-0.01 * i for i in range(n)], "phase_deg": [-0.5 * i for i in range(n)],
        "coherence": [0.99] * n, "warnings": [], "stored_in": "bench",
    }  # fmt: skip


class _Timed:
    """Loop-thread CPU time of `handle()` and of the `poll()` around it, by command label."""

    def __init__(self) -> None:
        self.label = ""
        self.handle_us: dict[str, list[float]] = {}
        self.poll_us: dict[str, list[float]] = {}
        self._handled = False

    def wrap_handle(self, handle: Callable[[CommandKind, dict[str, Any]], Reply]) -> Callable[..., Reply]:
        def timed(kind: CommandKind, args: dict[str, Any]) -> Reply:
            c0 = time.thread_time()
            reply = handle(kind, args)
            if kind is not CommandKind.ESTOP or args.get("source") == "command":
                self.handle_us.setdefault(self.label, []).append((time.thread_time() - c0) * 1e6)
                self._handled = True
            return reply

        return timed

    def wrap_poll(self, poll: Callable[[Callable[..., Reply]], int]) -> Callable[..., int]:
        def timed(handler: Callable[..., Reply]) -> int:
            self._handled = False
            c0 = time.thread_time()
            n = poll(handler)
            if self._handled:
                self.poll_us.setdefault(self.label, []).append((time.thread_time() - c0) * 1e6)
            return n

        return timed


def run(seconds: float, rate_hz: float = 200.0, **_: Any) -> list[Figure]:
    with tempfile.TemporaryDirectory(prefix="genu-bench-commands-") as tmp:
        work = Path(tmp)
        with simulated_epos(work / "sim.log") as channel, controller(channel, rate_hz, work / "cal") as ctl:
            runtime = ctl.runtime
            runtime.characterization._results[CharacterizationTest.TORQUE_BANDWIDTH] = _synthetic_result()
            timed = _Timed()
            runtime.handle = timed.wrap_handle(runtime.handle)  # type: ignore[method-assign]
            ctl.link.poll = timed.wrap_poll(ctl.link.poll)  # type: ignore[method-assign]
            loop = DeadlineLoop(rate_hz)
            thread = threading.Thread(target=loop.run, args=(runtime.tick,), name="genu-loop", daemon=True)
            thread.start()
            s = ctl.settings
            client = LinkClient(
                LinkEndpoints(s.link_command_endpoint, s.link_telemetry_endpoint, s.link_estop_endpoint)
            )
            rounds = 0
            try:
                session = {"session": "bench", "account": "bench"}
                client.request(CommandKind.OPEN_SESSION, session, timeout_s=5.0)
                end = time.monotonic() + seconds
                while time.monotonic() < end or rounds < 2:
                    for label, kind, args in _round():
                        timed.label = label
                        client.request(kind, args, timeout_s=5.0)
                        time.sleep(0.02)  # a few ticks apart, one command per poll
                    # The stopped calibration's worker ends on its own thread: until it has, the next
                    # round's configuration commands would be timed as refusals.
                    ended_by = time.monotonic() + 5.0
                    while runtime.calibration.active and time.monotonic() < ended_by:
                        time.sleep(0.02)
                    rounds += 1
            finally:
                client.close()
                loop.stop()
                thread.join(timeout=5.0)
    load = os.getloadavg()[0]
    condition = f"{rate_hz:.0f} Hz, genu sim over CAN, {rounds} rounds, loop-thread CPU, load {load:.1f}"
    base = {"bench": BENCH, "unit": "us", "condition": condition, "anchor": "tick period",
            "anchor_value": 1e6 / rate_hz}  # fmt: skip
    figures: list[Figure] = []
    for label, values in timed.handle_us.items():
        polls = timed.poll_us.get(label, [0.0])
        figures.append({**base, "figure": f"{label}: handle p50", "value": statistics.median(values)})
        figures.append({**base, "figure": f"{label}: handle max", "value": max(values)})
        figures.append({**base, "figure": f"{label}: poll p50", "value": statistics.median(polls)})
        figures.append({**base, "figure": f"{label}: poll max", "value": max(polls)})
    return figures
