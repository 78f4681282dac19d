"""The simulated drive's reaction to a lost master follows 0x6007 where the drive has it (CiA 402).

The generic CiA 402 drive has the abort connection option code; the master writes 1 (fault
reaction) at boot. Whatever value is configured, a lapsed heartbeat consumer must do what that value
says, as for an NMT change: the drive Genu boots reacts as configured, not by a fixed rule.
"""

from __future__ import annotations

import struct
from typing import Any

import canopen
import pytest

from controller.device import epos_objects as obj
from controller.device.cia402 import DriveState
from controller.device.drive_profile import CIA402, DriveProfile
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import EposErrorCode
from controller.device.sim_node import SimulatedEpos
from tests.controller.device.test_epos_master import tick

RPM = 3000


@pytest.fixture
def profile() -> DriveProfile:
    return CIA402


@pytest.mark.parametrize(
    ("option", "ends_in", "faulted"),
    [
        (1, DriveState.FAULT, True),  # the master's value: fault reaction (ramp, then fault)
        (2, DriveState.SWITCH_ON_DISABLED, False),  # disable voltage
        (3, DriveState.SWITCH_ON_DISABLED, False),  # quick stop (0x605A = 2: ramp, then disabled)
    ],
)
def test_a_lapsed_heartbeat_consumer_does_what_0x6007_says(
    any_master: EposMaster,
    any_sim: SimulatedEpos,
    clock: Any,
    option: int,
    ends_in: DriveState,
    faulted: bool,
) -> None:
    master, sim = any_master, any_sim
    master.boot()
    index, subindex = obj.ABORT_CONNECTION_OPTION_CODE
    assert sim.value(obj.ABORT_CONNECTION_OPTION_CODE) == 1  # written at boot
    master.drive_to(DriveState.OPERATION_ENABLED)
    for _ in range(40):
        tick(master, sim, clock, DriveState.OPERATION_ENABLED, RPM)
    network_sdo: canopen.sdo.SdoClient = master.node.sdo  # the master's own SDO client
    network_sdo.download(index, subindex, struct.pack("<h", option))
    master.stop_heartbeat()  # and nothing else from the master: as a killed controller
    states = []
    for _ in range(300):  # 300 ms: the 50 ms consumer, the quick-stop ramp from 3000 rpm, and after
        clock.advance(0.001)
        sim.advance(0.001)
        states.append(sim.drive_state)
    assert sim.drive_state is ends_in, sorted(set(states), key=states.index)
    assert not sim.status().power_stage_on
    history = sim.value((0x1003, 1))
    assert (sim.value(obj.ERROR_REGISTER) != 0 and history == EposErrorCode.CAN_LIFE_GUARD) is faulted
