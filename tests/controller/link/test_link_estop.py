"""The emergency stop: its own socket, its own thread, works while the tick is blocked."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack
import zmq

from controller.link import CommandKind, LinkClient, LinkEndpoints, LinkServer, Reply
from controller.link.keys import load_keys

Loop = Callable[..., Any]


def test_estop_works_while_the_tick_handler_is_blocked(
    server: LinkServer, handler: Any, run_loop: Loop
) -> None:
    stops: list[tuple[str, str]] = []
    server.on_estop = lambda reason: stops.append((reason, threading.current_thread().name))
    handler.block_on = CommandKind.CALIBRATE
    with run_loop(server, handler), LinkClient(server.endpoints) as client:
        replies: list[Reply] = []
        slow = threading.Thread(
            target=lambda: replies.append(client.request(CommandKind.CALIBRATE, timeout_s=5.0))
        )
        slow.start()
        assert handler.entered.wait(5.0), "the tick never reached the handler"
        t = time.perf_counter()
        stop = client.estop("patient pressed the button", timeout_s=1.0)
        latency_s = time.perf_counter() - t
        # the tick is still stuck in the handler, yet the drive was told to stop
        assert not handler.release.is_set()
        assert stop.ok, stop.reason
        assert stop.data["stopped"] is True
        assert latency_s < 0.5
        assert stops == [("patient pressed the button", "genu-estop")]
        assert server.estop_requested and server.estop_reason == "patient pressed the button"
        handler.release.set()
        slow.join(5.0)
        # once the tick runs again, the stop reaches the controller before any further command
        assert client.request(CommandKind.STATUS, timeout_s=2.0).ok
    assert replies and replies[0].ok
    assert handler.kinds() == [CommandKind.CALIBRATE, CommandKind.ESTOP, CommandKind.STATUS]
    # Marked applied: on_estop already stopped the drive, so the handler only records it.
    assert handler.calls[1][1] == {"reason": "patient pressed the button", "source": "estop", "applied": True}


def test_estop_is_handled_before_queued_commands(server: LinkServer, handler: Any) -> None:
    ctx = zmq.Context.instance()
    dealer = ctx.socket(zmq.DEALER)
    load_keys().connect(dealer)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(server.endpoints.command)
    for i in range(3):
        dealer.send_multipart([b"", msgpack.packb({"id": i, "kind": "heartbeat"})])
    time.sleep(0.1)  # the commands are queued on the controller's socket first
    with LinkClient(server.endpoints) as client:
        assert client.estop("stop", timeout_s=1.0).ok  # no tick is running: the thread answers
    deadline = time.monotonic() + 5.0
    while len(handler.calls) < 4 and time.monotonic() < deadline:
        server.poll(handler)
        time.sleep(0.002)
    dealer.close()
    assert handler.kinds() == [CommandKind.ESTOP] + [CommandKind.HEARTBEAT] * 3


def test_unreadable_message_on_the_estop_socket_still_stops(server: LinkServer) -> None:
    stops: list[str] = []
    server.on_estop = stops.append
    ctx = zmq.Context.instance()
    req = ctx.socket(zmq.REQ)
    load_keys().connect(req)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(server.endpoints.estop)
    req.send(b"\xc1\xff garbage")
    assert req.poll(2000)
    req.recv()
    req.close()
    assert server.estop_requested
    assert stops and "unreadable" in stops[0]
    server.clear_estop()
    assert not server.estop_requested


def test_estop_on_the_command_socket_stops_too(server: LinkServer, handler: Any, run_loop: Loop) -> None:
    stops: list[str] = []
    server.on_estop = stops.append
    with run_loop(server, handler), LinkClient(server.endpoints) as client:
        reply = client.request(CommandKind.ESTOP, {"reason": "from the console"}, timeout_s=2.0)
    assert reply.ok
    assert stops == ["from the console"]
    assert handler.kinds() == [CommandKind.ESTOP]  # once, not again from the queue


def test_failing_quick_stop_callback_is_reported_and_still_flagged(server: LinkServer) -> None:
    def broken(reason: str) -> None:
        raise OSError("CAN bus down")

    server.on_estop = broken
    with LinkClient(server.endpoints) as client:
        reply = client.estop("test", timeout_s=1.0)
    assert not reply.ok and "CAN bus down" in reply.reason
    assert server.estop_requested


def test_estop_without_a_controller_times_out_with_a_reason() -> None:
    with LinkClient(LinkEndpoints("tcp://127.0.0.1:9", "tcp://127.0.0.1:11", "tcp://127.0.0.1:13")) as c:
        reply = c.estop("nobody home", timeout_s=0.05, attempts=2)
    assert not reply.ok and "did not acknowledge" in reply.reason
    assert c.resets == 2


def test_the_link_threads_are_offered_for_real_time_priority(server: LinkServer) -> None:
    """app.controller_threads raises them with the loop: a normal-priority thread that holds the GIL
    while preempted by other load stalls the loop and its heartbeat."""
    import os

    from controller.loop import RealtimeOptions, RealtimeSession

    threads = server.threads
    assert [t.name for t in threads] == ["genu-estop", "genu-link", "genu-zap"]
    assert all(t.is_alive() for t in threads)
    tids = [t.native_id for t in threads]
    assert None not in tids
    before = [os.sched_getscheduler(tid) for tid in tids if tid is not None]
    session = RealtimeSession(RealtimeOptions(companion_fifo_priority=5, manage_gc=False), threads)
    session.enter()
    try:
        if session.companions_raised:
            assert all(os.sched_getscheduler(tid) == os.SCHED_FIFO for tid in tids if tid is not None)
    finally:
        session.exit()
    assert [os.sched_getscheduler(tid) for tid in tids if tid is not None] == before
