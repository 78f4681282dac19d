"""genu_direct, the simulator process's CAN channel: broadcast as on a CAN bus, and a bus with a
receiver takes its frames in the sender's thread (no queue, no thread woken)."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator
from typing import Any

import can
import canopen
import pytest

from controller.device.direct_bus import INTERFACE, DirectBus
from controller.device.sim_node import SimulatedEpos
from controller.device.sim_realtime import IDLE_ADVANCE_S, FrameDelivery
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


def test_an_observer_reads_a_request_before_the_receivers_answer(
    buses: list[can.BusABC], direct_channel: str
) -> None:
    # The drive's bus opens first in genu sim; its answers go out inside the sender's send, and a
    # bus log on the channel must still see SYNC, then the TPDO it caused (bus_log_replay.py).
    drive = _open(buses, direct_channel)
    assert isinstance(drive, DirectBus)
    drive.set_receiver(
        lambda msg: (
            drive.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
            if msg.arbitration_id == 0x80
            else None
        )
    )
    master, log = _open(buses, direct_channel), _open(buses, direct_channel)
    master.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
    seen = [log.recv(1.0), log.recv(1.0)]
    assert [m.arbitration_id for m in seen if m is not None] == [0x80, 0x181]
    answer = master.recv(1.0)
    assert answer is not None and answer.arbitration_id == 0x181


def test_a_channel_takes_one_receiver_and_a_receiver_keeps_its_filters(
    buses: list[can.BusABC], direct_channel: str
) -> None:
    first, second = _open(buses, direct_channel), _open(buses, direct_channel)
    assert isinstance(first, DirectBus) and isinstance(second, DirectBus)
    seen: list[int] = []
    first.set_receiver(lambda msg: seen.append(msg.arbitration_id))
    with pytest.raises(ConfigurationError, match="already has a receiver"):
        second.set_receiver(lambda msg: None)
    first.set_filters([{"can_id": 0x80, "can_mask": 0x7FF}])
    for can_id in (0x80, 0x181):
        second.send(can.Message(arbitration_id=can_id, data=b"", is_extended_id=False))
    assert seen == [0x80]


def test_a_closed_bus_refuses_and_no_longer_receives(buses: list[can.BusABC], direct_channel: str) -> None:
    closed, other = _open(buses, direct_channel), _open(buses, direct_channel)
    assert isinstance(closed, DirectBus)
    seen: list[can.Message] = []
    closed.set_receiver(seen.append)
    closed.shutdown()
    with pytest.raises(can.CanOperationError):
        closed.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        closed.recv(0.0)
    other.send(can.Message(arbitration_id=2, data=b"", is_extended_id=False))
    assert seen == []


def test_the_drive_takes_frames_from_the_sender_only_on_a_direct_bus(channel: str, motor: Any) -> None:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor)
    with pytest.raises(ConfigurationError, match="genu_direct"):
        drive.start(FrameDelivery.SENDER_THREAD)
    drive.close()


@pytest.fixture
def direct_drive(direct_channel: str, motor: Any) -> Iterator[SimulatedEpos]:
    drive = SimulatedEpos(can.Bus(interface=INTERFACE, channel=direct_channel), motor)
    drive.start(FrameDelivery.SENDER_THREAD)
    yield drive
    drive.close()


@pytest.fixture
def remote(direct_channel: str, direct_drive: SimulatedEpos) -> Iterator[canopen.RemoteNode]:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.1
    node = network.add_node(direct_drive.node_id, str(direct_drive.profile.eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 0.3
    network.connect(interface=INTERFACE, channel=direct_channel)
    yield node
    network.disconnect()


def test_a_frame_that_brings_a_timer_forward_wakes_the_drive_thread(
    direct_drive: SimulatedEpos, remote: canopen.RemoteNode
) -> None:
    # White-box: the drive thread sleeps until `_drive_wake_s` (up to IDLE_ADVANCE_S); a frame that
    # sets an earlier timer must wake it, any other must not (each wake-up costs CPU).
    now = time.monotonic()
    direct_drive._realtime_last_s = now
    direct_drive._drive_wake_s = now + IDLE_ADVANCE_S
    try:
        assert remote.sdo[0x1017].raw == 0  # a read: no timer
        assert not direct_drive._wake.is_set()
        remote.sdo[0x1017].raw = 2  # heartbeat every 2 ms: due before the idle advance
        assert direct_drive._wake.is_set()
    finally:
        direct_drive._realtime_last_s = None


def test_a_frame_whose_handling_fails_stops_the_drive_thread_with_the_cause(
    direct_drive: SimulatedEpos, remote: canopen.RemoteNode, monkeypatch: pytest.MonkeyPatch
) -> None:
    failed: list[BaseException] = []
    stop = threading.Event()

    def run() -> None:
        try:
            direct_drive.run_realtime(stop)
        except DeviceError as exc:
            failed.append(exc)

    def broken_step(dt_s: float) -> None:
        raise ValueError("the physics failed")

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 2.0
    while direct_drive._realtime_last_s is None and time.monotonic() < deadline:
        time.sleep(0.001)
    # canopen's listener swallows its callbacks' exceptions; the drive's own advance does not.
    monkeypatch.setattr(direct_drive, "_step_drive", broken_step)
    time.sleep(0.002)
    remote.nmt.send_command(0x01)  # any frame: the drive advances to its arrival first
    thread.join(timeout=2.0)
    stop.set()
    assert not thread.is_alive()
    assert len(failed) == 1 and isinstance(failed[0].__cause__, ValueError)


def test_once_its_thread_has_ended_the_drive_hears_nothing(
    direct_drive: SimulatedEpos, remote: canopen.RemoteNode
) -> None:
    stop = threading.Event()
    thread = threading.Thread(target=direct_drive.run_realtime, args=(stop,), daemon=True)
    thread.start()
    assert remote.sdo[0x1000].raw  # answered while it runs
    stop.set()
    thread.join(timeout=2.0)
    assert not thread.is_alive()
    with pytest.raises(canopen.SdoCommunicationError):
        remote.sdo.upload(0x1000, 0)  # no frozen drive answering for the dead one
