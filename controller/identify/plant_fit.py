"""`genu fit-plant`: one bounded fit of the drive's free parameters against the papers' torque and
impedance figures together, on the lockstep path, with the residual of every figure.

The figures (CEP 2015): Fig. 14 (torque bandwidth, three springs), Fig. 19a / 19b (tracking rms,
leg held / moving), Table 5 (stiffness bandwidth, three springs x k_v 10 / 30 / 60) and Fig. 16
(damping bandwidth and the damping above b_v, b_v 5 / 10 / 15), each with the protocol
`genu reproduce` uses. The cost is the sum of squared log ratios (Genu / paper), so 2x too high and
2x too low weigh the same.

The free parameters and their bounds (`FIT_BOUNDS`): the EPOS velocity PI and its velocity filter,
bounded by what a 1 kHz EPOS 24/5 loop on the RE 40 with the reflected 0.47 kg m^2 can be (a loop
between about 1 and 100 Hz), the viscous drive damping (the RE 40 no-load figure to 10x it) and the
motor's Coulomb friction (0 to 5x the RE 40 no-load torque). Bounded Nelder-Mead (scipy.optimize)
in log space, a fixed budget of evaluations; the best set, its residuals and those of the stored
set are written to a JSON file with the date and the command, and with `--parameters-out` the best
set as a parameter file (the format of controller/plant/plant_parameters.json, each fitted value
marked calibrated with the run that gave it; `parameters_from_file` loads it). Nothing here changes
the stored set: adopting a fit is a change of plant_parameters.json, made by hand with its evidence.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from controller.identify.experiments import chirp_bandwidth, sine_tracking
from controller.identify.reproduce_impedance import (
    DAMPING_GAINS_NM_S_PER_RAD,
    STIFFNESS_GAINS_NM_PER_RAD,
    damping_job,
    stiffness_job,
)
from controller.identify.reproduce_rows import Row
from controller.plant.parameter_data import PACKAGED_NAME, Provenance
from controller.plant.parameters import DriveParameters, PlantParameters, default_parameters

#: CEP 2015 sec. 4.3.1 and Fig. 19 (the figures of `genu reproduce`, one home each there).
_PAPER_TORQUE_BANDWIDTH_HZ = {1: 6.8, 2: 8.5, 3: 9.6}
_PAPER_RMS_NM = {True: 0.1, False: 1.06}


@dataclass(frozen=True, slots=True)
class Bound:
    low: float
    high: float


#: DriveParameters field -> bounds (see the module docstring for where each comes from).
FIT_BOUNDS: dict[str, Bound] = {
    "velocity_kp_a_per_rad_s": Bound(0.005, 0.2),
    "velocity_ki_a_per_rad": Bound(0.2, 20.0),
    "velocity_filter_hz": Bound(20.0, 300.0),
    "damping_worm_wheel_nm_s_per_rad": Bound(0.06, 0.6),
    "coulomb_friction_motor_nm": Bound(0.0005, 0.0105),
}


def with_drive(values: dict[str, float], base: PlantParameters | None = None) -> PlantParameters:
    plant = base or default_parameters()
    changes: dict[str, Any] = dict(values)
    return dataclasses.replace(plant, drive=dataclasses.replace(plant.drive, **changes))


# -- one figure per job (module level: the pool pickles them) -------------------------------------


def _figure(job: tuple[str, tuple[Any, ...], dict[str, float]]) -> list[tuple[str, float, float]]:
    kind, args, values = job
    plant = with_drive(values)
    if kind == "torque":
        (spring,) = args
        bw = chirp_bandwidth(spring, plant).bandwidth_hz
        return [(f"Fig. 14 spring {spring}", _PAPER_TORQUE_BANDWIDTH_HZ[spring], bw)]
    if kind == "tracking":
        (held,) = args
        rms = sine_tracking(3, plant, leg_held=held).rms_error_nm
        return [(f"Fig. 19{'a' if held else 'b'}", _PAPER_RMS_NM[held], rms)]
    rows: tuple[Row, ...]
    if kind == "stiffness":
        spring, kv = args
        rows = stiffness_job(spring, kv, plant).rows
    else:
        (bv,) = args
        rows = damping_job(bv, plant).rows
    return [(r.experiment, float(r.paper_value or math.nan), r.genu_value) for r in rows]


def figure_jobs(values: dict[str, float]) -> list[tuple[str, tuple[Any, ...], dict[str, float]]]:
    jobs: list[tuple[str, tuple[Any, ...], dict[str, float]]] = []
    jobs += [("torque", (s,), values) for s in (1, 2, 3)]
    jobs += [("tracking", (h,), values) for h in (True, False)]
    jobs += [("stiffness", (s, kv), values) for s in (1, 2, 3) for kv in STIFFNESS_GAINS_NM_PER_RAD]
    jobs += [("damping", (bv,), values) for bv in DAMPING_GAINS_NM_S_PER_RAD]
    return jobs


@dataclass(frozen=True, slots=True)
class Evaluation:
    values: dict[str, float]
    figures: tuple[tuple[str, float, float], ...]  # (figure, paper, Genu)

    @property
    def log_residuals(self) -> dict[str, float]:
        return {name: math.log(genu / paper) for name, paper, genu in self.figures if genu > 0.0}

    @property
    def cost(self) -> float:
        r = list(self.log_residuals.values())
        return float(sum(v * v for v in r)) if len(r) == len(self.figures) else math.inf

    @property
    def within_15_percent(self) -> int:
        return sum(abs(genu / paper - 1.0) <= 0.15 for _, paper, genu in self.figures)


def evaluate(values: dict[str, float], pool: Any | None = None) -> Evaluation:
    jobs = figure_jobs(values)
    results = pool.map(_figure, jobs, chunksize=1) if pool is not None else [_figure(j) for j in jobs]
    return Evaluation(dict(values), tuple(f for res in results for f in res))


def _stored_values() -> dict[str, float]:
    drive = DriveParameters()
    return {name: float(getattr(drive, name)) for name in FIT_BOUNDS}


class _OutOfTime(Exception):
    pass


def fit(
    budget: int,
    pool: Any | None,
    *,
    deadline_s: float = math.inf,
    on_evaluation: Any = None,
    log: Any = sys.stderr,
) -> tuple[Evaluation, Evaluation, int]:
    """Bounded Nelder-Mead in log space from the stored set, stopped after `budget` evaluations or
    once `deadline_s` (time.monotonic) has passed; returns (stored, best, evaluations)."""
    names = list(FIT_BOUNDS)
    lo = np.log([FIT_BOUNDS[n].low for n in names])
    hi = np.log([FIT_BOUNDS[n].high for n in names])
    start = _stored_values()
    x0 = np.clip(np.log([start[n] for n in names]), lo, hi)
    seen: list[Evaluation] = []

    def cost(x: np.ndarray) -> float:
        if seen and time.monotonic() > deadline_s:
            raise _OutOfTime
        values = {n: float(math.exp(v)) for n, v in zip(names, np.clip(x, lo, hi), strict=True)}
        e = evaluate(values, pool)
        seen.append(e)
        log.write(f"[{len(seen):3d}] cost {e.cost:.4f}, {e.within_15_percent} within 15 %: {values}\n")
        log.flush()
        if on_evaluation is not None:
            on_evaluation(seen[0], min(seen, key=lambda s: s.cost), len(seen))
        return e.cost

    try:
        optimize.minimize(
            cost,
            x0,
            method="Nelder-Mead",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxfev": budget, "xatol": 0.02, "fatol": 1e-3},
        )
    except _OutOfTime:
        log.write("time bound reached: the best set so far is reported\n")
    stored = seen[0]
    best = min(seen, key=lambda e: e.cost)
    return stored, best, len(seen)


def _as_json(e: Evaluation) -> dict[str, Any]:
    return {
        "values": e.values,
        "cost": e.cost,
        "within_15_percent": e.within_15_percent,
        "figures": [
            {"figure": n, "paper": p, "genu": g, "ratio": g / p, "log_residual": math.log(g / p)}
            for n, p, g in e.figures
        ],
    }


def write_parameter_file(values: dict[str, float], path: Path, reference: str) -> None:
    """The packaged parameter set with the fitted drive values in place, marked calibrated."""
    raw = json.loads(resources.files("controller.plant").joinpath(PACKAGED_NAME).read_text(encoding="utf-8"))
    for name, value in values.items():
        raw["drive"][name].update(value=value, source=Provenance.CALIBRATED.value, reference=reference)
    path.write_text(json.dumps(raw, indent=2) + "\n", encoding="utf-8")


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu fit-plant", description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=60, help="evaluations of the whole figure set")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--minutes", type=float, default=30.0, help="time bound (the best so far is kept)")
    parser.add_argument("--out", type=Path, default=Path("plant-fit.json"))
    parser.add_argument("--parameters-out", type=Path, help="also write the best set as a parameter file")
    args = parser.parse_args(list(argv))
    if not 1 <= args.budget <= 2000:
        parser.error(f"--budget={args.budget}: must lie in [1, 2000]")
    started = time.monotonic()

    def write(stored: Evaluation, best: Evaluation, n: int) -> None:
        # Written after every evaluation, so that a run stopped by its time bound keeps its data.
        report = {
            "command": "genu fit-plant " + " ".join(argv),
            "date_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "evaluations": n,
            "seconds": round(time.monotonic() - started, 1),
            "bounds": {k: [b.low, b.high] for k, b in FIT_BOUNDS.items()},
            "stored_set": _as_json(stored),
            "best": _as_json(best),
        }
        args.out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(max(1, args.workers)) as pool:
        stored, best, n = fit(
            args.budget, pool, deadline_s=started + 60.0 * args.minutes, on_evaluation=write
        )
    for label, e in (("stored set", stored), ("best", best)):
        print(f"{label}: cost {e.cost:.4f}, {e.within_15_percent} of {len(e.figures)} within 15 %")
        for name, paper, genu in e.figures:
            print(f"  {name}: paper {paper:g}, Genu {genu:.3g}, ratio {genu / paper:.2f}")
    if args.parameters_out is not None:
        date = datetime.now(UTC).date().isoformat()
        note = f"genu fit-plant {date}: cost {best.cost:.3f}, {best.within_15_percent} of {len(best.figures)}"
        write_parameter_file(
            best.values, args.parameters_out, note + " figures within 15 % (docs/plant-calibration.md)"
        )
    print(f"{n} evaluations in {time.monotonic() - started:.0f} s; written to {args.out}")
    return 0
