"""SDO access to the simulated EPOS with a plain canopen master: values, limits and abort codes."""

from __future__ import annotations

import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from controller.device import epos_objects as obj
from controller.device.sim_node import SimulatedEpos


def _abort(call: object) -> int:
    with pytest.raises(SdoAbortedError) as info:
        assert callable(call)
        call()
    return int(info.value.code)


def test_identity_and_defaults(remote: canopen.RemoteNode) -> None:
    assert remote.sdo[0x1000].raw == 0x00020192  # CiA 402 drive
    assert remote.sdo[0x1018][1].raw == 0x000000FB  # maxon motor
    assert remote.sdo[0x1014].raw == 0x80 + remote.id
    assert remote.sdo[0x6060].raw == -2
    assert remote.sdo[0x6041].raw & 0x4F == 0x40  # switch on disabled after boot


def test_write_then_read(remote: canopen.RemoteNode, sim: SimulatedEpos) -> None:
    remote.sdo[0x6085].raw = 50_000
    assert remote.sdo[0x6085].raw == 50_000
    remote.sdo[0x206B].raw = -1234
    assert remote.sdo[0x206B].raw == -1234
    assert sim.value((0x206B, 0)) == -1234


def test_abort_codes(remote: canopen.RemoteNode) -> None:
    def write(index: int, sub: int | None, value: int) -> None:
        entry = remote.sdo[index]
        (entry if sub is None else entry[sub]).raw = value

    assert _abort(lambda: remote.sdo.upload(0x5123, 0)) == 0x06020000  # no such object
    assert _abort(lambda: remote.sdo.upload(0x6410, 9)) == 0x06090011  # no such sub-index
    assert _abort(lambda: write(0x6041, None, 0)) == 0x06010002  # read-only
    assert _abort(lambda: write(0x6064, None, 5)) == 0x06010002
    assert _abort(lambda: write(0x607F, None, 25_001)) == 0x06090031  # above HighLimit
    assert _abort(lambda: write(0x607F, None, 0)) == 0x06090032  # below LowLimit
    assert _abort(lambda: write(0x6410, 1, 5001)) == 0x06090031  # EPOS 24/5: 5 A continuous
    assert _abort(lambda: write(0x206B, None, -25_001)) == 0x06090032
    assert _abort(lambda: write(0x6060, None, 2)) == 0x06090030  # CiA 402 vl mode: not an EPOS mode
    assert _abort(lambda: write(0x6060, None, -7)) == 0x06090032  # below the lowest EPOS mode
    # Checked at write against other objects, as the EPOS does.
    write(0x607F, None, 3000)
    assert _abort(lambda: write(0x206B, None, 3001)) == 0x06090031  # above max profile velocity
    assert _abort(lambda: write(0x60FF, None, -3001)) == 0x06090031
    write(0x6410, 1, 2000)
    assert _abort(lambda: write(0x6410, 2, 4001)) == 0x06090031  # output > 2 x continuous
    write(0x6410, 2, 4000)
    write(0x607F, None, 25_000)
    assert _abort(lambda: write(0x1003, 0, 3)) == 0x06090030  # only 0 clears the history
    # A valid PDO's mapping may not change (CiA 301): TPDO1 is valid by default.
    assert _abort(lambda: write(0x1A00, 0, 0)) == 0x06040043
    # A refused write leaves the old value.
    assert remote.sdo[0x607F].raw == 25_000


def test_pdo_mapping_checks(remote: canopen.RemoteNode) -> None:
    remote.sdo[0x1800][1].raw = 0x80000181  # disable TPDO1 first
    remote.sdo[0x1A00][0].raw = 0
    with pytest.raises(SdoAbortedError) as info:
        remote.sdo[0x1A00][1].raw = 0x60640010  # 0x6064 is 32 bits, not 16
    assert info.value.code == 0x06040041
    with pytest.raises(SdoAbortedError) as info:
        remote.sdo[0x1A00][1].raw = 0x60650020  # max following error is not mappable
    assert info.value.code == 0x06040041
    with pytest.raises(SdoAbortedError) as info:
        remote.sdo[0x1A00][1].raw = 0x20200020  # the motor encoder's counter: not mappable
    assert info.value.code == 0x06040041
    for sub, entry in enumerate((0x60640020, 0x606C0020, 0x23000120), start=1):
        remote.sdo[0x1A00][sub].raw = entry
    with pytest.raises(SdoAbortedError) as info:
        remote.sdo[0x1A00][0].raw = 3  # 96 bits > 64
    assert info.value.code == 0x06040042
    remote.sdo[0x1A00][0].raw = 2
    assert remote.sdo[0x1A00][0].raw == 2


def test_every_epos_mode_value_is_accepted(remote: canopen.RemoteNode) -> None:
    for mode in obj.OperationMode:  # as the EPOS accepts them, simulated or not
        remote.sdo[0x6060].raw = int(mode)
        assert remote.sdo[0x6061].raw == int(mode)

    def write_mode(value: int) -> None:
        remote.sdo[0x6060].raw = value

    for value in (0, 2, 4, 5):  # CiA 402 values the EPOS 24/5 does not have (8, 9, 10 lie beyond 7)
        assert _abort(lambda v=value: write_mode(v)) == 0x06090030
