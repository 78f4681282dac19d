"""The one-struct PDO fast path gives the bytes canopen's per-variable API gives."""

from __future__ import annotations

from typing import Any

import canopen
import pytest

from controller.device import epos_objects as obj
from controller.device.epos_master import RPDO1_OBJECTS, TPDO1_OBJECTS, TPDO2_OBJECTS
from controller.device.pdo_layout import pdo_layout
from controller.errors import ConfigurationError


def _mapped(kind: str, objects: tuple[obj.ObjectAddress, ...]) -> Any:
    node: Any = canopen.RemoteNode(1, str(obj.eds_path()))
    canopen.Network().add_node(node)  # never connected: nothing here is sent
    pdo = (node.tpdo if kind == "tpdo" else node.rpdo)[1]
    pdo.read(from_od=True)
    pdo.clear()
    for index, subindex in objects:
        pdo.add_variable(index, subindex)
    return pdo


@pytest.mark.parametrize(
    ("kind", "objects", "values"),
    [
        ("rpdo", RPDO1_OBJECTS, (0x000F, -8200)),
        ("tpdo", TPDO1_OBJECTS, (0x0637, -123_456_789, -4321)),
        ("tpdo", TPDO2_OBJECTS, (7999, 2_000_000)),
    ],
)
def test_layout_packs_and_unpacks_like_the_per_variable_api(
    kind: str, objects: tuple[obj.ObjectAddress, ...], values: tuple[int, ...]
) -> None:
    pdo = _mapped(kind, objects)
    for (index, _), value in zip(objects, values, strict=True):
        pdo[index].raw = value
    reference = bytes(pdo.data)
    layout = pdo_layout(pdo)
    assert layout.unpack_from(pdo.data) == values
    pdo.data[:] = bytes(len(pdo.data))
    layout.pack_into(pdo.data, 0, *values)
    assert bytes(pdo.data) == reference


def test_layout_refuses_a_mapping_it_cannot_express() -> None:
    pdo = _mapped("rpdo", RPDO1_OBJECTS)
    pdo.map[1].offset = 20  # not byte-aligned, not after the controlword
    with pytest.raises(ConfigurationError, match="not byte-aligned"):
        pdo_layout(pdo)
