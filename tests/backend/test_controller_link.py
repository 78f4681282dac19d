"""`ControllerLink` over the controller's real ZeroMQ link (a LinkServer on loopback in this process)."""

from __future__ import annotations

import threading
import time
from typing import Any

from backend.device_link import ControllerLink
from backend.recorder import Recorder
from backend.settings import BackendSettings
from controller.link import LinkClient, LinkEndpoints, LinkServer, Reply, TelemetrySubscriber
from controller.link.messages import CommandKind, TelemetrySample


class ServerThread:
    """Owns the LinkServer's sockets in one thread, as the controller's loop does."""

    def __init__(self, make: Any) -> None:
        self.server = LinkServer(LinkEndpoints.loopback_any())
        self.make = make
        self.to_publish = 0
        self.next_seq = 0
        self.commands: list[CommandKind] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _handle(self, kind: CommandKind, args: dict[str, Any]) -> Reply:
        self.commands.append(kind)
        return Reply.accept(device_kind="simulated", enabled=kind is CommandKind.ENABLE)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.server.poll(self._handle)
            with self._lock:
                count, self.to_publish = self.to_publish, 0
            for _ in range(count):
                self.server.publish(self.make(self.next_seq))
                self.next_seq += 1
            self.server.flush()
            time.sleep(0.001)
        self.server.close()

    def publish(self, count: int) -> None:
        with self._lock:
            self.to_publish += count

    def __enter__(self) -> ServerThread:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)


def test_commands_telemetry_and_chunked_replay_over_the_real_link(env, tmp_path) -> None:
    make = env.controller.make_sample
    with ServerThread(make) as controller:
        endpoints = controller.server.endpoints
        settings = BackendSettings(
            db_path=tmp_path / "x.sqlite",
            controller_command_endpoint=endpoints.command,
            controller_telemetry_endpoint=endpoints.telemetry,
            controller_estop_endpoint=endpoints.estop,
        )
        link = ControllerLink(
            LinkClient(endpoints), TelemetrySubscriber(settings.controller_telemetry_endpoint)
        )
        try:
            assert link.request(CommandKind.STATUS, None, timeout_s=2.0).ok
            received: list[TelemetrySample] = []
            deadline = time.monotonic() + 10
            while not received and time.monotonic() < deadline:  # the SUB socket joins asynchronously
                controller.publish(5)
                received += link.receive(0.05)
            assert received and received[0] == make(received[0].seq)
            controller.publish(1500)
            while controller.next_seq < received[0].seq + 1500:
                link.receive(0.02)
            # 1200 samples come back through several REPLAY chunks (500 rows each on the controller).
            reply = link.request(CommandKind.REPLAY, {"from_seq": 10, "to_seq": 1209}, timeout_s=2.0)
            samples = reply.data["samples"]
            assert reply.ok and [s.seq for s in samples] == list(range(10, 1210))
            assert samples[100] == make(110)

            # The recorder fills a gap through the same link.
            client = env.client()
            env.login(client, "clinician")
            patient = env.create_patient(client)
            sid = client.post(
                "/api/sessions",
                json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"},
            ).json()["id"]
            recorder = Recorder(env.svc.store, link, env.clock)
            recorder.begin(sid)
            recorder.ingest([make(s) for s in range(0, 100)] + [make(s) for s in range(150, 300)])
            assert recorder.missing_ranges() == ((100, 149),)
            result = recorder.finish()
            assert result.complete and result.sample_count == 300
            assert link.estop("test stop").ok
        finally:
            link.close()
