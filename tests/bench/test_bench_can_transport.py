"""bench/bench_can_transport.py: both transports carry every frame, udp_multicast in its own namespace."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _namespaces_work() -> bool:
    unshare = shutil.which("unshare")
    if unshare is None:
        return False
    probe = subprocess.run([unshare, "-rn", "true"], capture_output=True, check=False, timeout=30)
    return probe.returncode == 0


@pytest.mark.skipif(not _namespaces_work(), reason="no user and network namespaces here (unshare -rn)")
def test_both_transports_answer_every_frame_in_a_namespace_of_their_own() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "bench.bench_can_transport", "200"], cwd=ROOT, capture_output=True,
        text=True, timeout=240, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("can_transport")]
    assert len(rows) == 6, result.stdout
    for transport in ("remote", "udp_multicast"):
        mine = [r for r in rows if f"{transport}:" in r]
        assert len(mine) == 3 and all("; 0 answers lost" in r for r in mine), mine
        assert all("nan" not in r for r in mine), mine  # every figure measured
