"""The frames of one tick (RPDO1, the controller heartbeat when due, SYNC), sent as one burst in order.

Through canopen's `Network.send_message` every frame builds a `can.Message`, takes canopen's send
lock, goes through the interface's own encoder and ends in its own write: about 20-30 us of the loop
thread's CPU per frame over python-can-remote (bench/bench_loop.py `--calls`), two or three frames a
tick. The EPOS master hands the tick's frames to one `FrameBurst` instead:

- `BusBurst`, for every python-can interface (socketcan, pcan, kvaser, virtual, ...): `bus.send`
  per frame, in order, under canopen's send lock, exactly what canopen would have sent.
- `RemoteBurst`, for python-can-remote (the `remote` interface, a CAN bus reached over a WebSocket,
  which is how `genu sim` is reached and how a CAN adapter on another machine would be): the same
  frames in the interface's own binary encoding, all in one socket write, under the WebSocket's own
  send lock (which canopen's other senders, such as SDO, also end in). Masking keys aside, the bytes
  are those python-can-remote 0.3.0 (pinned in pyproject.toml) writes for the same frames one by one
  (tests/controller/device/test_frame_burst.py); only the system calls and the Python work differ.

Which one is a property of the bus the master was given, never of simulation: the control code
path is the same for every bus.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any, Protocol

import can
from can_remote.client import RemoteBus
from can_remote.protocol import BINARY_MESSAGE_TYPE, BINARY_MSG_STRUCT

from controller.errors import DeviceError

#: One CAN frame of a burst: 11-bit identifier (COB-ID) and data (0-8 bytes).
Frame = tuple[int, bytes]

_MAX_STANDARD_ID = 0x7FF
_MAX_DATA_BYTES = 8
#: WebSocket (RFC 6455): FIN bit + binary opcode; the mask bit of the length byte (client frames).
_WS_FIN_BINARY = 0x82
_WS_MASKED = 0x80
#: Longest payload: type byte, header, 8 data bytes; the mask stream covers it in whole key words.
_STREAM_WORDS = (1 + BINARY_MSG_STRUCT.size + _MAX_DATA_BYTES + 3) // 4
_STREAM_BYTES = 4 * _STREAM_WORDS


class FrameBurst(Protocol):
    """Sends frames in the given order; raises what the bus raises."""

    def send(self, frames: Sequence[Frame]) -> None: ...


def _check(frames: Sequence[Frame]) -> None:
    for cob_id, data in frames:
        if not 0 <= cob_id <= _MAX_STANDARD_ID or len(data) > _MAX_DATA_BYTES:
            raise DeviceError(f"frame 0x{cob_id:X} with {len(data)} data bytes is not a CANopen frame")


class BusBurst:
    """Any python-can bus: one `bus.send` per frame, as canopen's `Network.send_message` does."""

    def __init__(self, network: Any) -> None:
        self._network = network

    def send(self, frames: Sequence[Frame]) -> None:
        _check(frames)
        network = self._network
        bus = network.bus
        if bus is None:
            raise DeviceError("not connected to a CAN bus")
        with network.send_lock:
            for cob_id, data in frames:
                bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        network.check()  # a dead receive thread is raised here, as canopen does on every send


class RemoteBurst:
    """python-can-remote's binary protocol: every frame of the burst, WebSocket-framed, in one write.

    Each CAN frame stays one WebSocket message (type byte, `BINARY_MSG_STRUCT` header, data), masked
    with its own random key as a client must (RFC 6455 sec. 5.3); the server reads them one by one
    from the stream, as if they had been written separately.
    """

    def __init__(self, network: Any, bus: RemoteBus) -> None:
        self._network = network
        self._ws = bus.remote_protocol._ws  # python-can-remote 0.3.0: the connection's WebSocket
        self._headers: dict[tuple[int, int], bytes] = {}

    @staticmethod
    def usable(bus: can.BusABC) -> bool:
        """True for a python-can-remote bus that negotiated the binary protocol (JSON is left to it)."""
        protocol = getattr(bus, "remote_protocol", None)
        ws = getattr(protocol, "_ws", None)
        return (
            isinstance(bus, RemoteBus)
            and getattr(protocol, "_use_binary", False) is True
            and ws is not None
            and getattr(ws, "mask", None) is True
            and hasattr(ws, "_send_lock")
            and hasattr(ws, "socket")
        )

    def encode(self, frames: Sequence[Frame]) -> bytes:
        """The bytes python-can-remote writes for these frames (masking keys aside)."""
        _check(frames)
        # One fresh key for the burst (each frame carries it); its byte stream as one integer, of
        # which each frame takes its first n bytes: one XOR per frame instead of one per byte.
        mask = random.getrandbits(32).to_bytes(4, "big")
        stream = int.from_bytes(mask * _STREAM_WORDS, "big")
        out = bytearray()
        headers = self._headers
        for cob_id, data in frames:
            header = headers.get((cob_id, len(data)))
            if header is None:  # timestamp 0.0 and no flags, as for a fresh can.Message
                header = bytes((BINARY_MESSAGE_TYPE,)) + BINARY_MSG_STRUCT.pack(0.0, cob_id, len(data), 0)
                headers[(cob_id, len(data))] = header
            payload = header + data
            n = len(payload)
            out += bytes((_WS_FIN_BINARY, _WS_MASKED | n))
            out += mask
            out += (int.from_bytes(payload, "big") ^ (stream >> (8 * (_STREAM_BYTES - n)))).to_bytes(n, "big")
        return bytes(out)

    def send(self, frames: Sequence[Frame]) -> None:
        message = self.encode(frames)
        ws = self._ws
        with ws._send_lock:  # the same lock python-can-remote holds for each of its own writes
            if not ws.closed:  # as python-can-remote: a closed connection drops the frames
                ws.socket.sendall(message)
        self._network.check()


def frame_burst(network: Any) -> FrameBurst:
    """The burst sender for the bus of a connected canopen `Network`."""
    bus = network.bus
    if bus is None:
        raise DeviceError("not connected to a CAN bus")
    if RemoteBurst.usable(bus):
        return RemoteBurst(network, bus)
    return BusBurst(network)
