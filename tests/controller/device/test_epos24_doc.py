"""docs/epos24.md cites a source for every object Genu uses: each object the drive layer names
(epos_objects.py, drive_profile.py, identity.py) has a table row there naming one of its sources."""

from __future__ import annotations

import re
from pathlib import Path

from controller.device import drive_profile, epos_objects, identity

DOC = Path(__file__).resolve().parents[3] / "docs" / "epos24.md"


def _sources(text: str) -> set[str]:
    section = text.split("## Sources", 1)[1].split("\n## ", 1)[0]
    return {m.group(1) for m in re.finditer(r"^\| ([A-Za-z0-9-]+) \|", section, re.M)} - {"key"}


def _indices() -> set[int]:
    named = {
        value[0]
        for module in (epos_objects, drive_profile)
        for value in vars(module).values()
        if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, int) for v in value)
    }
    return named | {identity.IDENTITY_INDEX, identity.DEVICE_NAME_INDEX, identity.SOFTWARE_VERSION_INDEX}


def _cited(index: int, rows: list[str], sources: set[str]) -> bool:
    for row in rows:
        cells = set(re.findall(r"[A-Za-z0-9-]+", row))
        if not cells & sources:
            continue
        if f"0x{index:04X}" in row:
            return True
        for low, high in re.findall(r"0x([0-9A-F]{4}) … 0x([0-9A-F]{4})", row):
            if int(low, 16) <= index <= int(high, 16):
                return True
    return False


def test_every_object_genu_uses_has_a_row_citing_a_source() -> None:
    text = DOC.read_text()
    sources = _sources(text)
    assert {"CiA301", "CiA402", "EPOSOD", "CANSTACK", "CiA402-2"} <= sources
    rows = [line for line in text.splitlines() if line.startswith("| 0x") or line.startswith("| RPDO")
            or line.startswith("| TPDO") or line.startswith("| sources")]  # fmt: skip
    indices = _indices() | {epos_objects.RPDO_COMM_BASE, epos_objects.TPDO_MAP_BASE + 1}
    uncited = sorted(f"0x{i:04X}" for i in indices if not _cited(i, rows, sources))
    assert not uncited, f"objects without a cited source in docs/epos24.md: {uncited}"
