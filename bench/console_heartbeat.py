"""A stand-in clinician console for benchmarks: its own process, as the real console is.

Sends HEARTBEAT every 200 ms and, whenever the controller reports the device not enabled, resets a
fault and sends ENABLE, so the controller's tick runs its enabled path. Prints one line per ENABLE
accepted ("enabled N") so the benchmark can count them. Run in a process of its own so that its
Python thread never holds the controller's interpreter lock (a normal-priority thread holding it
while preempted would stall a SCHED_FIFO loop thread: priority inversion through the GIL).

    python -m bench.console_heartbeat COMMAND_ENDPOINT TELEMETRY_ENDPOINT ESTOP_ENDPOINT
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind

#: The console's heartbeat period (the backend console sends one every 200 ms).
HEARTBEAT_PERIOD_S = 0.2


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    halt = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        halt.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    client = LinkClient(LinkEndpoints(*args))
    enables = 0
    try:
        # Motion commands need a session on the controller (controller/session_gate.py).
        client.request(CommandKind.OPEN_SESSION, {"session": "bench-live", "account": "bench"}, timeout_s=2.0)
        while not halt.is_set():
            client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)
            status = client.request(CommandKind.STATUS, None, timeout_s=0.5)
            if status.ok and not status.data.get("enabled"):
                if status.data.get("fault"):
                    client.request(CommandKind.RESET_FAULT, None, timeout_s=0.5)
                if client.request(CommandKind.ENABLE, None, timeout_s=0.5).ok:
                    enables += 1
                    print(f"enabled {enables}", flush=True)
            halt.wait(HEARTBEAT_PERIOD_S)
    finally:
        client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
