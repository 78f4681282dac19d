"""genu_direct, the simulator process's CAN channel: broadcast as on a CAN bus, and a bus with a
receiver takes its frames in the sender's thread (no queue, no thread woken)."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from typing import Any

import can
import pytest

from controller.device.direct_bus import INTERFACE, DirectBus
from controller.device.sim_node import SimulatedEpos
from controller.device.sim_realtime import FrameDelivery
from controller.errors import ConfigurationError, DeviceError

_names = itertools.count()


@pytest.fixture
def direct_channel() -> str:
    return f"direct-{next(_names)}"


@pytest.fixture
def buses(direct_channel: str) -> Iterator[list[can.BusABC]]:
    opened: list[can.BusABC] = []
    yield opened
    for bus in opened:
        bus.shutdown()


def _open(buses: list[can.BusABC], channel: str) -> can.BusABC:
    # By name, as python-can-remote's server opens one per client: the entry point must resolve.
    bus = can.Bus(interface=INTERFACE, channel=channel)
    buses.append(bus)
    return bus


def test_a_frame_reaches_every_other_bus_of_its_channel_and_not_its_sender(
    buses: list[can.BusABC], direct_channel: str
) -> None:
    sender, first, second = (_open(buses, direct_channel) for _ in range(3))
    elsewhere = _open(buses, direct_channel + "-other")
    sender.send(can.Message(arbitration_id=0x181, data=[1, 2, 3], is_extended_id=False))
    for bus in (first, second):
        got = bus.recv(1.0)
        assert got is not None
        assert (got.arbitration_id, bytes(got.data), got.is_rx) == (0x181, b"\x01\x02\x03", True)
        assert got.channel == direct_channel and got.timestamp > 0.0
    assert sender.recv(0.05) is None
    assert elsewhere.recv(0.05) is None


def test_a_receiver_gets_each_frame_in_the_senders_thread(
    buses: list[can.BusABC], direct_channel: str
) -> None:
    seen: list[tuple[int, str]] = []
    receiving = _open(buses, direct_channel)
    assert isinstance(receiving, DirectBus)
    receiving.set_receiver(lambda msg: seen.append((msg.arbitration_id, threading.current_thread().name)))
    sender = _open(buses, direct_channel)

    def send() -> None:
        sender.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))

    thread = threading.Thread(target=send, name="the-sender")
    thread.start()
    thread.join()
    assert seen == [(0x80, "the-sender")]  # handed over before send returned, in its thread
    assert receiving.recv(0.05) is None  # and not queued as well


def test_a_closed_bus_refuses_and_no_longer_receives(buses: list[can.BusABC], direct_channel: str) -> None:
    closed, other = _open(buses, direct_channel), _open(buses, direct_channel)
    closed.shutdown()
    with pytest.raises(can.CanOperationError):
        closed.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        closed.recv(0.0)
    other.send(can.Message(arbitration_id=2, data=b"", is_extended_id=False))  # nobody left: fine


def test_the_drive_takes_frames_from_the_sender_only_on_a_direct_bus(channel: str, motor: Any) -> None:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor)
    with pytest.raises(ConfigurationError, match="genu_direct"):
        drive.start(FrameDelivery.SENDER_THREAD)
    drive.close()


def test_a_frame_that_fails_the_drive_stops_its_thread_with_the_cause(
    buses: list[can.BusABC], direct_channel: str, motor: Any
) -> None:
    drive = SimulatedEpos(DirectBus(direct_channel), motor)
    drive.start(FrameDelivery.SENDER_THREAD)
    failed: list[BaseException] = []
    stop = threading.Event()

    def run() -> None:
        try:
            drive.run_realtime(stop)
        except DeviceError as exc:
            failed.append(exc)

    def broken(msg: can.Message) -> None:
        raise ValueError("a handler's bug")

    drive._listeners = [type("Broken", (), {"on_message_received": staticmethod(broken)})()]
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    sender = _open(buses, direct_channel)
    sender.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))  # the sender goes on
    thread.join(timeout=2.0)
    stop.set()
    drive.close()
    assert not thread.is_alive()
    assert len(failed) == 1 and isinstance(failed[0].__cause__, ValueError)
