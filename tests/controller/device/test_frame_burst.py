"""Frame bursts: the same frames, in the same order, over python-can-remote and over any python-can bus."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Iterator

import can
import canopen
import pytest
from can_remote.protocol import BINARY_MESSAGE_TYPE, BINARY_MSG_STRUCT
from can_remote.server import RemoteServer

from controller.device.frame_burst import BusBurst, Frame, RemoteBurst, frame_burst
from controller.errors import DeviceError

FRAMES: tuple[Frame, ...] = (
    (0x201, bytes([0x0F, 0x00, 0x10, 0x27, 0x00, 0x00])),  # RPDO1: enable operation, 10000 rpm
    (0x77F, bytes([0x05])),  # the controller heartbeat
    (0x080, b""),  # SYNC
)
#: A canopen Network on python-can-remote, and a listener on the server's virtual channel.
Remote = tuple[canopen.Network, can.BusABC]


def _received(bus: can.BusABC, count: int) -> list[Frame]:
    frames: list[Frame] = []
    while len(frames) < count:
        msg = bus.recv(2.0)
        assert msg is not None, f"only {len(frames)} of {count} frames arrived"
        assert not msg.is_extended_id
        frames.append((msg.arbitration_id, bytes(msg.data)))
    return frames


@pytest.fixture
def remote_network() -> Iterator[Remote]:
    """A canopen Network on python-can-remote, and a listener on the server's virtual channel."""
    channel = f"genu-burst-{uuid.uuid4().hex}"
    server = RemoteServer("127.0.0.1", 0, interface="virtual", channel=channel)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    listener = can.Bus(interface="virtual", channel=channel)
    network = canopen.Network()
    try:
        network.connect(interface="remote", channel=f"ws://127.0.0.1:{server.server_port}/")
        yield network, listener
    finally:
        network.disconnect()
        listener.shutdown()
        server.shutdown()
        server.server_close()
        thread.join(5)


def test_remote_burst_delivers_every_frame_in_order(remote_network: Remote) -> None:
    network, listener = remote_network
    burst = frame_burst(network)
    assert isinstance(burst, RemoteBurst)
    for _ in range(3):
        burst.send(FRAMES)
    assert _received(listener, 9) == list(FRAMES) * 3


def test_remote_burst_writes_what_python_can_remote_writes(remote_network: Remote) -> None:
    network, _ = remote_network
    burst = frame_burst(network)
    assert isinstance(burst, RemoteBurst)
    encoded = burst.encode(FRAMES)
    offset = 0
    for cob_id, data in FRAMES:
        assert encoded[offset] == 0x82  # final fragment, binary
        length = encoded[offset + 1] & 0x7F
        assert encoded[offset + 1] & 0x80  # masked, as a client must
        mask = encoded[offset + 2 : offset + 6]
        payload = bytes(b ^ mask[i % 4] for i, b in enumerate(encoded[offset + 6 : offset + 6 + length]))
        # python-can-remote 0.3.0, RemoteProtocolBase.send_msg, for can.Message(arbitration_id, data)
        msg = can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
        expected = bytes([BINARY_MESSAGE_TYPE]) + BINARY_MSG_STRUCT.pack(msg.timestamp, cob_id, msg.dlc, 0)
        assert payload == expected + data
        offset += 6 + length
    assert offset == len(encoded)


def test_bus_burst_on_any_python_can_bus() -> None:
    channel = f"genu-burst-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        burst = frame_burst(network)
        assert isinstance(burst, BusBurst)
        burst.send(FRAMES)
        assert _received(listener, 3) == list(FRAMES)
    finally:
        network.disconnect()
        listener.shutdown()


def test_frames_that_are_not_canopen_frames_are_refused() -> None:
    network = canopen.Network()
    with pytest.raises(DeviceError, match="not connected"):
        frame_burst(network)
    burst = BusBurst(network)
    with pytest.raises(DeviceError, match="0x800"):
        burst.send(((0x800, b""),))
    with pytest.raises(DeviceError, match="9 data bytes"):
        burst.send(((0x201, bytes(9)),))
