"""canopen's own CiA 402 master (BaseNode402) drives each simulated drive, with its default PDOs.

An independent check of the simulated node: BaseNode402 was not written against it. It reads the
power-on PDO configuration by SDO, steps the state machine through its asynchronous RPDO1
(controlword) and TPDO1 (statusword), sets a velocity, reads a TPDO on SYNC, then loses the
heartbeat and sees the EMCY and the fault, and resets the fault. The asynchronous RPDOs act on
receipt, as the drive's power-on mapping gives them to any master. The drive runs in real time in a
thread (BaseNode402 waits on the wall clock); the frames reach it each way SimulatedEpos offers
(canopen's notifier, the drive thread, the sender's thread on a genu_direct bus as in `genu sim`);
its timeouts are widened for a busy machine.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import can
import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from controller.device import epos_objects as obj
from controller.device.direct_bus import INTERFACE as DIRECT_INTERFACE
from controller.device.drive_profile import DriveProfile
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import SimulatedEpos
from controller.device.sim_realtime import FrameDelivery

MASTER_NODE_ID = 127


#: Each way the frames reach the drive, with the interface of the channel it needs.
_DELIVERIES = {
    FrameDelivery.NOTIFIER: "virtual",
    FrameDelivery.DRIVE_THREAD: "virtual",
    FrameDelivery.SENDER_THREAD: DIRECT_INTERFACE,
}


@pytest.fixture(params=list(_DELIVERIES), ids=[d.value for d in _DELIVERIES])
def delivery(request: pytest.FixtureRequest) -> FrameDelivery:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture
def realtime_sim(
    channel: str, motor: Any, profile: DriveProfile, delivery: FrameDelivery
) -> Iterator[SimulatedEpos]:
    drive = SimulatedEpos(can.Bus(interface=_DELIVERIES[delivery], channel=channel), motor, profile=profile)
    drive.start(delivery)
    stop = threading.Event()
    thread = threading.Thread(target=drive.run_realtime, args=(stop,), daemon=True)
    thread.start()
    yield drive
    stop.set()
    thread.join(timeout=2.0)
    drive.close()


@pytest.fixture
def node402(
    channel: str, delivery: FrameDelivery, realtime_sim: SimulatedEpos, profile: DriveProfile
) -> Iterator[Any]:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.1
    node: Any = BaseNode402(realtime_sim.node_id, str(profile.eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 1.0
    for name in ("TIMEOUT_SWITCH_STATE_SINGLE", "TIMEOUT_SWITCH_STATE_FINAL", "TIMEOUT_SWITCH_OP_MODE"):
        setattr(node, name, 3.0)
    node.TIMEOUT_CHECK_TPDO = 1.0
    network.add_node(node)
    network.connect(interface=_DELIVERIES[delivery], channel=channel)
    yield node
    network.sync.stop()
    network.disconnect()


def _wait_for(condition: Any, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return bool(condition())


def test_base_node_402_enables_runs_loses_heartbeat_and_resets(
    node402: Any, realtime_sim: SimulatedEpos, profile: DriveProfile
) -> None:
    node = node402
    node.nmt.state = "PRE-OPERATIONAL"
    # The power-on mapping, read as the drive reports it.
    node.tpdo.read()
    node.rpdo.read()
    assert [(v.index, v.subindex) for v in node.tpdo[1].map] == [(0x6041, 0)]
    assert [(v.index, v.subindex) for v in node.rpdo[1].map] == [(0x6040, 0)]
    assert [(v.index, v.subindex) for v in node.rpdo[2].map] == [(0x6040, 0), (0x6060, 0)]
    assert node.tpdo[1].trans_type == node.rpdo[1].trans_type == 255
    # BaseNode402 takes a TPDO received twice for a periodic one and then waits for the next: an
    # event-driven statusword that does not change would time it out (the fault reset does that).
    # So TPDO1 keeps its mapping but answers SYNC, and TPDO2 is re-mapped to the measured velocity.
    node.tpdo[1].trans_type = 1
    node.tpdo[1].save()
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x606C)
    node.tpdo[2].trans_type = 1
    node.tpdo[2].enabled = True
    node.tpdo[2].save()
    node.setup_402_state_machine(read_pdos=True)

    # The master's heartbeat, watched by the drive (0x1016: 60 ms window).
    heartbeat = node.network.send_periodic(0x700 + MASTER_NODE_ID, [0x05], 0.01)
    node.sdo[0x1016][1].raw = (MASTER_NODE_ID << 16) | 60
    node.nmt.state = "OPERATIONAL"
    node.network.sync.start(0.01)
    node.op_mode = "PROFILED VELOCITY"  # RPDO2 (asynchronous) carries the mode
    assert node.sdo[0x6061].raw == int(obj.OperationMode.PROFILE_VELOCITY)
    node.sdo[0x60FF].raw = 1000
    node.state = "OPERATION ENABLED"
    assert realtime_sim.status().drive_state == "operation_enabled"

    # The EPOS with 0x2008 bit 3 clear reports 1 qc/ms steps; the CiA 402 drive 1 rpm.
    step = obj.velocity_step_rpm(4096) if profile.velocity_quantised_per_ms else 1.0
    assert _wait_for(lambda: abs(node.tpdo_values.get(0x606C, 0) - 1000) <= step)
    assert node.tpdo[2].wait_for_reception(1.0) is not None  # answers SYNC
    assert node.tpdo[2].is_periodic

    emcy: list[int] = []
    node.emcy.add_callback(lambda error: emcy.append(int(error.code)))
    heartbeat.stop()
    assert node.emcy.wait(int(EposErrorCode.CAN_LIFE_GUARD), timeout=2.0) is not None
    assert _wait_for(lambda: node.state == "FAULT")
    assert realtime_sim.status().velocity_demand_rpm == 0.0
    assert int(EposErrorCode.CAN_LIFE_GUARD) in emcy

    heartbeat = node.network.send_periodic(0x700 + MASTER_NODE_ID, [0x05], 0.01)
    node.reset_from_fault()  # rising edge of bit 7, then back to operation enabled
    assert node.state == "OPERATION ENABLED"
    assert 0 in emcy  # EMCY "error reset"
    heartbeat.stop()
