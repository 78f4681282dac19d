"""The simulated drive in real time: the frames reach it at once and its thread wakes for its timers.

The drive thread receives the node's frames itself (FrameDelivery.DRIVE_THREAD, on python-can's
`virtual`), or the sender's thread hands them over (SENDER_THREAD on a genu_direct bus, as in the
simulator process); between SYNCs the drive thread wakes only when a timer falls due or
IDLE_ADVANCE_S has passed. What the drive
does by the clock must not depend on a SYNC to wake it: its heartbeat goes out, a missed master
heartbeat trips the consumer, and the instant the power stage switched off is the simulated one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import can
import canopen
import pytest

from controller.device.cia402 import DriveState
from controller.device.direct_bus import INTERFACE as DIRECT_INTERFACE
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import SimFault, SimulatedEpos
from controller.device.sim_realtime import IDLE_ADVANCE_S, FrameDelivery
from controller.settings import CanSettings


def _wait_for(condition: Any, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return bool(condition())


#: Each way the frames reach a drive whose own thread runs `run_realtime`, with the interface of
#: the channel it needs.
_RECEIVING = {
    FrameDelivery.DRIVE_THREAD: "virtual",
    FrameDelivery.SENDER_THREAD: DIRECT_INTERFACE,
}


@pytest.fixture(params=list(_RECEIVING), ids=[d.value for d in _RECEIVING])
def delivery(request: pytest.FixtureRequest) -> FrameDelivery:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture
def interface(delivery: FrameDelivery) -> str:
    return _RECEIVING[delivery]


@pytest.fixture
def receiving_sim(
    channel: str, motor: Any, delivery: FrameDelivery, interface: str
) -> Iterator[SimulatedEpos]:
    drive = SimulatedEpos(can.Bus(interface=interface, channel=channel), motor)
    drive.start(delivery)
    stop = threading.Event()
    thread = threading.Thread(target=drive.run_realtime, args=(stop,), daemon=True)
    thread.start()
    yield drive
    stop.set()
    thread.join(timeout=2.0)
    assert not thread.is_alive()
    drive.close()


@pytest.fixture
def wall_master(channel: str, interface: str, receiving_sim: SimulatedEpos) -> Iterator[EposMaster]:
    epos = EposMaster(CanSettings(interface=interface, channel=channel), sdo_timeout_s=1.0)
    epos.open()
    yield epos
    epos.close()


def test_the_drive_thread_receives_boots_and_answers_every_sync(
    receiving_sim: SimulatedEpos, wall_master: EposMaster
) -> None:
    assert receiving_sim.network.notifier is None  # no notifier thread: run_realtime receives
    wall_master.boot()
    assert wall_master.drive_to(DriveState.OPERATION_ENABLED, timeout_s=3.0) is DriveState.OPERATION_ENABLED
    fresh = 0
    for _ in range(40):
        wall_master.step(DriveState.OPERATION_ENABLED)
        wall_master.write_command(DriveCommand(wall_master.controlword, 600))
        wall_master.sync()
        fresh += wall_master.wait_feedback(0.2).fresh
        time.sleep(0.005)
    assert fresh >= 38
    assert receiving_sim.status().velocity_demand_rpm == 600


def test_without_frames_the_drive_still_beats_and_trips_its_consumer(
    channel: str, interface: str, receiving_sim: SimulatedEpos, wall_master: EposMaster
) -> None:
    wall_master.boot()
    wall_master.drive_to(DriveState.OPERATION_ENABLED, timeout_s=3.0)
    # No SYNC and no master heartbeat from now on: only the drive's timers wake its thread.
    wall_master.stop_heartbeat()
    seen_beats: list[float] = []
    listener = canopen.Network()
    listener.connect(interface=interface, channel=channel)
    listener.subscribe(0x700 + receiving_sim.node_id, lambda *_: seen_beats.append(time.monotonic()))
    try:
        assert _wait_for(lambda: EposErrorCode.CAN_LIFE_GUARD in wall_master.emcy_codes, 2.0)
        assert receiving_sim.status().drive_state == DriveState.FAULT.value
        started = time.monotonic()
        _wait_for(lambda: False, 0.3)
        beats = [t for t in seen_beats if t >= started]
    finally:
        listener.disconnect()
    assert len(beats) >= 5  # every 20 ms (0x1017 as boot wrote it), 15 in 0.3 s on a quiet machine


def test_a_ramp_ending_inside_a_long_advance_stamps_its_own_instant(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any
) -> None:
    remote.sdo[0x206B].raw = 1500
    remote.sdo[0x6085].raw = 10_000  # quick stop deceleration, rpm/s: 0.15 s from 1500 rpm
    for word in (0x06, 0x07, 0x0F):
        remote.sdo[0x6040].raw = word
    for _ in range(50):
        clock.advance(0.001)
        sim.advance(0.001)
    remote.sdo[0x6040].raw = 0x02  # quick stop; the ramp ends with the power stage off
    clock.advance(0.5)
    sim.advance(0.5)  # in one call, as a drive thread woken late advances
    status = sim.status()
    assert not status.power_stage_on
    assert status.power_stage_off_for_s == pytest.approx(0.5 - 0.15, abs=0.002)


def test_the_next_advance_is_the_first_timer_due_or_the_idle_period(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any
) -> None:
    # White-box: the instant run_realtime computes before it waits (its wake-ups cost CPU, so it
    # must not wake for nothing, and must not sleep past a timer).
    sim._realtime_last_s = clock()
    assert sim._next_advance_s(IDLE_ADVANCE_S) == pytest.approx(clock() + IDLE_ADVANCE_S)
    remote.sdo[0x1017].raw = 4  # heartbeat producer every 4 ms: the next one is due first
    assert sim._next_advance_s(IDLE_ADVANCE_S) == pytest.approx(clock() + 0.004)
    remote.sdo[0x1017].raw = 0
    remote.sdo[0x1016][1].raw = (127 << 16) | 3  # consumer of node 127, 3 ms
    master = canopen.LocalNode(127, canopen.ObjectDictionary())  # node 127's heartbeat, by canopen
    remote.network.add_node(master)
    master.nmt.state = "OPERATIONAL"
    master.nmt.start_heartbeat(1000)  # the first beat now; the test is over before the second
    try:
        assert _wait_for(lambda: sim._next_advance_s(IDLE_ADVANCE_S) < clock() + IDLE_ADVANCE_S, 1.0)
    finally:
        master.nmt.stop_heartbeat()
    assert sim._next_advance_s(IDLE_ADVANCE_S) == pytest.approx(clock() + 0.003, abs=2e-4)
    sim.inject(SimFault.DELAY_FRAMES, 0.001)
    sim._node.tpdo[1].transmit()  # the drive's TPDO 1, held back for 1 ms
    assert sim._next_advance_s(IDLE_ADVANCE_S) == pytest.approx(clock() + 0.001)


def test_an_action_between_advances_acts_on_the_present(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: Any
) -> None:
    # White-box: run_realtime's drive thread may have slept up to IDLE_ADVANCE_S since it last
    # advanced; a fault injected then freezes the encoder where the motor is now, not where it was.
    remote.sdo[0x206B].raw = 1500
    for word in (0x06, 0x07, 0x0F):
        remote.sdo[0x6040].raw = word
    for _ in range(50):
        clock.advance(0.001)
        sim.advance(0.001)
    sim._realtime_last_s = clock()
    clock.advance(0.009)
    sim.inject(SimFault.MOTOR_ENCODER_FROZEN)
    sim.status()  # advances to the present: nothing may be left to step
    assert sim._frozen_motor == sim._physics.motor_position_counts
    sim._realtime_last_s = None
