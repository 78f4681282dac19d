"""Telemetry: ring buffer, sequence gaps, replay after a subscriber restart, nothing lost."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from controller.link import LinkClient, LinkEndpoints, LinkServer, TelemetryRing, TelemetrySubscriber
from controller.link.keys import load_keys
from controller.link.messages import TelemetrySample

Loop = Callable[..., Any]
Sample = Callable[[int], TelemetrySample]


def _receive_until(sub: TelemetrySubscriber, done: Callable[[list[TelemetrySample]], bool],
                   timeout_s: float = 5.0) -> list[TelemetrySample]:
    got: list[TelemetrySample] = []
    deadline = time.monotonic() + timeout_s
    while not done(got) and time.monotonic() < deadline:
        got += sub.receive(0.05)
    return got


def _connect(server: LinkServer, sample: Sample, **options: Any) -> TelemetrySubscriber:
    """A subscriber that has certainly joined (PUB drops everything before the subscription lands)."""
    sub = TelemetrySubscriber(server.endpoints.telemetry, **options)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        # an empty batch carries no sample and no sequence number, only the stream id
        server.send_empty_batch()
        assert sub.receive(0.02) == []
        if sub.received_messages > 0:
            return sub
    raise AssertionError("subscriber never joined")


def test_ring_is_preallocated_bounded_and_replays_in_chunks() -> None:
    ring = TelemetryRing(100)
    assert ring.oldest_seq == ring.newest_seq == -1
    for seq in range(250):
        ring.append(seq, seq.to_bytes(4, "big"))
    assert (ring.oldest_seq, ring.newest_seq) == (150, 249)
    rows, next_seq = ring.rows(0, 249, max_rows=30)
    assert [int.from_bytes(r, "big") for r in rows] == list(range(150, 180))
    assert next_seq == 180
    rows, next_seq = ring.rows(240, 300, max_rows=30)
    assert len(rows) == 10 and next_seq == 301
    with pytest.raises(ValueError, match="seq=249 must be greater than the last one, 249"):
        ring.append(249, b"")
    assert TelemetryRing().capacity >= 60_000  # ≥ 60 s at 1 kHz


def test_samples_arrive_in_order_and_decode_exactly(server: LinkServer, sample: Sample) -> None:
    sub = _connect(server, sample)
    for seq in range(103):  # 103: not a multiple of the batch size, the rest goes with flush()
        server.publish(sample(seq))
    server.flush()
    got = _receive_until(sub, lambda g: len(g) >= 103)
    sub.close()
    assert [s.seq for s in got] == list(range(103))
    assert got[42] == sample(42)
    assert sub.missing_ranges() == []


def test_gaps_in_the_stream_are_detected(server: LinkServer, sample: Sample) -> None:
    sub = _connect(server, sample)
    for seq in [*range(0, 10), *range(15, 20), *range(40, 45)]:
        server.publish(sample(seq))
    server.flush()
    got = _receive_until(sub, lambda g: len(g) >= 20)
    assert len(got) == 20
    assert sub.missing_ranges() == [(10, 14), (20, 39)]
    assert sub.next_seq == 45
    sub.close()


def test_replay_after_a_subscriber_restart_loses_nothing(
    server: LinkServer, handler: Any, run_loop: Loop
) -> None:
    """The recorder stops for 0.3 s while the loop publishes at 500 Hz, then catches up by REPLAY."""
    with run_loop(server, handler) as loop, LinkClient(server.endpoints) as client:
        first = TelemetrySubscriber(server.endpoints.telemetry)
        loop.publishing.set()
        stored = _receive_until(first, lambda g: len(g) >= 100)
        first.close()
        assert len(stored) >= 100
        time.sleep(0.3)  # the loop publishes about 150 samples nobody receives
        second = TelemetrySubscriber(
            server.endpoints.telemetry, expect_seq=stored[-1].seq + 1, expect_stream=first.stream_id
        )
        live = _receive_until(second, lambda g: len(g) >= 50)
        missing = second.missing_ranges()
        assert len(missing) == 1
        assert missing[0][0] == stored[-1].seq + 1
        assert missing[0][1] - missing[0][0] + 1 >= 100
        recovered = second.fill_gaps(client, timeout_s=2.0)
        second.close()
    seqs = [s.seq for s in stored] + [s.seq for s in recovered] + [s.seq for s in live]
    assert seqs == list(range(stored[0].seq, live[-1].seq + 1))  # contiguous: no sample lost
    assert second.missing_ranges() == [] and second.lost_ranges() == []


def test_replay_reports_what_the_ring_no_longer_holds(handler: Any, run_loop: Loop, sample: Sample) -> None:
    with LinkServer(LinkEndpoints.loopback_any(), ring_capacity=50) as server:
        sub = _connect(server, sample, expect_seq=0)
        for seq in [0, *range(200, 260)]:  # 1..199 never reach the subscriber; 1..209 overwritten
            server.publish(sample(seq))
        server.flush()
        got = _receive_until(sub, lambda g: len(g) >= 61)
        assert sub.missing_ranges() == [(1, 199)]
        with run_loop(server, handler), LinkClient(server.endpoints) as client:
            recovered = sub.fill_gaps(client)
        sub.close()
    assert len(got) == 61
    assert recovered == []  # 1..199 were never published... and 210.. were received live
    assert sub.lost_ranges() == [(1, 199)]
    assert sub.missing_ranges() == []


def test_replay_in_chunks_recovers_a_long_gap(handler: Any, run_loop: Loop, sample: Sample) -> None:
    with LinkServer(LinkEndpoints.loopback_any()) as server:
        for seq in range(3000):
            server.publish(sample(seq))  # no subscriber yet: all of these are gone from the stream
        assert server.wait_sent()
        sub = _connect(server, sample, expect_seq=0)
        server.publish(sample(3000))
        server.flush()
        assert _receive_until(sub, lambda g: len(g) >= 1)[0].seq == 3000
        assert sub.missing_ranges() == [(0, 2999)]
        with run_loop(server, handler), LinkClient(server.endpoints) as client:
            recovered = sub.fill_gaps(client)
        sub.close()
    assert [s.seq for s in recovered] == list(range(3000))
    assert recovered[1234] == sample(1234)
    assert server.replay(10, 12) == [sample(10), sample(11), sample(12)]


def test_a_controller_restart_starts_a_new_stream(sample: Sample) -> None:
    with LinkServer(LinkEndpoints.loopback_any()) as server:
        sub = _connect(server, sample)
        for seq in [0, 1, 2, 5, 6]:
            server.publish(sample(seq))
        server.flush()
        _receive_until(sub, lambda g: len(g) >= 5)
    with LinkServer(LinkEndpoints("tcp://127.0.0.1:*", sub_endpoint := server.endpoints.telemetry,
                                  "tcp://127.0.0.1:*")) as restarted:
        assert restarted.endpoints.telemetry == sub_endpoint
        deadline = time.monotonic() + 5.0
        got: list[TelemetrySample] = []
        seq = 0
        while not got and time.monotonic() < deadline:
            restarted.publish(sample(seq))
            restarted.flush()
            seq += 1
            got = sub.receive(0.02)
    sub.close()
    assert got  # whatever number the new run is at, it is a new stream, not a gap
    assert sub.restarts == 1 and sub.stream_id == restarted.stream_id
    assert sub.lost_ranges() == [(3, 4)]
    assert sub.missing_ranges() == []


def test_malformed_telemetry_is_counted_not_raised(sample: Sample) -> None:
    import zmq

    pub = zmq.Context.instance().socket(zmq.PUB)
    load_keys().serve(pub)
    pub.setsockopt(zmq.LINGER, 0)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    sub = TelemetrySubscriber(f"tcp://127.0.0.1:{port}")
    deadline = time.monotonic() + 5.0
    while sub.malformed_messages < 3 and time.monotonic() < deadline:
        for raw in (b"\xc1", b"\x92\x00\x91\x93\x01\x02\x03", b"\x90"):
            pub.send(raw)
        sub.receive(0.02)
    sub.close()
    pub.close()
    assert sub.malformed_messages >= 3
