"""Every benchmark runs briefly and returns well-formed figures, so that none rots.

Figures are not asserted against targets here: benchmarks report, tests do not time.
"""

from __future__ import annotations

import importlib
import json
import math
from typing import Any

import pytest

from bench.cli import REGISTRY, REQUIRED_KEYS, format_table, main, run_bench

#: The benchmarks run the loop, the simulated drive and a browser on the wall clock.
pytestmark = pytest.mark.serial

SMOKE_SECONDS = {
    "sim": 1.0,
    "loop": 1.0,
    "recorder": 1.0,
    "export": 5.0,
    "soak": 5.0,
    "live": 1.5,
    "supervisor": 0.5,
    "login": 0.5,
}


#: Benchmarks whose registered runs repeat one module under heavier conditions: the smoke test runs
#: the module once, in its lightest condition (the trainee session's browser is the live bench's).
SMOKE_RUNS: dict[str, tuple[str, float, dict[str, Any]]] = {
    "trainee": ("bench.bench_trainee", 2.0, {"rate_hz": 1000.0, "browser": False}),
    "walk": ("bench.bench_walk_load", 12.0, {"schedules": ((6.0, 2.0),)}),
}


def _smoke(name: str) -> list[dict[str, Any]]:
    if name not in SMOKE_RUNS:
        return run_bench(name, SMOKE_SECONDS.get(name, 1.0))
    module, seconds, options = SMOKE_RUNS[name]
    figures: list[dict[str, Any]] = importlib.import_module(module).run(seconds, **options)
    return figures


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_benchmark_runs_briefly(name: str) -> None:
    figures = _smoke(name)
    assert figures, f"{name} returned no figure"
    for fig in figures:
        assert set(REQUIRED_KEYS) <= set(fig)
        assert fig["bench"] == name
        if isinstance(fig["value"], float):
            assert math.isfinite(fig["value"]), fig
    assert name in format_table(figures)
    if name == "soak":  # beside its faults, the peak knee torque during every stop (issue 15)
        detected = next(f["value"] for f in figures if f["figure"] == "faults detected")
        peaks = [f for f in figures if f["figure"].startswith("peak knee torque, stop on ")]
        assert (len(peaks) > 0) == (detected > 0), figures
        assert all(math.isfinite(f["value"]) for f in peaks), peaks


def test_json_output_is_one_object_per_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--json", "--seconds", "0.5"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert lines
    for line in lines:
        assert set(REQUIRED_KEYS) <= set(json.loads(line))
