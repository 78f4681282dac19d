"""Every benchmark runs briefly and returns well-formed figures, so that none rots.

Figures are not asserted against targets here: benchmarks report, tests do not time.
"""

from __future__ import annotations

import json
import math

import pytest

from bench.cli import REGISTRY, REQUIRED_KEYS, format_table, main, run_bench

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


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_benchmark_runs_briefly(name: str) -> None:
    figures = run_bench(name, SMOKE_SECONDS.get(name, 1.0))
    assert figures, f"{name} returned no figure"
    for fig in figures:
        assert set(REQUIRED_KEYS) <= set(fig)
        assert fig["bench"] == name
        if isinstance(fig["value"], float):
            assert math.isfinite(fig["value"]), fig
    assert name in format_table(figures)


def test_json_output_is_one_object_per_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--json", "--seconds", "0.5"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert lines
    for line in lines:
        assert set(REQUIRED_KEYS) <= set(json.loads(line))
