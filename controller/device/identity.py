"""What the controller drives, as the drive itself says on the bus: CiA 301 identity (0x1018 vendor
id, product code, revision, serial) and 0x1008 / 0x100A name and software version, read once at
boot by SDO.

The simulated EPOS (`genu sim`) answers with its own name and serial (`mark_simulated`), so the
backend learns "simulated" or "real" from the device, never from a client: a drive is simulated
only when its name and serial both say so, which no Maxon drive does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from controller.errors import DriveTimeout
from controller.modes import DeviceKind

IDENTITY_INDEX = 0x1018
DEVICE_NAME_INDEX = 0x1008
SOFTWARE_VERSION_INDEX = 0x100A
#: 0x1008 and 0x1018:04 of the simulated node.
SIMULATED_DEVICE_NAME = "Drive simulated by Genu"  # the EPOS 24/5 and the generic CiA 402 drive
SIMULATED_SERIAL = 0x47454E55  # "GENU"


@dataclass(frozen=True, slots=True)
class DriveIdentity:
    vendor_id: int
    product_code: int
    revision_number: int
    serial_number: int
    device_name: str
    software_version: str  # "" where the drive has no 0x100A

    @property
    def simulated(self) -> bool:
        return self.device_name == SIMULATED_DEVICE_NAME and self.serial_number == SIMULATED_SERIAL

    @property
    def kind(self) -> DeviceKind:
        return DeviceKind.SIMULATED if self.simulated else DeviceKind.REAL

    def as_status(self) -> dict[str, Any]:
        """The STATUS fields: device_kind and the identity itself."""
        return {"device_kind": self.kind.value, "drive_identity": asdict(self)}


def _string(node: Any, index: int) -> str:
    try:
        raw: bytes = node.sdo.upload(index, 0)
    except SdoAbortedError:  # the object does not exist on this drive
        return ""
    return raw.rstrip(b"\0").decode("latin-1")


def read_identity(node: Any) -> DriveIdentity:
    """Read the identity of a canopen RemoteNode by SDO (at boot, never in the tick)."""
    try:
        record = node.sdo[IDENTITY_INDEX]
        return DriveIdentity(
            vendor_id=int(record[1].raw),
            product_code=int(record[2].raw),
            revision_number=int(record[3].raw),
            serial_number=int(record[4].raw),
            device_name=_string(node, DEVICE_NAME_INDEX),
            software_version=_string(node, SOFTWARE_VERSION_INDEX),
        )
    except SdoCommunicationError as exc:
        raise DriveTimeout(f"0x{IDENTITY_INDEX:04X}: the drive did not answer its identity ({exc})") from exc


def mark_simulated(local_node: Any) -> None:
    """Make a canopen LocalNode answer as the simulated EPOS: its dictionary's own values, which a
    reset of the node (it forgets what was written) brings back."""
    od = local_node.object_dictionary
    for entry, value in (
        (od[DEVICE_NAME_INDEX], SIMULATED_DEVICE_NAME),
        (od[IDENTITY_INDEX][4], SIMULATED_SERIAL),
    ):
        entry.default = value
        entry.value = value
