"""Per-tick cost of the safety supervisor: `check` + `clamp_motor_velocity_command`, and the inputs.

A nominal active tick (torque tracking, every check armed, the encoders moving, the spring check
evaluating a loading sample) is run `seconds` long in batches timed in this thread's CPU time (the
machine may be shared: wall time would count the time other processes took); the figures are the
best and the median batch, and the p99 of single calls on the wall clock (perf_counter_ns).
Anchored on the 1 kHz tick budget of issue 4: the whole tick, of which the supervisor is one part,
under 100 us at p99.

Run: `.venv/bin/python -m bench.bench_supervisor [seconds]`.
"""

from __future__ import annotations

import itertools
import sys
import time
from typing import Any

from controller.modes import ControlMode
from controller.safety.limits import SafetyLimits
from controller.safety.supervisor import SafetyInputs, SafetySupervisor
from controller.settings import ControllerSettings

Figure = dict[str, Any]

BENCH = "supervisor"
TICK_BUDGET_US = 100.0  # issue 4: compute p99 at 1 kHz
BATCH = 2000

_NOMINAL: dict[str, Any] = {
    "mode": ControlMode.TORQUE_TRACKING,
    "knee_angle_rad": 0.5,
    "knee_velocity_rad_per_s": 0.1,
    "deflection_rad": 0.05,
    "measured_torque_nm": 5.0,
    "desired_torque_nm": 5.0,
    "motor_velocity_command_rad_per_s": 0.0,
    "feedback_fresh": True,
    "time_since_drive_heartbeat_s": 0.01,
    "consecutive_overruns": 0,
    "time_since_console_s": 0.1,
    "time_since_backend_s": 0.1,
    "session_active": True,
    "enable_requested": False,
    "drive_verified": True,
    "calibration_loaded": True,
    "emcy_codes": (),
    "motor_current_a": 2.0,
    "motor_velocity_rad_per_s": 50.0,
    "feedback_wait_s": 0.004,
}


def _inputs(n: int) -> SafetyInputs:
    return SafetyInputs(**_NOMINAL, motor_position_counts=n * 30, output_position_counts=n // 3)


def run(seconds: float, **_: Any) -> list[Figure]:
    t = [100.0]
    supervisor = SafetySupervisor(SafetyLimits.from_settings(ControllerSettings()), clock=lambda: t[0])
    counter = itertools.count()
    for _i in range(10):
        t[0] += 0.005
        supervisor.check(_inputs(next(counter)))
    supervisor.enable()
    for _i in range(300):
        t[0] += 0.005
        supervisor.check(_inputs(next(counter)))
    if supervisor.state.value != "active":
        raise RuntimeError(f"the nominal tick did not reach active: {supervisor.active_fault}")
    batches: list[float] = []
    singles: list[int] = []
    build: list[float] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end or len(batches) < 3:
        prepared = [_inputs(next(counter)) for _ in range(BATCH)]
        start = time.thread_time()
        for inputs in prepared:
            t[0] += 0.005
            supervisor.check(inputs)
            supervisor.clamp_motor_velocity_command(50.0)
        batches.append((time.thread_time() - start) / BATCH)
        for inputs in [_inputs(next(counter)) for _ in range(200)]:
            t[0] += 0.005
            a = time.perf_counter_ns()
            supervisor.check(inputs)
            supervisor.clamp_motor_velocity_command(50.0)
            singles.append(time.perf_counter_ns() - a)
        start = time.thread_time()
        for n in range(BATCH):
            _inputs(n)
        build.append((time.thread_time() - start) / BATCH)
    if supervisor.active_fault is not None:
        raise RuntimeError(f"a fault latched on nominal ticks: {supervisor.active_fault.message}")
    batches.sort()
    singles.sort()
    condition = f"nominal active tick, {len(batches)} batches of {BATCH}"
    base = {"bench": BENCH, "unit": "us", "anchor": "1 kHz tick budget", "anchor_value": TICK_BUDGET_US}
    return [
        {**base, "figure": "check+clamp min", "value": batches[0] * 1e6, "condition": condition},
        {
            **base,
            "figure": "check+clamp p50",
            "value": batches[len(batches) // 2] * 1e6,
            "condition": condition,
        },
        {
            **base,
            "figure": "check+clamp p99 (single calls)",
            "value": singles[int(0.99 * (len(singles) - 1))] / 1e3,
            "condition": f"{len(singles)} single calls",
        },
        {**base, "figure": "SafetyInputs build min", "value": min(build) * 1e6, "condition": condition},
    ]


if __name__ == "__main__":
    for figure in run(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0):
        print(f"{figure['figure']}: {figure['value']:.2f} {figure['unit']} ({figure['condition']})")
