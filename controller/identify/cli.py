"""`genu characterize`: run one characterization procedure on the simulator (lockstep).

Subcommands: backlash | spring | frf | impedance | design. The procedures take a DeviceUnderTest,
so the device-backed variant is the same code with the controller process behind it.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from controller.identify.backlash import centre_backlash
from controller.identify.calibration_store import save_calibration
from controller.identify.frequency_response import ImpedanceTest, impedance_bandwidth, torque_bandwidth
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.identify.motor_impedance import motor_impedance_test
from controller.identify.signals import ChirpSpec
from controller.identify.spring_calibration import SpringCalibrationSpec, calibrate_spring
from controller.modes import TorqueControllerKind


def _print_progress(fraction: float, message: str) -> None:
    print(f"[{fraction * 100:5.1f} %] {message}", file=sys.stderr)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="genu characterize", description="run a characterization procedure")
    p.add_argument("--spring", type=int, default=3, choices=(1, 2, 3))
    p.add_argument(
        "--torque-controller",
        type=TorqueControllerKind,
        default=TorqueControllerKind.HINF,
        choices=list(TorqueControllerKind),
    )
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    sub = p.add_subparsers(dest="procedure", required=True)
    sub.add_parser("backlash", help="backlash centring (CEP 2015 sec. 3.1)")
    sp = sub.add_parser("spring", help="spring calibration (CEP 2015 sec. 3.1)")
    sp.add_argument("--dwell-s", type=float, default=10.0)
    sp.add_argument("--step-deg", type=float, default=0.14)
    sp.add_argument("--calibration-dir", type=Path, default=None, help="store the calibration here")
    fr = sub.add_parser("frf", help="torque, damping or stiffness frequency response (CEP 2015 sec. 4.3-4.4)")
    fr.add_argument("--test", choices=("torque", "damping", "stiffness"), default="torque")
    fr.add_argument("--amplitude", type=float, default=5.0, help="N m (torque test)")
    fr.add_argument("--stop-hz", type=float, default=20.0)
    fr.add_argument("--sweep-s", type=float, default=20.0)
    fr.add_argument("--repetitions", type=int, default=4)
    fr.add_argument("--gain", type=float, default=30.0, help="b_v or k_v (damping / stiffness tests)")
    sub.add_parser("impedance", help="motor impedance fit (Kong 2009 sec. V-B)")
    de = sub.add_parser("design", help="H-infinity design report (CEP 2015 sec. 4.3)")
    de.add_argument("--out", type=Path, default=None, help="write the report's PNG plots here")
    return p


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    progress = (lambda f, m: None) if args.quiet else _print_progress
    if args.procedure == "design":
        from controller.identify.design_report import design_report, write_design_plots

        report = design_report(args.spring)
        print(report.text())
        if args.out is not None:
            for path in write_design_plots(report, args.out):
                print(f"wrote {path}")
        return 0
    dut = LockstepDut(LockstepOptions(spring_number=args.spring, torque_controller=args.torque_controller))
    if args.procedure == "backlash":
        b = centre_backlash(dut, progress=progress)
        print(f"backlash ± {b.backlash_rad:.5f} rad; motor centre {b.centre_motor_counts} counts")
    elif args.procedure == "spring":
        b = centre_backlash(dut, progress=progress)
        spec = SpringCalibrationSpec(step_deg=args.step_deg, dwell_s=args.dwell_s)
        r = calibrate_spring(
            dut,
            spec,
            motor_offset_counts=b.centre_motor_counts,
            output_offset_counts=b.output_counts_at_centre,
            progress=progress,
        )
        c = r.calibration
        print(
            f"k_extension {c.stiffness_extension_nm_per_rad:.2f} N m/rad, k_compression "
            f"{c.stiffness_compression_nm_per_rad:.2f} N m/rad, backlash ± {c.backlash_rad:.5f} rad"
        )
        if args.calibration_dir is not None:
            path = save_calibration(
                c, args.calibration_dir, args.spring, source="genu characterize spring (simulator)"
            )
            print(f"stored in {path}")
    elif args.procedure == "frf":
        if args.test == "torque":
            chirp = ChirpSpec(
                amplitude=args.amplitude,
                stop_hz=args.stop_hz,
                sweep_s=args.sweep_s,
                repetitions=args.repetitions,
            )
            run = torque_bandwidth(dut, chirp, progress=progress)
        else:
            run = impedance_bandwidth(dut, ImpedanceTest(args.test), args.gain, progress=progress)
        bw = run.bandwidth
        std = bw.repetition_std_hz
        print(
            f"{run.name} bandwidth {bw.bandwidth_hz:.2f} Hz (bounds {bw.lower_hz:.2f}-{bw.upper_hz:.2f} Hz"
            + (f", σ over repetitions {std:.2f} Hz" if std is not None and math.isfinite(std) else "")
            + f"), low-frequency gain {bw.reference_gain:.3g}, coherence_ok {bw.coherence_ok}"
        )
        for w in bw.warnings:
            print(f"warning: {w}")
    else:
        fit = motor_impedance_test(dut, progress=progress).fit
        print(
            f"a1 {fit.bias_nm:.4g} N m, a2 {fit.friction_nm:.4g} N m, "
            f"a3 {fit.damping_nm_s_per_rad:.4g} N m s/rad "
            f"(rms {fit.residual_rms_nm:.3g} N m, {fit.points} points)"
        )
    return 0
