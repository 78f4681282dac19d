"""`pdo_layout`: one struct for a whole mapped PDO, so the tick packs and unpacks it in one call."""

from __future__ import annotations

import struct
from typing import Any

from controller.errors import ConfigurationError


def pdo_layout(pdo: Any) -> struct.Struct:
    """One struct for a whole mapped PDO (a canopen PdoMap), from its variables' own formats.

    canopen encodes and decodes a PDO one variable at a time (a map lookup, a bounds check, a debug
    log line and a copy each); with every variable byte-aligned and in order, the same bytes come
    from one `pack_into` / `unpack_from` on the map's `data`. Refuses a mapping it cannot express.
    """
    formats: list[str] = []
    offset_bits = 0
    for var in pdo.map:
        od_var = var.od
        if var.offset != offset_bits or var.length % 8 or var.length != len(od_var):
            raise ConfigurationError(
                f"{pdo.name}: 0x{var.index:04X}:{var.subindex:02X} is not byte-aligned in order "
                f"(offset {var.offset} bits, length {var.length} bits)"
            )
        formats.append(od_var.STRUCT_TYPES[od_var.data_type].format.lstrip("<>=!@"))
        offset_bits += var.length
    layout = struct.Struct("<" + "".join(formats))
    if layout.size != len(pdo.data):
        raise ConfigurationError(f"{pdo.name}: layout of {layout.size} bytes for {len(pdo.data)} data bytes")
    return layout
