"""`genu reproduce`: the papers' experiments on the simulator, through the one lockstep path (the
controller's ControlChain on controller.sim.chain_rig).

One table (experiment, paper figure, Genu figure, ratio, the coherence verdict of the sweep behind
it), printed and written as markdown and CSV with the Bode, coherence and time plots (PNG) to the
output folder, and a count of the paper figures met within 15 %. A figure whose sweep fails its
coherence check is printed, marked, and makes the command exit with status 1. The experiments run
in a pool of two worker processes (the figures do not depend on the split).
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.control.torque import HinfSource
from controller.identify.design_report import design_report, write_design_plots
from controller.identify.experiments import chirp_bandwidth, sine_tracking
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.identify.motor_impedance import motor_impedance_test
from controller.identify.reproduce_design import design_job, per_spring_design
from controller.identify.reproduce_impedance import (
    DAMPING_GAINS_NM_S_PER_RAD,
    STIFFNESS_GAINS_NM_PER_RAD,
    damping_job,
    stiffness_job,
)
from controller.identify.reproduce_rows import JobResult, Row
from controller.modes import TorqueControllerKind

README_START = "<!-- reproduce-table:start -->"
README_END = "<!-- reproduce-table:end -->"

#: CEP 2015 sec. 4.3.1: torque bandwidth of springs 1, 2, 3 (Hz).
PAPER_TORQUE_BANDWIDTH_HZ = {1: 6.8, 2: 8.5, 3: 9.6}
#: CEP 2015 Fig. 19: rms torque error of the 6 N m, 0.1 Hz sine, leg held / leg moving (N m).
PAPER_RMS_HELD_NM = 0.1
PAPER_RMS_MOVING_NM = 1.06
#: Kong 2009 Table III: (a1, a2, a3) per control method; PI stands in for PD, DOB is PD+DOB+FF.
PAPER_KONG = {
    TorqueControllerKind.PI: (-9.534e-2, 1.040e-1, 1.614e-2),
    TorqueControllerKind.DOB: (1.311e-2, 1.464e-3, -2.941e-4),
}


def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    if v == 0.0 or 1e-2 <= abs(v) < 1e4:
        return f"{v:.3g}"
    return f"{v:.3e}"


# -- jobs (module-level so the pool can pickle them) ---------------------------------------------


def _job_torque_bandwidth(spring: int, per_spring_k: bool = False) -> JobResult:
    run = chirp_bandwidth(spring, stored_controller=per_spring_design(spring) if per_spring_k else None)
    bw = run.estimate
    note = f"± {bw.uncertainty_hz:.2f} Hz (coherence bounds)"
    if bw.repetition_std_hz is not None:
        note += f", σ {bw.repetition_std_hz:.2f} Hz over {len(bw.repetition_bandwidths_hz)} sweeps"
    note += "; coherence ok" if bw.coherence_ok else "; COHERENCE TOO LOW: " + "; ".join(bw.warnings)
    which = f"K_{spring} synthesised per spring" if per_spring_k else "H-inf, ICAR eq. 14"
    row = Row(
        f"torque bandwidth, spring {spring} ({which})",
        "CEP 2015 Fig. 14 / sec. 4.3.1",
        PAPER_TORQUE_BANDWIDTH_HZ[spring],
        bw.bandwidth_hz,
        "Hz",
        note,
        bw.coherence_ok,
        hypothesis=per_spring_k,
    )
    if per_spring_k:
        return JobResult((row,))
    f = run.frf
    plots = {
        f"torque_frf_spring{spring}": {
            "f": f.frequency_hz,
            "h1": f.h1,
            "h2": f.h2,
            "coherence": f.coherence,
            "bandwidth_hz": bw.bandwidth_hz,
        }
    }
    return JobResult((row,), plots)


def _job_tracking(
    held: bool, source: HinfSource = HinfSource.PUBLISHED, per_spring_k: bool = False
) -> JobResult:
    stored = per_spring_design(3) if per_spring_k else None
    run = sine_tracking(3, leg_held=held, hinf_source=source, stored_controller=stored)
    label = "held" if held else "moving"
    which = ", K_3 synthesised for k_s 105" if per_spring_k else ""
    if source is not HinfSource.PUBLISHED:
        which = ", the controller's synthesised K (hinf_design.json)"
    row = Row(
        f"torque tracking rms error, leg {label} (6 N m, 0.1 Hz){which}",
        "CEP 2015 Fig. 19" + ("a" if held else "b"),
        PAPER_RMS_HELD_NM if held else PAPER_RMS_MOVING_NM,
        run.rms_error_nm,
        "N m",
        "" if held else f"knee range {run.knee_range_rad:.2f} rad",
        hypothesis=per_spring_k,
    )
    if source is not HinfSource.PUBLISHED or per_spring_k:
        return JobResult((row,))
    plots = {
        f"tracking_{label}": {
            "t": run.t_s,
            "desired": run.desired_torque_nm,
            "measured": run.measured_torque_nm,
            "knee": run.knee_angle_rad,
        }
    }
    return JobResult((row,), plots)


def _job_design() -> JobResult:
    return design_job()


def _job_stiffness(spring: int, kv: float, per_spring_k: bool = False) -> JobResult:
    return stiffness_job(spring, kv, per_spring_k=per_spring_k)


def _job_damping(bv: float, per_spring_k: bool = False) -> JobResult:
    return damping_job(bv, per_spring_k=per_spring_k)


def _kong_note(kind: TorqueControllerKind) -> str:
    """Why the velocity-sourced SEA differs from Kong's torque-sourced motor (docs/characterization.md)."""
    if kind is TorqueControllerKind.HINF:
        return "; no integrator in K(s): a damper, a3 ~ N (60/2 pi) / K(0)"
    return (
        "; integral action: zero torque at constant speed, a3 is the loop's leftover ringing"
        " (docs/characterization.md)"
    )


