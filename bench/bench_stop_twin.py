"""The knee torque each stop leaves over the whole exercise cycle, on the lockstep twin.

controller/identify/stop_twin.py: the controller's ControlChain on the simulated orthosis, the stop
caused at `--phases` phases spread over the cycle (the walker's 3 s gait cycle, the resisting
patient's 1 s, the spastic patient's 2 s torque sine), the physics' own spring torque watched for
2 s (the bench_stop_reactions window) or `--watch-s`. Each row: the worst phase beside the design
torque, how many phases exceed it, and the knee's travel at the worst. `--gear-efficiency` changes
the worm gear's efficiency (0.55 in the plant; below 0.5 the gear does not back-drive).

    .venv/bin/python -m bench.bench_stop_twin [--patients walker,resisting,spastic] [--phases 24]
        [--stops compliant_stop,quick_stop,...] [--watch-s 2] [--gear-efficiency 0.45]
"""

from __future__ import annotations

import argparse
import sys
import time

from controller.contract.orthosis import ORTHOSIS
from controller.identify.stop_twin import EXERCISES, WATCH_S, TwinStop, worst_over_cycle


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--patients", default=",".join(EXERCISES))
    parser.add_argument("--stops", default=",".join(s.value for s in TwinStop))
    parser.add_argument("--phases", type=int, default=24)
    parser.add_argument("--watch-s", type=float, default=WATCH_S)
    parser.add_argument("--gear-efficiency", type=float, default=None)
    args = parser.parse_args(argv)
    design = ORTHOSIS.design_torque_nm
    print(
        "| patient | stop | worst after (N m) | design (N m) | phases above | peak before (N m) "
        "| knee travel at the worst (rad) |"
    )
    print("|---|---|---|---|---|---|---|")
    start = time.monotonic()
    for patient in args.patients.split(","):
        for stop in args.stops.split(","):
            worst, runs = worst_over_cycle(
                patient,
                TwinStop(stop),
                args.phases,
                watch_s=args.watch_s,
                gear_efficiency=args.gear_efficiency,
            )
            above = sum(r.peak_after_nm > design for r in runs)
            print(
                f"| {patient} | {stop} | {worst.peak_after_nm:.1f} | {design:.0f} | {above} of {len(runs)} "
                f"| {worst.peak_before_nm:.1f} | {worst.knee_travel_after_rad:.2f} |",
                flush=True,
            )
    print(f"({time.monotonic() - start:.0f} s wall clock)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
