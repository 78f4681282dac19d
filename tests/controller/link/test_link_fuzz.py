"""Malformed commands: every one is answered with a reason, and poll() never raises."""

from __future__ import annotations

import math
import random
import time
from typing import Any

import msgpack
import zmq

from controller.link import CommandKind, LinkServer, Reply
from controller.link.keys import load_keys

N_RANDOM = 3000

WRONG_TYPED: list[Any] = [
    None,
    1,
    "status",
    [1, 2, 3],
    {},
    {"kind": "status"},  # no id
    {"id": "1", "kind": "status"},
    {"id": True, "kind": "status"},
    {"id": 1},  # no kind
    {"id": 1, "kind": 5},
    {"id": 1, "kind": "fly_to_the_moon"},
    {"id": 1, "kind": "status", "args": [1]},
    {"id": 1, "kind": "status", "args": "x"},
    {"id": 1, "kind": "status", "args": {"x": float("nan")}},
    {"id": 1, "kind": "status", "args": {"x": {"y": float("inf")}}},
    {"id": 1, "kind": "status", "args": {1: 2}},
    {"id": 1, "kind": "status", "extra": 1},
    {"id": 1, "kind": "status", "args": {"deep": [[[[[[[[[[[1]]]]]]]]]]]}},
    {"id": 1, "kind": "replay", "args": {}},
    {"id": 1, "kind": "replay", "args": {"from_seq": "0", "to_seq": 5}},
    {"id": 1, "kind": "replay", "args": {"from_seq": 5, "to_seq": 1}},
    {"id": 1, "kind": "replay", "args": {"from_seq": -1, "to_seq": 1}},
    {"id": 1, "kind": "replay", "args": {"from_seq": 1.5, "to_seq": 2}},
]


def _refuse_all(kind: Any, args: Any) -> Any:
    raise AssertionError("a malformed command reached the handler")


def _exchange_all(
    server: LinkServer, payloads: list[list[bytes]], handler: Any = _refuse_all
) -> list[list[bytes]]:
    """Send every payload from one DEALER (as a REQ would frame it) and collect every reply."""
    dealer = zmq.Context.instance().socket(zmq.DEALER)
    load_keys().connect(dealer)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.setsockopt(zmq.SNDHWM, 0)
    dealer.setsockopt(zmq.RCVHWM, 0)
    dealer.connect(server.endpoints.command)
    replies: list[list[bytes]] = []
    failures: list[str] = []

    def checked(kind: Any, args: Any) -> Any:
        try:
            return handler(kind, args)
        except AssertionError as exc:
            failures.append(str(exc))
            raise

    deadline = time.monotonic() + 20.0
    sent = 0
    while len(replies) < len(payloads) and time.monotonic() < deadline:
        while sent < len(payloads) and sent - len(replies) < 50:
            dealer.send_multipart([b"", *payloads[sent]])
            sent += 1
        server.poll(checked)  # must never raise
        while dealer.poll(0):
            replies.append(dealer.recv_multipart())
    dealer.close()
    assert failures == []
    return replies


def _check_refusals(replies: list[list[bytes]], expected: int) -> list[dict[str, Any]]:
    assert len(replies) == expected
    decoded = []
    for frames in replies:
        assert frames[0] == b"" and len(frames) == 2
        reply = msgpack.unpackb(frames[1])
        assert reply["ok"] is False, reply
        assert isinstance(reply["reason"], str) and reply["reason"], reply
        decoded.append(reply)
    return decoded


def test_random_bytes_are_answered_with_a_reason(server: LinkServer) -> None:
    rng = random.Random(20151012)
    payloads = [[rng.randbytes(rng.randint(0, 64))] for _ in range(N_RANDOM)]
    _check_refusals(_exchange_all(server, payloads), N_RANDOM)


def test_mutated_valid_commands_are_answered_with_a_reason(server: LinkServer) -> None:
    rng = random.Random(7)
    valid = msgpack.packb({"id": 3, "kind": "set_impedance", "args": {"k": 1.0}})
    payloads = []
    for _ in range(1000):
        raw = bytearray(valid)
        for _ in range(rng.randint(1, 4)):
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        payloads.append([bytes(raw)])
    reached: list[tuple[Any, Any]] = []

    def handler(kind: CommandKind, args: dict[str, Any]) -> Reply:
        # a mutation may by chance still be a valid command; then it must be a well-formed one
        assert isinstance(kind, CommandKind) and isinstance(args, dict)
        for value in args.values():
            assert not isinstance(value, float) or math.isfinite(value)
        reached.append((kind, args))
        return Reply.accept()

    replies = _exchange_all(server, payloads, handler)
    assert len(replies) == 1000
    accepted = 0
    for frames in replies:
        reply = msgpack.unpackb(frames[1])
        assert reply["ok"] or reply["reason"], reply
        accepted += bool(reply["ok"])
    assert accepted == len(reached) < 1000


def test_wrong_typed_payloads_name_the_problem(server: LinkServer) -> None:
    payloads = [[msgpack.packb(p)] for p in WRONG_TYPED] + [[b"a", b"b"], []]
    decoded = _check_refusals(_exchange_all(server, payloads), len(payloads))
    reasons = [r["reason"] for r in decoded]
    assert "id: missing" in reasons[5]
    assert "unknown command 'fly_to_the_moon'" in reasons[10]
    assert "args.x: non-finite" in reasons[13]
    assert "args.x.y: non-finite" in reasons[14]
    assert "unknown command field(s): extra" in reasons[16]
    assert "nested deeper" in reasons[17]
    assert "from_seq" in reasons[18]
    assert "to_seq=1 must not be below from_seq=5" in reasons[20]
    assert "one message frame, got 2" in reasons[-2]
    assert "one message frame, got 0" in reasons[-1]
    assert decoded[12]["id"] == 1  # the id is echoed whenever it could be read