def _job_kong(kind: TorqueControllerKind) -> JobResult:
    result = motor_impedance_test(LockstepDut(LockstepOptions(spring_number=3, torque_controller=kind)))
    fit = result.fit
    paper = PAPER_KONG.get(kind)
    names = (("a1 bias", "N m"), ("a2 friction", "N m"), ("a3 linear damping", "N m s/rad"))
    values = (fit.bias_nm, fit.friction_nm, fit.damping_nm_s_per_rad)
    rows = tuple(
        Row(
            f"motor impedance {name}, {kind.value} torque control",
            "Kong 2009 Table III"
            + (" (PD)" if kind is TorqueControllerKind.PI else " (PD+DOB+FF)" if paper else ""),
            paper[i] if paper else None,
            values[i],
            unit,
            f"fit rms {fit.residual_rms_nm:.3f} N m" + _kong_note(kind) if i == 2 else "",
        )
        for i, (name, unit) in enumerate(names)
    )
    return JobResult(
        rows, {f"kong_{kind.value}": {"w": result.velocity_rad_per_s, "tau": result.resistive_torque_nm}}
    )


JOBS: tuple[tuple[str, tuple[Any, ...]], ...] = (
    ("_job_design", ()),
    ("_job_torque_bandwidth", (1,)),
    ("_job_torque_bandwidth", (2,)),
    ("_job_torque_bandwidth", (3,)),
    ("_job_tracking", (True,)),
    ("_job_tracking", (False,)),
    ("_job_tracking", (True, HinfSource.SYNTHESISED)),
    *(("_job_damping", (bv,)) for bv in DAMPING_GAINS_NM_S_PER_RAD),
    *(("_job_stiffness", (spring, kv)) for spring in (1, 2, 3) for kv in STIFFNESS_GAINS_NM_PER_RAD),
    # One controller per spring, synthesised for its measured stiffness (docs/plant-calibration.md).
    *(("_job_torque_bandwidth", (spring, True)) for spring in (1, 2, 3)),
    ("_job_tracking", (True, HinfSource.PUBLISHED, True)),
    ("_job_tracking", (False, HinfSource.PUBLISHED, True)),
    *(("_job_damping", (bv, True)) for bv in DAMPING_GAINS_NM_S_PER_RAD),
    *(("_job_stiffness", (spring, kv, True)) for spring in (1, 2, 3) for kv in STIFFNESS_GAINS_NM_PER_RAD),
    ("_job_kong", (TorqueControllerKind.HINF,)),
    ("_job_kong", (TorqueControllerKind.PI,)),
    ("_job_kong", (TorqueControllerKind.DOB,)),
)


def _run_job(job: tuple[str, tuple[Any, ...]]) -> JobResult:
    name, args = job
    result: JobResult = globals()[name](*args)
    return result


def run_all(workers: int = 2) -> list[JobResult]:
    """Every experiment, in the order of JOBS."""
    if workers <= 1:
        return [_run_job(j) for j in JOBS]
    ctx = multiprocessing.get_context("spawn")  # no inherited state: same figures as a serial run
    with ctx.Pool(workers) as pool:
        return list(pool.map(_run_job, JOBS, chunksize=1))


# -- output --------------------------------------------------------------------------------------


