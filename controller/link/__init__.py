"""Link between the controller and the backend: command RPC, emergency stop, telemetry stream.

Transport: ZeroMQ (pyzmq) with msgpack payloads.

- Brokerless: the controller binds three sockets and the backend connects; there is no message
  broker to install, supervise or lose, and the controller never waits on the backend (every
  controller-side operation is non-blocking and polled from the tick).
- Separate sockets per duty: commands (ROUTER, answered at most a few per tick), emergency stop
  (its own ROUTER, received by its own thread, so a stop is never queued behind commands or a busy
  tick), telemetry (PUB). PUB/SUB with high-water marks drops telemetry for a slow subscriber
  instead of growing memory or blocking the loop; the sequence numbers and the ring buffer let the
  recorder get the lost samples back (REPLAY).
- The same code runs over tcp on 127.0.0.1 and over ipc (Unix sockets) by changing the endpoint
  string in ControllerSettings.
- msgpack is compact (a telemetry row is about 150 bytes) and fast to pack in the tick, and carries
  the typed values of a command (ints, floats, strings, maps) without a schema compiler.
"""

from controller.contract.messages import CommandKind, Reply, TelemetrySample
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.ring import TelemetryRing
from controller.link.server import CommandHandler, EstopCallback, LinkServer
from controller.link.subscriber import SeqRange, TelemetrySubscriber

__all__ = [
    "CommandHandler",
    "CommandKind",
    "EstopCallback",
    "LinkClient",
    "LinkEndpoints",
    "LinkServer",
    "Reply",
    "SeqRange",
    "TelemetryRing",
    "TelemetrySample",
    "TelemetrySubscriber",
]
