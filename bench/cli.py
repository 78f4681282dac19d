"""`genu bench [NAME ...] [--json] [--seconds S]`: run benchmarks, print figures beside anchors.

A benchmark module exposes `run(seconds: float, **options) -> list[dict]`; each dict is one figure:
{"bench", "figure", "value", "unit", "condition", "anchor", "anchor_value"}. Benchmarks are not
tests: they never fail on a figure, they report it.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

Figure = dict[str, Any]


@dataclass(frozen=True)
class BenchSpec:
    module: str
    default_seconds: float
    options: dict[str, Any] = field(default_factory=dict)


#: name -> the runs that make it up (a name may run one module under several conditions).
REGISTRY: dict[str, tuple[BenchSpec, ...]] = {
    "sim": (
        BenchSpec("bench.bench_sim_lockstep", 10.0),
        BenchSpec("bench.bench_sim_can", 10.0),
        BenchSpec("bench.bench_sim_cpu", 10.0, {"rate_hz": 200.0}),
        BenchSpec("bench.bench_sim_cpu", 10.0, {"rate_hz": 1000.0}),
    ),
    "loop": (
        BenchSpec("bench.bench_loop", 60.0, {"rate_hz": 200.0}),
        BenchSpec("bench.bench_loop", 60.0, {"rate_hz": 1000.0}),
    ),
    "recorder": (BenchSpec("bench.bench_recorder", 20.0),),
    "export": (BenchSpec("bench.bench_export", 1800.0),),
    "soak": (BenchSpec("bench.bench_soak", 300.0),),
    # The trip counts of a trainee session: 30 min at 200 Hz with the browser, 10 min at 1 kHz without.
    "trainee": (
        BenchSpec("bench.bench_trainee", 1800.0, {"rate_hz": 200.0, "browser": True}),
        BenchSpec("bench.bench_trainee", 600.0, {"rate_hz": 1000.0, "browser": False}),
    ),
    # With the 3D view (the console as a therapist sees it), then with it hidden, in one run: on a
    # machine that draws WebGL in software the two show what the 3D view's rendering costs the charts.
    "live": (BenchSpec("bench.bench_live", 20.0),),
    "supervisor": (BenchSpec("bench.bench_supervisor", 5.0),),
    # Each assessment's figures beside the simulated patient's known parameters.
    "assess": (BenchSpec("bench.bench_assess", 0.0),),
    "login": (BenchSpec("bench.bench_login", 10.0),),
    # What walking loads onto the orthosis against the browser tests' schedules, on the twin and the
    # processes, beside the trip of the 10 N m default limit.
    "walk": (BenchSpec("bench.bench_walk_load", 30.0),),
    "commands": (
        BenchSpec("bench.bench_commands", 10.0, {"rate_hz": 200.0}),
        BenchSpec("bench.bench_commands", 10.0, {"rate_hz": 1000.0}),
    ),
}

REQUIRED_KEYS = ("bench", "figure", "value", "unit", "condition", "anchor", "anchor_value")


def _runner(spec: BenchSpec) -> Callable[..., list[Figure]]:
    module = importlib.import_module(spec.module)
    run: Callable[..., list[Figure]] = module.run
    return run


def run_bench(name: str, seconds: float | None = None) -> list[Figure]:
    figures: list[Figure] = []
    for spec in REGISTRY[name]:
        duration = spec.default_seconds if seconds is None else seconds
        for fig in _runner(spec)(duration, **spec.options):
            missing = [k for k in REQUIRED_KEYS if k not in fig]
            if missing:
                raise ValueError(f"{spec.module} returned a figure without {missing}: {fig}")
            figures.append(fig)
    return figures


def _ratio(value: Any, anchor: Any) -> str:
    if isinstance(value, int | float) and isinstance(anchor, int | float) and anchor not in (0, 0.0):
        r = float(value) / float(anchor)
        return f"{r:.3g}" if math.isfinite(r) else "-"
    return "-"


def _number(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def format_table(figures: Sequence[Figure]) -> str:
    header = ("bench", "figure", "value", "unit", "anchor", "anchor value", "ratio", "condition")
    rows = [header]
    for f in figures:
        rows.append(
            (
                str(f["bench"]),
                str(f["figure"]),
                _number(f["value"]),
                str(f["unit"]),
                str(f["anchor"]),
                _number(f["anchor_value"]),
                _ratio(f["value"], f["anchor_value"]),
                str(f["condition"]),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="genu bench", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all): {', '.join(REGISTRY)}")
    parser.add_argument("--json", action="store_true", help="one JSON object per figure and line")
    parser.add_argument("--seconds", type=float, default=None, help="override each benchmark's duration")
    parser.add_argument("--minutes", type=float, default=None, help="the same in minutes (soak)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.minutes is not None:
        args.seconds = 60.0 * args.minutes
    names = args.names or list(REGISTRY)
    unknown = [n for n in names if n not in REGISTRY]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; known: {', '.join(REGISTRY)}")
    all_figures: list[Figure] = []
    for name in names:
        figures = run_bench(name, args.seconds)
        all_figures += figures
        if args.json:
            for fig in figures:
                print(json.dumps(fig), flush=True)
    if not args.json:
        print(format_table(all_figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
