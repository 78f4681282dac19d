"""The drive's identity read by SDO with a plain canopen master: the simulated EPOS says it is one."""

from __future__ import annotations

import canopen

from controller.device.identity import SIMULATED_DEVICE_NAME, DriveIdentity, read_identity
from controller.modes import DeviceKind


def test_the_simulated_epos_identifies_itself_on_the_bus(remote: canopen.RemoteNode) -> None:
    identity = read_identity(remote)
    assert identity.vendor_id == 0x000000FB  # maxon, from the vendor's object dictionary
    assert identity.product_code == 0x20010000
    assert identity.device_name == SIMULATED_DEVICE_NAME
    assert identity.software_version == ""  # the EPOS 24/5 dictionary has no 0x100A
    assert identity.simulated and identity.kind is DeviceKind.SIMULATED
    status = identity.as_status()
    assert status["device_kind"] == "simulated"
    assert status["drive_identity"]["serial_number"] == identity.serial_number


def test_a_drive_is_simulated_only_when_name_and_serial_both_say_so() -> None:
    real = DriveIdentity(0xFB, 0x20010000, 0x20450000, 0x47454E55, "EPOS", "")
    named = DriveIdentity(0xFB, 0x20010000, 0x20450000, 1234, SIMULATED_DEVICE_NAME, "")
    assert real.kind is DeviceKind.REAL and named.kind is DeviceKind.REAL