def markdown_table(rows: Sequence[Row]) -> str:
    lines = [
        "| experiment | paper | paper figure | Genu figure | ratio | coherence | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        unit = f" {r.unit}" if r.unit else ""
        paper = f"{_fmt(r.paper_value)}{unit}" if r.paper_value is not None else "—"
        note = r.note.replace("|", "/")  # a pipe would end the cell
        genu = f"{_fmt(r.genu_value)}{unit}"
        coh = {None: "—", True: "ok", False: "**too low**"}[r.coherence_ok]
        name = r.experiment.replace("|", "/") + (" *(hypothesis)*" if r.hypothesis else "")
        lines.append(f"| {name} | {r.paper} | {paper} | {genu} | {_fmt(r.ratio)} | {coh} | {note} |")
    return "\n".join(lines) + "\n"


def write_csv(rows: Sequence[Row], path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["experiment", "paper", "paper_value", "genu_value", "unit", "ratio", "coherence_ok", "note"]
        )
        for r in rows:
            w.writerow(
                [r.experiment, r.paper, r.paper_value, r.genu_value, r.unit, r.ratio, r.coherence_ok, r.note]
            )


def write_plots(plots: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    for name, d in plots.items():
        if "h1" in d:
            fig, (ax_m, ax_p, ax_c) = plt.subplots(3, 1, sharex=True, figsize=(7, 8))
            f = d["f"]
            for key, label in (("h1", "H1"), ("h2", "H2")):
                h = d[key]
                ax_m.plot(f, 20 * np.log10(np.maximum(np.abs(h), 1e-12)), label=label)
                ax_p.plot(f, np.degrees(np.unwrap(np.angle(h))), label=label)
            if "bandwidth_hz" in d:
                ax_m.axvline(d["bandwidth_hz"], color="k", ls="--", lw=0.8, label="-3 dB")
            ax_m.set_ylabel("magnitude [dB]")
            ax_m.legend()
            ax_p.set_ylabel("phase [deg]")
            ax_c.plot(f, d["coherence"])
            ax_c.set_ylabel("coherence")
            ax_c.set_ylim(0, 1.05)
            ax_c.set_xlabel("frequency [Hz]")
            fig.suptitle(name.replace("_", " "))
        elif "desired" in d:
            fig, (ax_t, ax_k) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
            ax_t.plot(d["t"], d["desired"], label="desired")
            ax_t.plot(d["t"], d["measured"], label="measured")
            ax_t.set_ylabel("torque [N m]")
            ax_t.legend()
            ax_k.plot(d["t"], d["knee"])
            ax_k.set_ylabel("knee angle [rad]")
            ax_k.set_xlabel("time [s]")
            fig.suptitle(name.replace("_", " "))
        else:
            fig, ax = plt.subplots(figsize=(7, 4))
            ax.plot(d["w"], d["tau"], ".", ms=2)
            ax.set_xlabel("knee velocity [rad/s]")
            ax.set_ylabel("resistive torque [N m]")
            fig.suptitle(name.replace("_", " "))
        path = out / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def update_readme(readme: Path, table_md: str) -> None:
    text = readme.read_text(encoding="utf-8")
    if README_START not in text or README_END not in text:
        raise SystemExit(f"{readme}: markers {README_START} / {README_END} not found")
    pattern = re.compile(re.escape(README_START) + r".*?" + re.escape(README_END), re.DOTALL)
    readme.write_text(
        pattern.sub(lambda _: f"{README_START}\n{table_md}{README_END}", text, count=1), encoding="utf-8"
    )


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu reproduce", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reproduce-out"), help="output folder")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (1 = serial)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--update-readme", action="store_true", help="rewrite the table in README.md")
    parser.add_argument("--readme", type=Path, default=Path("README.md"), help=argparse.SUPPRESS)
    args = parser.parse_args(list(argv))
    if not 1 <= args.workers <= 8:
        parser.error(f"--workers={args.workers}: must lie in [1, 8]")
    started = time.monotonic()
    load_at_start = os.getloadavg()[0]  # the run time means little without the machine's load
    results = run_all(args.workers)
    rows = [r for res in results for r in res.rows]
    table = markdown_table(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(table, encoding="utf-8")
    write_csv(rows, args.out / "table.csv")
    if not args.no_plots:
        plots: dict[str, Any] = {}
        for res in results:
            plots.update(res.plots)
        write_plots(plots, args.out)
        # The design report's plots: S and KS against the weights, K(s), discrete margins (spring 3).
        write_design_plots(design_report(3), args.out)
    if args.update_readme:
        update_readme(args.readme, table)
    sys.stdout.write(table)
    sys.stdout.write(f"\n{summary(rows)}\n")
    sys.stdout.write(
        f"{len(rows)} rows in {time.monotonic() - started:.0f} s on {args.workers} worker(s), load average "
        f"{load_at_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end; written to {args.out}/\n"
    )
    failed = low_coherence(rows)
    if failed:
        sys.stderr.write(
            f"genu reproduce: {len(failed)} figure(s) without a trustworthy sweep (coherence too low):\n"
            + "".join(f"  {r.experiment}: {r.note}\n" for r in failed)
        )
        return 1
    return 0


def low_coherence(rows: Sequence[Row]) -> list[Row]:
    """The rows whose sweep failed its coherence check: their figure is not trustworthy."""
    return [r for r in rows if r.coherence_ok is False]


def summary(rows: Sequence[Row]) -> str:
    """How many of the paper's figures the parameter set meets within 15 % (rows with a paper value,
    hypothesis rows left out)."""

    def count(selected: list[Row]) -> str:
        met = [r for r in selected if r.within_15_percent]
        share = 100.0 * len(met) / len(selected) if selected else 0.0
        return f"{len(met)} of {len(selected)} paper figures within 15 % ({share:.0f} %)"

    judged = [r for r in rows if r.within_15_percent is not None]
    text = count([r for r in judged if not r.hypothesis])
    hypotheses = [r for r in judged if r.hypothesis]
    return text + (f"; hypothesis rows: {count(hypotheses)}" if hypotheses else "")
