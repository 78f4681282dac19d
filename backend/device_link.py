"""Everything the backend asks of the controller process goes through `DeviceLink`.

The controller's link client (controller/link) implements it through `ControllerLink`; tests use an
in-process telemetry source that produces real `TelemetrySample` objects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from backend.settings import BackendSettings
from controller.contract.messages import CommandKind, Reply, TelemetrySample
from controller.link import LinkClient, LinkEndpoints, TelemetrySubscriber, codec

#: The controller's reply, as the contract defines it (the name kept for the backend's callers).
LinkReply = Reply


class DeviceLink(Protocol):
    def request(
        self, kind: CommandKind, args: Mapping[str, Any] | None = None, timeout_s: float = 1.0
    ) -> LinkReply:
        """Send one command and wait for its reply (ok=False with a reason when refused or timed out)."""
        ...

    def estop(self, reason: str) -> LinkReply:
        """Quick stop on the dedicated high-priority channel."""
        ...

    def receive(self, timeout_s: float) -> list[TelemetrySample]:
        """Telemetry samples that arrived since the last call, in arrival order."""
        ...

    def close(self) -> None: ...


def samples_from_reply(reply: LinkReply) -> list[TelemetrySample]:
    """Samples carried by a REPLAY reply (`data["samples"]`: samples or rows in field order)."""
    raw: Sequence[Any] = reply.data.get("samples", ()) if reply.ok else ()
    return [s if isinstance(s, TelemetrySample) else TelemetrySample.from_row(s) for s in raw]


class ControllerLink:
    """`DeviceLink` over the controller's ZeroMQ link (controller.link): RPC, estop and telemetry.

    A REPLAY is answered by the controller in chunks of packed rows; this adapter follows `next_seq`
    until the range is served and returns the samples in `data["samples"]`, so the recorder sees one
    reply per missing range. Rows from another controller run (another stream id) are not returned.
    """

    def __init__(self, client: LinkClient, subscriber: TelemetrySubscriber) -> None:
        self._client = client
        self._subscriber = subscriber

    @staticmethod
    def _reply(raw: Reply) -> LinkReply:
        return LinkReply(ok=raw.ok, reason=raw.reason, data=dict(raw.data))

    def request(
        self, kind: CommandKind, args: Mapping[str, Any] | None = None, timeout_s: float = 1.0
    ) -> LinkReply:
        if kind is CommandKind.REPLAY and args is not None:
            return self._replay(int(args["from_seq"]), int(args["to_seq"]), timeout_s)
        return self._reply(self._client.request(kind, dict(args) if args else None, timeout_s))

    def _replay(self, from_seq: int, to_seq: int, timeout_s: float) -> LinkReply:
        samples: list[TelemetrySample] = []
        seq = from_seq
        while seq <= to_seq:
            raw = self._client.request(CommandKind.REPLAY, {"from_seq": seq, "to_seq": to_seq}, timeout_s)
            if not raw.ok:
                return LinkReply(bool(samples), raw.reason, {"samples": samples})
            stream = self._subscriber.stream_id
            if stream is not None and raw.data.get("stream_id") != stream:
                return LinkReply(False, "replay from another controller run", {"samples": samples})
            packed = raw.data.get("packed_rows", b"")
            next_seq = raw.data.get("next_seq")
            if not isinstance(packed, bytes) or not isinstance(next_seq, int):
                return LinkReply(bool(samples), "malformed replay reply", {"samples": samples})
            samples.extend(s for s in codec.decode_rows(packed) if seq <= s.seq <= to_seq)
            if next_seq <= seq:  # the ring no longer holds the rest
                break
            seq = next_seq
        return LinkReply(True, "", {"samples": samples})

    def estop(self, reason: str) -> LinkReply:
        return self._reply(self._client.estop(reason))

    def receive(self, timeout_s: float) -> list[TelemetrySample]:
        return self._subscriber.receive(timeout_s)

    def close(self) -> None:
        self._subscriber.close()
        self._client.close()


def connect_controller(settings: BackendSettings) -> ControllerLink:
    """Open the link to the controller process named by the settings' endpoints."""
    endpoints = LinkEndpoints(
        command=settings.controller_command_endpoint,
        telemetry=settings.controller_telemetry_endpoint,
        estop=settings.controller_estop_endpoint,
    )
    return ControllerLink(LinkClient(endpoints), TelemetrySubscriber(endpoints.telemetry))
