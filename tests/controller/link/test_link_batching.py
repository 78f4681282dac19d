"""Telemetry batching: a batch leaves the controller when its oldest sample is `max_batch_age_s`
old by the tick clock (2 ms: at 200 Hz every sample at once) or when it holds `batch_samples`,
whichever comes first."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zmq

from controller.link import LinkEndpoints, LinkServer, TelemetrySample, codec
from controller.link.keys import load_keys
from tests.controller.link.conftest import make_sample


def _at(seq: int, rate_hz: float, t_s: float | None = None) -> TelemetrySample:
    return dataclasses.replace(
        make_sample(seq), t_s=seq / rate_hz if t_s is None else t_s, period_us=1e6 / rate_hz
    )


class _Wire:
    """A raw SUB socket: every telemetry message as the list of sequence numbers it carries."""

    def __init__(self, server: LinkServer) -> None:
        self._server = server
        self._sock = zmq.Context.instance().socket(zmq.SUB)
        load_keys().connect(self._sock)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.SUBSCRIBE, b"")
        self._sock.connect(server.endpoints.telemetry)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:  # PUB drops everything before the subscription lands
            server.send_empty_batch()
            if self._sock.poll(20):
                self.messages()
                return
        raise AssertionError("subscriber never joined")

    def messages(self, wait_s: float = 0.0) -> list[list[int]]:
        out: list[list[int]] = []
        if wait_s and not self._sock.poll(round(wait_s * 1000)):
            return out
        while True:
            try:
                raw = self._sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return [m for m in out if m]
            out.append([s.seq for s in codec.decode_batch(raw)[1]])

    def close(self) -> None:
        self._sock.close(linger=0)


def _server(**options: Any) -> LinkServer:
    return LinkServer(LinkEndpoints.loopback_any(), **options)


@pytest.fixture
def wire_and_server() -> Iterator[tuple[_Wire, LinkServer]]:
    server = _server()
    wire = _Wire(server)
    yield wire, server
    wire.close()
    server.close()


def test_at_200_hz_every_sample_goes_at_once(wire_and_server: tuple[_Wire, LinkServer]) -> None:
    wire, server = wire_and_server
    seen: list[list[int]] = []
    for seq in range(20):
        server.publish(_at(seq, 200.0))
        got = wire.messages(wait_s=2.0)
        assert got == [[seq]], f"sample {seq} waited for a batch"
        seen += got
    assert seen == [[s] for s in range(20)]


def test_a_longer_age_holds_a_sample_until_its_batch_is_due() -> None:
    server = _server(max_batch_age_s=0.005)
    wire = _Wire(server)
    try:
        seen: list[list[int]] = []
        for seq in range(20):
            server.publish(_at(seq, 200.0))
            got = wire.messages(wait_s=2.0 if seq % 2 else 0.05)
            if seq % 2 == 0:
                assert got == [], f"sample {seq} went out before its batch was a tick old"
            seen += got
        assert seen == [[s, s + 1] for s in range(0, 20, 2)]
    finally:
        wire.close()
        server.close()


def test_at_1_khz_batches_are_bounded_by_age(wire_and_server: tuple[_Wire, LinkServer]) -> None:
    wire, server = wire_and_server
    for seq in range(60):
        server.publish(_at(seq, 1000.0))
    server.flush()
    got: list[list[int]] = []
    deadline = time.monotonic() + 5.0
    while sum(map(len, got)) < 60 and time.monotonic() < deadline:
        got += wire.messages(wait_s=0.1)
    assert [len(m) for m in got] == [3] * 20  # the oldest of each is 2 ms old when it leaves
    assert [s for m in got for s in m] == list(range(60))


def test_the_count_bound_and_a_zero_age_and_a_clock_going_back() -> None:
    for options, times, expected in (
        ({"batch_samples": 3, "max_batch_age_s": 1.0}, [0.001 * s for s in range(7)], [3, 3]),
        ({"max_batch_age_s": 0.0}, [0.001 * s for s in range(4)], [1, 1, 1, 1]),
        # the loop restarted its clock: what was pending goes out with the new sample
        ({"max_batch_age_s": 1.0}, [5.0, 5.001, 0.0], [3]),
    ):
        server = _server(**options)
        wire = _Wire(server)
        try:
            for seq, t_s in enumerate(times):
                server.publish(_at(seq, 1000.0, t_s=t_s))
            got: list[list[int]] = []
            deadline = time.monotonic() + 5.0
            while sum(map(len, got)) < sum(expected) and time.monotonic() < deadline:
                got += wire.messages(wait_s=0.1)
            assert [len(m) for m in got] == expected, options
        finally:
            wire.close()
            server.close()


@pytest.mark.parametrize("age", [-0.001, 1.5, float("nan")])
def test_a_bad_batch_age_is_refused_with_its_limits(age: float) -> None:
    with pytest.raises(ValueError, match=r"max_batch_age_s=.* must lie in \[0, 1\] s"):
        _server(max_batch_age_s=age)
