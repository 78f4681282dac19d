"""A stranger on the host, as its own process: plain ZeroMQ + msgpack at the controller's and the
simulator's endpoints, with no keys or with a key pair of its own and the controller's public key.
Prints, as JSON, every answer it got and every telemetry message it received.

    python -m tests.integration.attacker COMMAND TELEMETRY ESTOP SIM_CONTROL [SERVER_PUBLIC_KEY]
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from typing import Any

import msgpack
import zmq

#: What was tried on an unprotected link: limits widened to the device range, an 8 N m sine, enable.
COMMANDS: list[dict[str, Any]] = [
    {"kind": "open_session", "args": {"session": "mine", "account": "stranger"}},
    {"kind": "set_limits", "args": {"torque_limit_nm": 15.0, "knee_min_rad": -0.1, "knee_max_rad": 2.1}},
    {"kind": "set_mode", "args": {"mode": "torque_tracking",
                                  "signal": {"kind": "sine", "amplitude_nm": 8.0, "frequency_hz": 0.5}}},
    {"kind": "enable", "args": {}},
    {"kind": "reset_fault", "args": {}},
    {"kind": "heartbeat", "args": {}},
    {"kind": "status", "args": {}},
]  # fmt: skip


def _socket(ctx: zmq.Context[zmq.Socket[bytes]], kind: int, endpoint: str, server_key: bytes | None) -> Any:
    sock = ctx.socket(kind)
    sock.setsockopt(zmq.LINGER, 0)
    if server_key is not None:
        public, secret = zmq.curve_keypair()
        sock.setsockopt(zmq.CURVE_SERVERKEY, server_key)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, secret)
    sock.connect(endpoint)
    return sock


def main(argv: list[str]) -> int:
    command, telemetry, estop, sim_control = argv[:4]
    server_key = argv[4].encode() if len(argv) > 4 else None
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    answers: list[str] = []
    cmd = _socket(ctx, zmq.DEALER, command, server_key)
    stop = _socket(ctx, zmq.DEALER, estop, server_key)
    sim = _socket(ctx, zmq.DEALER, sim_control, server_key)
    sub = _socket(ctx, zmq.SUB, telemetry, server_key)
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    # Without waiting: a socket whose handshake the server refused has no peer and zmq says Again.
    with contextlib.suppress(zmq.Again):
        for i, request in enumerate(COMMANDS):
            cmd.send_multipart([b"", msgpack.packb({"id": i, **request})], zmq.NOBLOCK)
    with contextlib.suppress(zmq.Again):
        stop.send_multipart([b"", b"any bytes at all"], zmq.NOBLOCK)
    with contextlib.suppress(zmq.Again):
        sim.send_multipart([b"", msgpack.packb({"op": "inject", "fault": "spring_break"})], zmq.NOBLOCK)
    received = 0
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        for name, sock in (("command", cmd), ("estop", stop), ("sim", sim)):
            if sock.poll(0):
                answers.append(f"{name}: {sock.recv_multipart()!r}"[:200])
        if sub.poll(50):
            sub.recv()
            received += 1
    for sock in (cmd, stop, sim, sub):
        sock.close()
    ctx.term()
    print(json.dumps({"answers": answers, "telemetry_messages": received}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
