"""The loop benchmark's arithmetic on recorded ticks, without a simulator (the smoke test runs one)."""

from __future__ import annotations

from array import array
from typing import Any, cast

import pytest

from bench.bench_loop import _figures, _Recorder
from bench.console_heartbeat import main as console_main


class _Recorded:
    """The fields `_figures` reads from a `_Recorder`, filled by hand."""

    def __init__(
        self, starts: list[float], computes: list[float], fresh: list[int], chunks: list[int]
    ) -> None:
        self.n = len(starts)
        self.starts = array("d", starts)
        self.computes = array("d", computes)
        # The loop thread's CPU time and the bus I/O and after-SYNC parts of each compute time.
        self.cpu = array("d", [c * 0.8 for c in computes])
        self.bus_io = array("d", [c * 0.25 for c in computes])
        self.after_sync = array("d", [c * 0.5 for c in computes])
        self.fresh = array("b", fresh)
        self.enabled = array("b", [1] * len(starts))
        self.chunk_starts = chunks
        self.cpu_s = 0.5
        self.wall_s = 1.0
        self.thread_cpu_s = {"genu-link": 0.0004 * len(starts)}  # 400 us of link thread per tick


def _as_recorder(r: _Recorded) -> _Recorder:
    return cast(_Recorder, cast(Any, r))


def test_step_between_turns_is_not_a_period() -> None:
    # Two turns of 3 ticks at 1 kHz, with a 50 ms pause between them.
    starts = [0.0, 0.001, 0.002, 0.052, 0.053, 0.054]
    figures = _figures(_as_recorder(_Recorded(starts, [1e-4] * 6, [1] * 6, [0, 3])), 0.006, 1000.0)
    assert figures["overruns"] == 0.0
    assert figures["period_error_max_us"] == pytest.approx(0.0, abs=1e-3)


def test_late_tick_counts_as_overrun_and_error() -> None:
    starts = [0.0, 0.001, 0.0035, 0.0045]
    figures = _figures(_as_recorder(_Recorded(starts, [2e-4] * 4, [1, 0, 1, 1], [0])), 0.004, 1000.0)
    assert figures["overruns"] == 1.0
    assert figures["period_error_max_us"] == pytest.approx(1500.0, rel=1e-6)
    assert figures["tpdo_fresh_percent"] == pytest.approx(75.0)
    assert figures["compute_p99_us"] == pytest.approx(200.0)
    assert figures["cpu_load_percent"] == pytest.approx(50.0)
    assert figures["compute_cpu_p99_us"] == pytest.approx(160.0)
    assert figures["bus_io_p99_us"] == pytest.approx(50.0)
    assert figures["link_thread_cpu_per_tick_us"] == pytest.approx(400.0)


def test_console_refuses_wrong_arguments() -> None:
    assert console_main(["tcp://127.0.0.1:1"]) == 2
