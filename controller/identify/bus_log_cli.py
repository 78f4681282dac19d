"""`genu bus-log replay LOG`: a session's CAN log back into the analysis tools.

Reads the log with python-can and canopen (controller/device/bus_log_replay.py), prints what it
holds, writes every SYNC cycle as CSV (`--csv`), and with `--frf` estimates the drive's velocity
loop from it (set-point -> velocity actual, both rad/s at the motor shaft; frf.py's H1 and
coherence): the response the torque loop's design check assumes of the drive.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.device.bus_log_replay import ReplayedCycle, replay_bus_log, write_csv
from controller.device.drive_profile import drive_profile
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.frf import estimate_frf
from controller.modes import DriveKind


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="genu bus-log", description="read a session's CAN bus log back")
    sub = p.add_subparsers(dest="action", required=True)
    r = sub.add_parser("replay", help="decode a BLF or ASC log into SYNC cycles")
    r.add_argument("log", type=Path, help="the session's bus log (can-session-*.blf or .asc)")
    r.add_argument("--drive", choices=[k.value for k in DriveKind], help="drive profile (default GENU_DRIVE)")
    r.add_argument("--node-id", type=int, default=None, help="the drive's node id (default GENU_CAN_NODE_ID)")
    r.add_argument(
        "--rated-current-ma", type=float, default=None,
        help="CiA 402 drives: the rated current 0x6075 (default: what the controller writes)",
    )  # fmt: skip
    r.add_argument("--csv", type=Path, default=None, help="write every cycle to this CSV file")
    r.add_argument("--frf", action="store_true", help="the drive's velocity loop from the log (H1)")
    r.add_argument("--segment-s", type=float, default=2.0, help="FRF segment length (resolution 1/S Hz)")
    return p


def _defaults(args: argparse.Namespace) -> tuple[DriveKind, int, float]:
    """The drive, node and rated current the controller would use, for those not given."""
    from controller.safety.drive_protection import drive_configuration
    from controller.safety.limits import SafetyLimits
    from controller.settings import CanSettings, ControllerSettings, DriveSettings, load

    kind = DriveKind(args.drive) if args.drive else load(DriveSettings).drive
    node_id = args.node_id if args.node_id is not None else load(CanSettings).node_id
    rated = args.rated_current_ma
    if rated is None:
        settings = load(ControllerSettings)
        rated = float(
            drive_configuration(settings, SafetyLimits.from_settings(settings)).continuous_current_limit_ma
        )
    return kind, node_id, rated


def summary(cycles: Sequence[ReplayedCycle]) -> str:
    if not cycles:
        return "no SYNC in the log"
    periods = [b.sync_unix_s - a.sync_unix_s for a, b in itertools.pairwise(cycles)]
    period = statistics.median(periods) if periods else float("nan")
    fresh = sum(c.feedback.fresh for c in cycles)
    span = cycles[-1].sync_unix_s - cycles[0].sync_unix_s
    return (
        f"{len(cycles)} SYNC cycles over {span:.2f} s (median period {period * 1e3:.2f} ms), "
        f"{fresh} with both TPDOs answered ({100.0 * fresh / len(cycles):.1f} %)"
    )


def velocity_loop_text(cycles: Sequence[ReplayedCycle], segment_s: float) -> str:
    periods = [b.sync_unix_s - a.sync_unix_s for a, b in itertools.pairwise(cycles)]
    if not periods:
        raise CalibrationError("fewer than two SYNC cycles: nothing to identify")
    rate = 1.0 / statistics.median(periods)
    commanded = [c.command_rad_per_s for c in cycles]
    measured = [c.measurement.motor_velocity_rad_per_s for c in cycles]
    frf = estimate_frf(commanded, measured, rate, segment_s=segment_s)
    lines = [
        f"drive velocity loop, set-point -> velocity actual ({rate:.1f} Hz, H1):",
        "  f [Hz]  |H| [dB]  phase [deg]  coherence",
    ]
    gains, phases = frf.magnitude_db(), frf.phase_deg()
    for f, g, ph, coh in zip(frf.frequency_hz, gains, phases, frf.coherence, strict=True):
        if f > min(25.0, rate / 4.0):
            break
        lines.append(f"  {f:6.2f}  {g:8.2f}  {ph:11.1f}  {coh:9.3f}")
    good = frf.coherence > 0.8
    lines.append(f"  {int(np.count_nonzero(good))} of {good.size} bins with coherence above 0.8")
    return "\n".join(lines)


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    kind, node_id, rated = _defaults(args)
    cycles = replay_bus_log(args.log, drive_profile(kind), node_id=node_id, rated_current_ma=rated)
    print(f"{args.log} ({kind.value}, node {node_id}): {summary(cycles)}")
    if args.csv is not None:
        print(f"{write_csv(cycles, args.csv)} rows written to {args.csv}")
    if args.frf:
        try:
            print(velocity_loop_text(cycles, args.segment_s))
        except (CalibrationError, ConfigurationError) as exc:
            print(f"genu bus-log: no velocity-loop response: {exc}", file=sys.stderr)
            return 1
    return 0
