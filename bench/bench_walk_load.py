"""What walking loads onto the orthosis, beside the trip of the patient form's 10 N m default.

The simulated treadmill walker against a stance / swing schedule in a variable-impedance session
with the patient leading (online gait timing), the spring enabled on a standing, held leg and the
walker chosen a second later, as a therapist starts a session; the figure is the largest |measured
torque| (the controller's estimate, the one the safety supervisor trips on) over the walk, and the
gait cycle it came in. Two ways, in one run:

- on the lockstep twin (controller/identify/walk_load.py), for no stiffness at all (what the
  walker's swing puts on the SEA through its transparency) and each schedule;
- on the processes, `genu sim` and `genu controller` at 200 Hz, the bench playing the console, for
  each schedule but the empty one.

The anchor is the measured-torque trip of a 10 N m limit (12 N m): the figures show how close a
walking session on that limit comes to a protective stop. `seconds` is the walk per schedule:

    python -m bench.bench_walk_load --seconds 30
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.pair_stack import ControllerPair, HeartbeatConsole
from controller.device.sim_control import SimControlClient
from controller.identify.walk_load import CYCLE_S, HELD_S, STANCE_END_PERCENT, walk_load
from controller.link.client import LinkClient
from controller.link.messages import CommandKind
from controller.link.subscriber import TelemetrySubscriber
from controller.modes import PatientBehaviour
from controller.safety.limits import SafetyLimits
from controller.settings import ControllerSettings, load

Figure = dict[str, Any]

BENCH = "walk"
#: The patient form's default (controller/settings.py), whose trip the figures are set beside.
TORQUE_LIMIT_NM: float = ControllerSettings.model_fields["torque_limit_nm"].default
#: Stance / swing N m/rad: the browser tests' (6 / 2 the therapy session, 8 / 3 the assessment's).
SCHEDULES: tuple[tuple[float, float], ...] = ((5.0, 2.0), (6.0, 2.0), (8.0, 3.0))
RATE_HZ = 200.0


def _trip_nm() -> float:
    limits = SafetyLimits.from_settings(load(ControllerSettings, torque_limit_nm=TORQUE_LIMIT_NM))
    return limits.measured_torque_trip_nm


def _figure(figure: str, value: float, condition: str, trip_nm: float) -> Figure:
    return {
        "bench": BENCH,
        "figure": figure,
        "value": value,
        "unit": "N m",
        "condition": condition,
        "anchor": f"trip of the {TORQUE_LIMIT_NM:g} N m limit",
        "anchor_value": trip_nm,
    }


def _schedule(stance: float, swing: float) -> dict[str, Any]:
    return {
        "phases": [
            {"start_percent": 0.0, "end_percent": STANCE_END_PERCENT,
             "stiffness_nm_per_rad": stance, "damping_nm_s_per_rad": 0.0},
            {"start_percent": STANCE_END_PERCENT, "end_percent": 100.0,
             "stiffness_nm_per_rad": swing, "damping_nm_s_per_rad": 0.0},
        ]
    }  # fmt: skip


def _on_processes(stance: float, swing: float, cycles: int, workdir: Path) -> tuple[list[float], str]:
    """The largest |measured torque| per gait cycle on the processes, and any fault that ended it."""
    pair = ControllerPair(workdir, {"GENU_LOOP_RATE_HZ": f"{RATE_HZ:g}"}, PatientBehaviour.HELD)
    console = HeartbeatConsole(pair.endpoints)
    link = LinkClient(pair.endpoints)
    telemetry = TelemetrySubscriber(pair.endpoints.telemetry)
    try:
        for kind, args in (
            (CommandKind.OPEN_SESSION, {"session": "bench-walk", "account": "bench"}),
            (CommandKind.SET_LIMITS, {"torque_limit_nm": TORQUE_LIMIT_NM}),
            (CommandKind.LOAD_SCHEDULE, {"schedule": _schedule(stance, swing)}),
            (CommandKind.SET_MODE, {"mode": "variable_impedance", "gait_timing": "online"}),
            (CommandKind.ENABLE, None),
        ):
            reply = link.request(kind, args, timeout_s=5.0)
            if not reply.ok:
                raise RuntimeError(f"{kind.value} refused: {reply}")
        time.sleep(HELD_S)
        SimControlClient(pair.sim_control).set_behaviour(PatientBehaviour.WALKER)
        peaks: list[float] = []
        fault = ""
        start = time.monotonic()
        while len(peaks) < cycles and not fault:
            end = start + CYCLE_S * (len(peaks) + 1)
            peak = 0.0
            while time.monotonic() < end and not fault:
                for sample in telemetry.receive(0.05):
                    peak = max(peak, abs(sample.measured_torque_nm))
                    fault = fault or sample.fault
            peaks.append(peak)
        return peaks, fault
    finally:
        for closing in (console, telemetry, link):
            closing.close()
        pair.close()


def run(seconds: float = 30.0, schedules: tuple[tuple[float, float], ...] = SCHEDULES) -> list[Figure]:
    cycles = max(4, round(seconds / CYCLE_S))
    trip = _trip_nm()
    walked = f"{cycles} gait cycles of {CYCLE_S:g} s, online gait timing, walker chosen {HELD_S:g} s in"
    figures: list[Figure] = []
    for stance, swing in ((0.0, 0.0), *schedules):
        twin = walk_load(stance, swing, torque_limit_nm=TORQUE_LIMIT_NM, cycles=cycles)
        worst = max(range(cycles), key=twin.cycle_peaks_nm.__getitem__)
        figures.append(
            _figure(
                f"largest measured torque walking, {stance:g} / {swing:g} N m/rad, lockstep twin",
                twin.cycle_peaks_nm[worst],
                f"{walked}; in cycle {worst + 1}; settled (after cycle 3) {twin.settled_peak_nm:.2f}",
                trip,
            )
        )
    for stance, swing in schedules:
        with tempfile.TemporaryDirectory(prefix="genu-bench-walk-") as tmp:
            peaks, fault = _on_processes(stance, swing, cycles, Path(tmp))
        worst = max(range(len(peaks)), key=peaks.__getitem__)
        ended = f"; ended by {fault} in cycle {len(peaks)}" if fault else ""
        settled = f"; settled (after cycle 3) {max(peaks[3:]):.2f}" if len(peaks) > 3 else ""
        figures.append(
            _figure(
                f"largest measured torque walking, {stance:g} / {swing:g} N m/rad, genu sim + controller",
                peaks[worst],
                f"{walked}, {RATE_HZ:g} Hz; in cycle {worst + 1}{settled}{ended}; "
                f"load average {os.getloadavg()[0]:.1f}",
                trip,
            )
        )
    return figures


if __name__ == "__main__":
    from bench.cli import format_table

    parser = argparse.ArgumentParser(prog="bench_walk_load", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    print(format_table(run(parser.parse_args().seconds)))
    sys.exit(0)
