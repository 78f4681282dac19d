"""A stand-in for the backend, as its own process, so a test can kill it with SIGKILL.

It does what the backend does on the link during a session: heartbeats for the clinician's console
every 0.2 s, and records the telemetry stream. After every batch it writes, atomically, the last
sequence number it stored, the stream id and when it last sent a heartbeat, so that after the kill
a test knows exactly what a restarted backend would resume from.

    python -m tests.integration.backend_standin COMMAND TELEMETRY ESTOP STATE_FILE
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind
from controller.link.subscriber import TelemetrySubscriber

HEARTBEAT_PERIOD_S = 0.2


def main(argv: list[str]) -> int:
    command, telemetry, estop, state_file = argv
    endpoints = LinkEndpoints(command, telemetry, estop)
    state = Path(state_file)
    client = LinkClient(endpoints)
    subscriber = TelemetrySubscriber(endpoints.telemetry)
    last_seq = -1
    last_heartbeat_s = 0.0
    next_heartbeat = time.monotonic()
    while True:
        if time.monotonic() >= next_heartbeat:
            client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)
            last_heartbeat_s = time.time()
            next_heartbeat += HEARTBEAT_PERIOD_S
        samples = subscriber.receive(0.02)
        samples += subscriber.fill_gaps(client)
        if samples:
            last_seq = max(last_seq, max(s.seq for s in samples))
        tmp = state.with_suffix(".tmp")
        tmp.write_text(
            json.dumps(
                {"last_seq": last_seq, "stream_id": subscriber.stream_id, "heartbeat_s": last_heartbeat_s}
            )
        )
        os.replace(tmp, state)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
