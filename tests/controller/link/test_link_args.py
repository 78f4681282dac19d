"""Argument helpers for command handlers, and the estop socket under garbage."""

from __future__ import annotations

import math
import random
import time

import pytest
import zmq

from controller.errors import CommandRejected
from controller.link import LinkServer, Reply, args
from controller.link.keys import load_keys
from controller.modes import ControlMode


def test_number_names_the_field_and_the_limit() -> None:
    given = {"k": 30.0, "b": "x", "n": math.nan, "big": 400, "flag": True}
    assert args.number(given, "k", minimum=0.0, maximum=100.0) == 30.0
    with pytest.raises(CommandRejected, match=r"big=400 N m/rad outside \[0, 100\] N m/rad") as err:
        args.number(given, "big", minimum=0.0, maximum=100.0, unit="N m/rad")
    assert err.value.field == "big"
    with pytest.raises(CommandRejected, match="b: must be a number, not str"):
        args.number(given, "b", minimum=0.0, maximum=1.0)
    with pytest.raises(CommandRejected, match="n: non-finite"):
        args.number(given, "n", minimum=0.0, maximum=1.0)
    with pytest.raises(CommandRejected, match="flag: must be a number, not bool"):
        args.number(given, "flag", minimum=0.0, maximum=1.0)
    with pytest.raises(CommandRejected, match="missing: missing"):
        args.number(given, "missing", minimum=0.0, maximum=1.0)


def test_integer_text_and_choice() -> None:
    given = {"spring": 4, "who": "a" * 300, "mode": "transparent", "bad": "fly"}
    with pytest.raises(CommandRejected, match=r"spring=4 outside \[1, 3\]"):
        args.integer(given, "spring", minimum=1, maximum=3)
    with pytest.raises(CommandRejected, match="longer than 200"):
        args.text(given, "who")
    assert args.choice(given, "mode", ControlMode) is ControlMode.TRANSPARENT
    with pytest.raises(CommandRejected, match="bad='fly' is not one of: transparent"):
        args.choice(given, "bad", ControlMode)


def test_reply_constructors() -> None:
    assert Reply.accept(x=1) == Reply(True, "", {"x": 1})
    assert Reply.refuse("no", field="k") == Reply(False, "no", {"field": "k"})


def test_every_message_on_the_estop_socket_is_acknowledged(server: LinkServer) -> None:
    stops: list[str] = []
    server.on_estop = stops.append
    rng = random.Random(11)
    dealer = zmq.Context.instance().socket(zmq.DEALER)
    load_keys().connect(dealer)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(server.endpoints.estop)
    n = 300
    for _ in range(n):
        dealer.send_multipart([b"", rng.randbytes(rng.randint(0, 40))])
    replies = 0
    deadline = time.monotonic() + 10.0
    while replies < n and time.monotonic() < deadline:
        if dealer.poll(100):
            dealer.recv_multipart()
            replies += 1
    dealer.close()
    assert replies == n and len(stops) == n
    assert server.estop_requested
