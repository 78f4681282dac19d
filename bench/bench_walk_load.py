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
import math
import os
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from bench.pair_stack import ControllerPair, HeartbeatConsole
from controller.device.sim_control import SimControlClient
from controller.identify.walk_load import CYCLE_S, HELD_S, STANCE_END_PERCENT, walk_load
from controller.link.client import LinkClient
from controller.link.messages import CommandKind
from controller.link.subscriber import TelemetrySubscriber
from controller.modes import PatientBehaviour
from controller.settings import ControllerSettings

Figure = dict[str, Any]

BENCH = "walk"
#: The controller's configured limit by default (controller/settings.py), which the patient form
#: offers: the figures are set beside its trip.
TORQUE_LIMIT_NM: float = ControllerSettings.model_fields["torque_limit_nm"].default
#: Stance / swing N m/rad: the browser tests' (6 / 2 the therapy session, 8 / 3 the assessment's).
SCHEDULES: tuple[tuple[float, float], ...] = ((5.0, 2.0), (6.0, 2.0), (8.0, 3.0))
RATE_HZ = 200.0
#: No telemetry this long while walking: the controller has stopped (its log says why).
STALLED_S = 5.0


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
    """The largest |measured torque| per gait cycle on the processes, by the controller's clock
    from the walker's start, and the fault that ended the walk ("" when none did)."""
    with ExitStack() as running:
        pair = ControllerPair(workdir, {"GENU_LOOP_RATE_HZ": f"{RATE_HZ:g}"}, PatientBehaviour.HELD)
        running.callback(pair.close)
        running.callback(HeartbeatConsole(pair.endpoints).close)
        link = LinkClient(pair.endpoints)
        running.callback(link.close)
        telemetry = TelemetrySubscriber(pair.endpoints.telemetry)
        running.callback(telemetry.close)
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
        held_until = time.monotonic() + HELD_S
        start_s = math.nan  # the controller's clock when the walker was chosen
        while time.monotonic() < held_until:
            for sample in telemetry.receive(0.05):
                start_s = sample.t_s
        SimControlClient(pair.sim_control).set_behaviour(PatientBehaviour.WALKER)
        if math.isnan(start_s):
            raise RuntimeError(f"no telemetry while the leg was held; logs in {workdir}")
        peaks = [0.0] * cycles
        fault = ""
        last_s = start_s
        while last_s < start_s + cycles * CYCLE_S and not fault:
            samples = telemetry.receive(STALLED_S)
            if not samples:
                raise RuntimeError(f"no telemetry for {STALLED_S:g} s while walking; logs in {workdir}")
            for sample in samples:
                last_s = sample.t_s
                cycle = int((sample.t_s - start_s) // CYCLE_S)
                if 0 <= cycle < cycles:
                    peaks[cycle] = max(peaks[cycle], abs(sample.measured_torque_nm))
                fault = fault or sample.fault
        walked = min(cycles, int((last_s - start_s) // CYCLE_S) + 1)
        return peaks[:walked], fault


def run(seconds: float = 30.0, schedules: tuple[tuple[float, float], ...] = SCHEDULES) -> list[Figure]:
    cycles = max(4, round(seconds / CYCLE_S))
    walked = f"{cycles} gait cycles of {CYCLE_S:g} s, online gait timing, walker chosen {HELD_S:g} s in"
    figures: list[Figure] = []
    trip = math.nan
    for stance, swing in ((0.0, 0.0), *schedules):
        twin = walk_load(stance, swing, torque_limit_nm=TORQUE_LIMIT_NM, cycles=cycles)
        trip = twin.trip_nm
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
