"""Fixtures of the link tests: a sample factory, a recording handler, a loop thread owning a server."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from controller.link import CommandKind, LinkEndpoints, LinkServer, Reply, TelemetrySample
from controller.loop import DeadlineLoop, TickStart


def make_sample(seq: int) -> TelemetrySample:
    return TelemetrySample(
        seq=seq,
        t_s=seq * 1e-3,
        unix_time_s=1.7e9 + seq * 1e-3,
        drive_state="operation_enabled",
        mode="transparent",
        torque_controller="hinf",
        gait_phase="",
        gait_progress=0.0,
        knee_angle_rad=0.1 + seq * 1e-6,
        knee_velocity_rad_per_s=0.0,
        reference_angle_rad=0.0,
        reference_velocity_rad_per_s=0.0,
        stiffness_nm_per_rad=0.0,
        damping_nm_s_per_rad=0.0,
        desired_torque_nm=0.0,
        measured_torque_nm=0.01 * (seq % 100),
        deflection_rad=0.0,
        motor_velocity_command_rpm=0.0,
        motor_velocity_rpm=0.0,
        current_a=0.0,
        period_us=1000.0,
        compute_us=50.0,
        overrun=False,
        limit_flags=0,
        fault="",
    )


class RecordingHandler:
    """Accepts every command and remembers it; can be told to block inside the handler."""

    def __init__(self) -> None:
        self.calls: list[tuple[CommandKind, dict[str, Any]]] = []
        self.block_on: CommandKind | None = None
        self.entered = threading.Event()
        self.release = threading.Event()

    def __call__(self, kind: CommandKind, args: dict[str, Any]) -> Reply:
        self.calls.append((kind, args))
        if kind is self.block_on:
            self.entered.set()
            self.release.wait(10.0)
        return Reply.accept(kind=kind.value, args=args)

    def kinds(self) -> list[CommandKind]:
        return [kind for kind, _ in self.calls]


class ServerLoop:
    """A LinkServer driven by a real DeadlineLoop in its own thread, as in the controller process.

    Only the loop thread touches the server's sockets; the test thread steers it through flags.
    """

    def __init__(self, server: LinkServer, handler: Callable[[CommandKind, dict[str, Any]], Reply],
                 rate_hz: float = 500.0) -> None:
        self.server = server
        self.handler = handler
        self.loop = DeadlineLoop(rate_hz)
        self.publishing = threading.Event()
        self.next_seq = 0
        self._thread = threading.Thread(target=self._run, name="test-loop", daemon=True)

    def _tick(self, start: TickStart) -> None:
        self.server.poll(self.handler)
        if self.publishing.is_set():
            self.server.publish(make_sample(self.next_seq))
            self.next_seq += 1

    def _run(self) -> None:
        self.loop.run(self._tick)

    def __enter__(self) -> ServerLoop:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if isinstance(self.handler, RecordingHandler):
            self.handler.release.set()
        self.loop.stop()
        self._thread.join(5.0)


@pytest.fixture
def server() -> Iterator[LinkServer]:
    srv = LinkServer(LinkEndpoints.loopback_any())
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture
def handler() -> RecordingHandler:
    return RecordingHandler()


@pytest.fixture
def sample() -> Callable[[int], TelemetrySample]:
    return make_sample


@pytest.fixture
def run_loop() -> Callable[..., ServerLoop]:
    """`with run_loop(server, handler): ...` drives the server from a real deadline loop."""
    return ServerLoop
