"""The loop and the link together, as the controller process runs them: 1 kHz, poll + publish."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from controller.link import CommandKind, LinkClient, LinkServer, TelemetrySample, TelemetrySubscriber
from controller.loop import DeadlineLoop, RealtimeOptions, TickStart

# A 1 kHz loop on the wall clock: beside another test worker on the two cores it kept a third of its
# ticks (329 of 1000), so it runs with the machine to itself, as the process tests do.
pytestmark = pytest.mark.serial


def test_one_second_at_1khz_arrives_complete_with_its_timing(
    server: LinkServer, handler: Any, sample: Callable[[int], TelemetrySample]
) -> None:
    loop = DeadlineLoop(1000.0, realtime=RealtimeOptions(manage_gc=True))
    sub = TelemetrySubscriber(server.endpoints.telemetry)
    seq = 0
    publishing = threading.Event()

    def tick(start: TickStart) -> None:
        nonlocal seq
        server.poll(handler)
        if not publishing.is_set():
            return
        prev = start.previous
        server.publish(dataclasses.replace(
            sample(seq),
            t_s=start.t_s,
            period_us=start.period_s * 1e6,
            compute_us=prev.compute_s * 1e6 if prev else 0.0,
            overrun=prev.overrun if prev else False,
        ))
        seq += 1

    thread = threading.Thread(target=loop.run, args=(tick,), daemon=True)
    thread.start()
    try:
        time.sleep(0.2)  # let the subscription reach the publisher before counting
        publishing.set()
        with LinkClient(server.endpoints) as client:
            got: list[TelemetrySample] = []
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                got += sub.receive(0.05)
                assert client.request(CommandKind.HEARTBEAT, timeout_s=1.0).ok
            got += sub.fill_gaps(client)  # anything the stream dropped comes back from the ring
    finally:
        loop.stop()
        thread.join(5.0)
        sub.close()
    got.sort(key=lambda s: s.seq)
    seqs = [s.seq for s in got]
    assert seqs == list(range(seqs[0], seqs[-1] + 1))
    assert len(seqs) > 500  # even on a loaded machine, most of the 1000 ticks ran
    assert sub.lost_ranges() == []
    assert all(s.period_us > 0 for s in got)
    stats = loop.stats()
    assert stats.ticks + stats.skipped_ticks > 1000  # the grid was kept: late ticks were skipped
    assert stats.gc_collections > 0
