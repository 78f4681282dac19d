"""A stranger on the host at the simulated CAN bus, as its own process and as another user: started
by the test, it imports what it needs and then drops to uid/gid 65534 (nobody) before it opens any
connection. It tries python-can-remote to the `genu sim` server on loopback and puts two frames on the
bus: NMT "stop" for every node (which would silence the drive) and a frame of its own (0x7E5
"STRANGER"); and it asks the server for its trace web page. Prints, as JSON, what happened.

    python -m tests.integration.bus_attacker PORT
"""

from __future__ import annotations

import contextlib
import encodings.idna  # noqa: F401 - looked up by host name encoding, after the privileges are dropped
import http.client
import json
import os
import sys
from typing import Any

import can
import can_remote.client  # imported before the privileges are dropped, as the two below
import can_remote.websocket  # noqa: F401

NOBODY = 65534
FRAMES = (
    can.Message(arbitration_id=0x000, data=bytes([0x02, 0x00]), is_extended_id=False),
    can.Message(arbitration_id=0x7E5, data=b"STRANGER", is_extended_id=False),
)


def _bus(port: int) -> dict[str, Any]:
    outcome: dict[str, Any] = {"connected": False, "sent": 0, "error": ""}
    try:
        bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
    except Exception as exc:  # every way of being refused is an outcome
        outcome["error"] = f"{type(exc).__name__}: {exc}"[:200]
        return outcome
    outcome["connected"] = True
    try:
        for frame in FRAMES:
            bus.send(frame)
            outcome["sent"] += 1
    except Exception as exc:
        outcome["error"] = f"{type(exc).__name__}: {exc}"[:200]
    finally:
        with contextlib.suppress(Exception):
            bus.shutdown()
    return outcome


def _page(port: int) -> dict[str, Any]:
    try:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        conn.request("GET", "/")
        return {"status": conn.getresponse().status, "error": ""}
    except Exception as exc:
        return {"status": None, "error": f"{type(exc).__name__}: {exc}"[:200]}


def main(argv: list[str]) -> int:
    port = int(argv[0])
    with contextlib.suppress(Exception):
        can.interface._get_class_for_interface("remote")  # type: ignore[attr-defined]
    os.setgroups([])
    os.setgid(NOBODY)
    os.setuid(NOBODY)
    result = {"uid": os.getuid(), "bus": _bus(port), "page": _page(port)}
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
