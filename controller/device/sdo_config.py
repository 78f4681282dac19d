"""The master's boot-time SDO work: write a drive object and read it back, map the PDOs and verify
the mapping. A mismatch raises DriveConfigurationMismatch, a silent drive DriveTimeout."""

from __future__ import annotations

from typing import Any

from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from controller.device import epos_objects as obj
from controller.device.drive_profile import DriveProfile
from controller.errors import DriveConfigurationMismatch, DriveTimeout


class SdoConfiguration:
    """Mixed into EposMaster: the SDO reads and writes of `boot()`, on its `node` and `profile`."""

    node: Any
    profile: DriveProfile

    def _sdo_write(self, address: obj.ObjectAddress, value: int, name: str) -> None:
        index, subindex = address
        try:
            self._sdo_var(address).raw = value
        except SdoAbortedError as exc:
            raise DriveConfigurationMismatch(
                f"0x{index:04X}:{subindex:02X} {name}: drive refused {value} (SDO abort 0x{exc.code:08X})"
            ) from exc
        except SdoCommunicationError as exc:
            raise DriveTimeout(f"0x{index:04X}:{subindex:02X} {name}: no SDO answer ({exc})") from exc

    def _sdo_read(self, address: obj.ObjectAddress, name: str) -> int:
        index, subindex = address
        try:
            return int(self._sdo_var(address).raw)
        except SdoAbortedError as exc:
            raise DriveConfigurationMismatch(
                f"0x{index:04X}:{subindex:02X} {name}: read refused (SDO abort 0x{exc.code:08X})"
            ) from exc
        except SdoCommunicationError as exc:
            raise DriveTimeout(f"0x{index:04X}:{subindex:02X} {name}: no SDO answer ({exc})") from exc

    def _sdo_var(self, address: obj.ObjectAddress) -> Any:
        index, subindex = address
        entry = self.node.sdo[index]
        if isinstance(self.node.object_dictionary[index], objectdictionary.ODVariable):
            return entry
        return entry[subindex]

    def _write_verified(self, address: obj.ObjectAddress, value: int, name: str) -> None:
        self._sdo_write(address, value, name)
        self._expect(address, value, name)

    def _expect(self, address: obj.ObjectAddress, value: int, name: str) -> None:
        read = self._sdo_read(address, name)
        if read != value:
            index, subindex = address
            raise DriveConfigurationMismatch(
                f"0x{index:04X}:{subindex:02X} {name}: wrote {value}, read back {read}"
            )

    def _configure_pdos(self) -> None:
        """Map TPDO1/2 and RPDO1 (transmission type 1: every SYNC), disable the others, read back."""
        profile = self.profile
        layout = {
            ("tpdo", 1): profile.tpdo1_objects(),
            ("tpdo", 2): profile.tpdo2_objects(),
            ("rpdo", 1): profile.rpdo1_objects(),
        }
        for kind, pdo_set, comm_base, map_base in (
            ("tpdo", self.node.tpdo, obj.TPDO_COMM_BASE, obj.TPDO_MAP_BASE),
            ("rpdo", self.node.rpdo, obj.RPDO_COMM_BASE, obj.RPDO_MAP_BASE),
        ):
            for number in range(1, obj.PDO_COUNT + 1):
                pdo = pdo_set[number]
                pdo.read(from_od=True)  # COB-IDs of the predefined connection set, from the EDS
                pdo.clear()
                objects = layout.get((kind, number), ())
                for index, subindex in objects:
                    pdo.add_variable(index, subindex)
                pdo.trans_type = obj.TRANSMISSION_EVERY_SYNC
                pdo.enabled = bool(objects)
                pdo.save()
                if not objects:
                    pdo.enabled = False
                self._verify_pdo(comm_base + number - 1, map_base + number - 1, pdo, objects)

    def _verify_pdo(
        self,
        comm_index: int,
        map_index: int,
        pdo: Any,
        objects: tuple[obj.ObjectAddress, ...],
    ) -> None:
        cob_id = int(self._sdo_read((comm_index, 1), "PDO COB-ID"))
        valid = not cob_id & obj.PDO_DISABLED_BIT
        if valid != bool(objects) or (cob_id & 0x7FF) != pdo.cob_id:
            raise DriveConfigurationMismatch(
                f"0x{comm_index:04X}:01 PDO COB-ID: expected 0x{pdo.cob_id:X} "
                f"{'valid' if objects else 'disabled'}, read back 0x{cob_id:08X}"
            )
        if not objects:
            return
        self._expect((comm_index, 2), obj.TRANSMISSION_EVERY_SYNC, "PDO transmission type")
        self._expect((map_index, 0), len(objects), "PDO number of mapped objects")
        for slot, (index, subindex) in enumerate(objects, start=1):
            bits = len(
                self.node.object_dictionary[index]
                if not subindex
                else self.node.object_dictionary[index][subindex]
            )
            self._expect((map_index, slot), index << 16 | subindex << 8 | bits, f"PDO mapping entry {slot}")

    # ------------------------------------------------------------------ per tick
