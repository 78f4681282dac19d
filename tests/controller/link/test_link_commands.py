"""Command round trips, refusals and the lazy-pirate reset, over tcp on 127.0.0.1 and over ipc."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zmq

from controller.errors import CommandRejected, ConfigurationError
from controller.link import CommandKind, LinkClient, LinkEndpoints, LinkServer, Reply
from controller.link.keys import load_keys
from controller.settings import ControllerSettings

Loop = Callable[..., Any]


def test_round_trip_passes_kind_and_args_to_the_handler(
    server: LinkServer, handler: Any, run_loop: Loop
) -> None:
    args: dict[str, Any] = {"stiffness_nm_per_rad": 30.0, "phases": ["mid_stance", 2], "nested": {"a": None}}
    with run_loop(server, handler), LinkClient(server.endpoints) as client:
        reply = client.request(CommandKind.SET_IMPEDANCE, args, timeout_s=2.0)
        status = client.request(CommandKind.STATUS, timeout_s=2.0)
    assert reply == Reply(True, "", {"kind": "set_impedance", "args": args})
    assert status.ok and status.data["args"] == {}
    assert handler.calls == [(CommandKind.SET_IMPEDANCE, args), (CommandKind.STATUS, {})]


def test_round_trip_over_ipc(tmp_path: Path, handler: Any, run_loop: Loop) -> None:
    endpoints = LinkEndpoints(
        f"ipc://{tmp_path}/cmd", f"ipc://{tmp_path}/tel", f"ipc://{tmp_path}/stop"
    )
    with LinkServer(endpoints) as server, run_loop(server, handler), LinkClient(endpoints) as client:
        assert client.request(CommandKind.HEARTBEAT, timeout_s=2.0).ok
        assert client.estop("ipc test", timeout_s=2.0).ok
        deadline = time.monotonic() + 5.0
        while len(handler.calls) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)  # the next tick hands the stop to the handler
    assert handler.kinds() == [CommandKind.HEARTBEAT, CommandKind.ESTOP]


def test_handler_refusals_and_failures_become_replies(server: LinkServer, run_loop: Loop) -> None:
    def handler(kind: CommandKind, args: dict[str, Any]) -> Reply:
        if kind is CommandKind.ENABLE:
            raise CommandRejected("torque_limit_nm=20 exceeds 15 N m", field="torque_limit_nm")
        if kind is CommandKind.CALIBRATE:
            raise RuntimeError("bug")
        if kind is CommandKind.STATUS:
            return "not a reply"  # type: ignore[return-value]
        return Reply.accept(data=object())  # cannot travel

    with run_loop(server, handler), LinkClient(server.endpoints) as client:
        enable = client.request(CommandKind.ENABLE, timeout_s=2.0)
        calibrate = client.request(CommandKind.CALIBRATE, timeout_s=2.0)
        status = client.request(CommandKind.STATUS, timeout_s=2.0)
        other = client.request(CommandKind.DISABLE, timeout_s=2.0)
    assert not enable.ok and "exceeds 15 N m" in enable.reason
    assert enable.data["field"] == "torque_limit_nm"
    assert not calibrate.ok and "internal error" in calibrate.reason and "RuntimeError" in calibrate.reason
    assert not status.ok and "no reply" in status.reason
    assert not other.ok and "could not be encoded" in other.reason


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused_on_both_sides(
    server: LinkServer, handler: Any, run_loop: Loop, value: float
) -> None:
    with run_loop(server, handler), LinkClient(server.endpoints) as client:
        local = client.request(CommandKind.SET_IMPEDANCE, {"k": [1.0, value]}, timeout_s=2.0)
        ctx = zmq.Context.instance()
        raw = ctx.socket(zmq.REQ)
        load_keys().connect(raw)
        raw.setsockopt(zmq.LINGER, 0)
        raw.connect(server.endpoints.command)
        raw.send(msgpack.packb({"id": 7, "kind": "set_impedance", "args": {"k": [1.0, value]}}))
        assert raw.poll(2000)
        remote = msgpack.unpackb(raw.recv())
        raw.close()
    assert not local.ok and "args.k[1]: non-finite" in local.reason
    assert remote["ok"] is False and "args.k[1]: non-finite" in remote["reason"] and remote["id"] == 7
    assert handler.calls == []


def test_timeout_resets_the_socket_and_the_next_request_works(
    server: LinkServer, handler: Any, run_loop: Loop
) -> None:
    with LinkClient(server.endpoints) as client:
        t = time.perf_counter()
        reply = client.request(CommandKind.STATUS, timeout_s=0.2)  # nobody polls yet
        assert time.perf_counter() - t < 1.0
        assert not reply.ok and "within 0.2 s" in reply.reason and reply.data["timeout"] is True
        assert client.resets == 1
        with run_loop(server, handler):
            again = client.request(CommandKind.HEARTBEAT, timeout_s=2.0)
    assert again.ok and again.data["kind"] == "heartbeat"
    # the stale STATUS (if it left the discarded socket at all) was answered into the void and did
    # not confuse the new socket
    assert handler.kinds() in ([CommandKind.STATUS, CommandKind.HEARTBEAT], [CommandKind.HEARTBEAT])


def test_bad_client_arguments_are_refused_before_sending(server: LinkServer) -> None:
    with LinkClient(server.endpoints) as client:
        with pytest.raises(ValueError, match=r"timeout_s=.*\(0, 60.0\] s"):
            client.request(CommandKind.STATUS, timeout_s=0.0)
        with pytest.raises(TypeError, match="CommandKind"):
            client.request("status", timeout_s=1.0)  # type: ignore[arg-type]
        reply = client.request(CommandKind.STATUS, [1, 2], timeout_s=1.0)  # type: ignore[arg-type]
        assert not reply.ok and "args: must be a map" in reply.reason
        huge = client.request(CommandKind.STATUS, {"n": 2**70}, timeout_s=1.0)
        assert not huge.ok and "args.n: integer" in huge.reason and "64-bit" in huge.reason
        surrogate = client.request(CommandKind.STATUS, {"s": "\udc80"}, timeout_s=1.0)
        assert not surrogate.ok and "cannot be encoded" in surrogate.reason
        odd = client.request(CommandKind.STATUS, {"x": object()}, timeout_s=1.0)
        assert not odd.ok and "args.x: unsupported value of type object" in odd.reason


def test_at_most_a_few_commands_per_poll(server: LinkServer, handler: Any) -> None:
    ctx = zmq.Context.instance()
    dealer = ctx.socket(zmq.DEALER)
    load_keys().connect(dealer)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(server.endpoints.command)
    for i in range(10):
        dealer.send_multipart([b"", msgpack.packb({"id": i, "kind": "heartbeat"})])
    deadline = time.monotonic() + 5.0
    counts: list[int] = []
    while sum(counts) < 10 and time.monotonic() < deadline:
        n = server.poll(handler)
        if n:
            counts.append(n)
        time.sleep(0.005)
    dealer.close()
    assert sum(counts) == 10
    assert max(counts) <= server.max_commands_per_poll == 4


def test_endpoints_come_from_the_settings() -> None:
    settings = ControllerSettings(
        link_command_endpoint="tcp://127.0.0.1:*",
        link_telemetry_endpoint="tcp://127.0.0.1:*",
        link_estop_endpoint="tcp://127.0.0.1:*",
    )
    assert LinkEndpoints.from_settings(ControllerSettings()).command == "tcp://127.0.0.1:5560"
    with LinkServer.from_settings(settings) as server:
        for endpoint in (server.endpoints.command, server.endpoints.telemetry, server.endpoints.estop):
            assert endpoint.startswith("tcp://127.0.0.1:") and not endpoint.endswith("*")


def test_bad_or_busy_endpoints_are_refused_naming_the_setting(server: LinkServer) -> None:
    with pytest.raises(ConfigurationError, match=re.escape("link_estop_endpoint='udp://127.0.0.1:1'")):
        LinkEndpoints("tcp://127.0.0.1:*", "tcp://127.0.0.1:*", "udp://127.0.0.1:1")
    with pytest.raises(ConfigurationError, match=r"link_telemetry_endpoint=.*already used by link_command"):
        LinkEndpoints("tcp://127.0.0.1:7000", "tcp://127.0.0.1:7000", "tcp://127.0.0.1:*")
    busy = server.endpoints.telemetry
    with pytest.raises(ConfigurationError, match=re.escape(f"link_telemetry_endpoint='{busy}': cannot bind")):
        LinkServer(LinkEndpoints("tcp://127.0.0.1:*", busy, "tcp://127.0.0.1:*"))
