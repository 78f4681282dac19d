"""NMT, SYNC-driven PDOs and heartbeat of the simulated EPOS, seen by a plain canopen master."""

from __future__ import annotations

import threading

import canopen
import pytest
from canopen.sdo.exceptions import SdoCommunicationError

from controller.device.sim_node import NmtState, SimulatedEpos


def _map_pdos(remote: canopen.RemoteNode) -> None:
    remote.tpdo.read()
    remote.rpdo.read()
    tpdo = remote.tpdo[1]
    tpdo.clear()
    tpdo.add_variable(0x6041)
    tpdo.add_variable(0x6064)
    tpdo.trans_type = 1
    tpdo.enabled = True
    tpdo.save()
    rpdo = remote.rpdo[1]
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.add_variable(0x206B)
    rpdo.trans_type = 1
    rpdo.enabled = True
    rpdo.save()


def test_reset_sends_boot_up_and_enters_pre_operational(
    remote: canopen.RemoteNode, sim: SimulatedEpos
) -> None:
    booted = threading.Event()
    remote.nmt.add_heartbeat_callback(lambda state: booted.set() if state == 0 else None)
    remote.sdo[0x6085].raw = 1234
    remote.nmt.send_command(0x81)  # reset node: application parameters back to defaults
    assert booted.wait(1.0)
    assert sim.nmt_state is NmtState.PRE_OPERATIONAL
    assert remote.sdo[0x6085].raw == 10_000


def test_tpdo_only_on_sync_and_only_when_operational(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    _map_pdos(remote)
    network = remote.network
    tpdo = remote.tpdo[1]
    network.sync.transmit()
    assert tpdo.wait_for_reception(0.2) is None  # pre-operational: no PDOs
    remote.nmt.send_command(0x01)
    network.sync.transmit()
    assert tpdo.wait_for_reception(1.0) is not None
    assert tpdo[0x6041].raw & 0x4F == 0x40
    assert tpdo.wait_for_reception(0.2) is None  # nothing without another SYNC
    remote.nmt.send_command(0x02)  # stopped
    network.sync.transmit()
    assert tpdo.wait_for_reception(0.2) is None


def test_rpdo_takes_effect_at_the_next_sync(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    _map_pdos(remote)
    remote.nmt.send_command(0x01)
    rpdo = remote.rpdo[1]
    rpdo[0x6040].raw = 0x0006  # shutdown
    rpdo[0x206B].raw = 777
    rpdo.transmit()
    # Round trip an SDO so the RPDO has surely been received by the drive before checking.
    assert remote.sdo[0x1000].raw
    assert sim.value((0x206B, 0)) == 0
    assert sim.drive_state.value == "switch_on_disabled"
    remote.network.sync.transmit()
    assert remote.tpdo[1].wait_for_reception(1.0) is not None
    assert sim.value((0x206B, 0)) == 777
    assert sim.drive_state.value == "ready_to_switch_on"
    assert remote.tpdo[1][0x6041].raw & 0x6F == 0x21


def test_heartbeat_producer_runs_on_the_simulated_clock(
    remote: canopen.RemoteNode, sim: SimulatedEpos, clock: object
) -> None:
    beats: list[int] = []
    got = threading.Event()

    def on_beat(state: int) -> None:
        beats.append(state)
        got.set()

    remote.nmt.add_heartbeat_callback(on_beat)
    remote.sdo[0x1017].raw = 10
    for _ in range(50):  # 50 ms of simulated time: 5 heartbeats
        clock.advance(0.001)  # type: ignore[attr-defined]
        sim.advance(0.001)
    assert remote.sdo[0x1000].raw  # flush
    got.wait(0.5)
    assert len(beats) in (4, 5, 6)
    assert set(beats) == {127}


def test_short_rpdo_is_refused_with_a_pdo_length_emcy(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    _map_pdos(remote)  # RPDO1: controlword + velocity setting, 6 bytes
    remote.nmt.send_command(0x01)
    codes: list[int] = []
    got = threading.Event()

    def on_emcy(error: canopen.emcy.EmcyError) -> None:
        codes.append(error.code)
        got.set()

    remote.emcy.add_callback(on_emcy)
    remote.network.send_message(0x200 + remote.id, b"\x0f\x00")
    remote.network.sync.transmit()
    assert got.wait(1.0)
    assert codes == [0x8210]
    assert sim.value((0x6040, 0)) == 0  # the short frame changed nothing


def _emcy_codes(remote: canopen.RemoteNode) -> tuple[list[int], threading.Event]:
    codes: list[int] = []
    got = threading.Event()

    def on_emcy(error: canopen.emcy.EmcyError) -> None:
        codes.append(error.code)
        got.set()

    remote.emcy.add_callback(on_emcy)
    return codes, got


def test_long_rpdo_is_refused_with_a_pdo_length_emcy(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    _map_pdos(remote)  # RPDO1: 6 bytes mapped
    remote.nmt.send_command(0x01)
    codes, got = _emcy_codes(remote)
    remote.network.send_message(0x200 + remote.id, b"\x06\x00\x09\x03\x00\x00\x00\x00")
    remote.network.sync.transmit()
    assert got.wait(1.0)
    assert codes == [0x8210]
    assert sim.value((0x206B, 0)) == 0  # not truncated into a command


def test_asynchronous_rpdo_acts_on_receipt(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    remote.rpdo.read()  # the power-on mapping: RPDO1 = controlword, transmission type 255
    remote.nmt.send_command(0x01)
    rpdo = remote.rpdo[1]
    assert rpdo.trans_type == 255
    rpdo[0x6040].raw = 0x0006  # shutdown
    rpdo.transmit()
    assert remote.sdo[0x1000].raw  # round trip: the RPDO was handled before this answer
    assert sim.drive_state.value == "ready_to_switch_on"  # no SYNC was sent


def test_rpdo_is_ignored_outside_operational(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    remote.rpdo.read()
    rpdo = remote.rpdo[1]
    rpdo[0x6040].raw = 0x0006
    rpdo.transmit()  # still pre-operational
    assert remote.sdo[0x1000].raw
    assert sim.drive_state.value == "switch_on_disabled"


def test_nmt_start_while_operational_changes_nothing(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    _map_pdos(remote)
    remote.nmt.send_command(0x01)
    rpdo = remote.rpdo[1]
    rpdo[0x6040].raw = 0x0006
    rpdo[0x206B].raw = 555
    rpdo.transmit()
    remote.network.sync.transmit()
    assert remote.tpdo[1].wait_for_reception(1.0) is not None
    rpdo[0x6040].raw = 0x0007  # switch on, pending until the next SYNC
    rpdo.transmit()
    for _ in range(5):
        remote.nmt.send_command(0x01)
    remote.network.sync.transmit()
    assert remote.tpdo[1].wait_for_reception(1.0) is not None
    assert sim.nmt_state is NmtState.OPERATIONAL
    assert sim.drive_state.value == "switched_on"  # the pending RPDO was applied, nothing reset
    assert sim.value((0x206B, 0)) == 555


def test_no_sdo_answer_in_stopped(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    remote.nmt.send_command(0x02)
    remote.sdo.RESPONSE_TIMEOUT = 0.2
    with pytest.raises(SdoCommunicationError):
        remote.sdo[0x1000].raw  # noqa: B018 - the read is the test
    remote.nmt.send_command(0x80)  # pre-operational: SDO again
    assert remote.sdo[0x1000].raw == 0x00020192
