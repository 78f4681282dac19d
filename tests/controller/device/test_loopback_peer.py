"""The simulated bus admits a connection by the owner of the socket at its other end."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from controller.device.loopback_peer import peer_uid


def test_the_kernel_names_this_process_user_as_the_owner_of_a_loopback_peer() -> None:
    with socket.create_server(("127.0.0.1", 0)) as server:
        client = socket.create_connection(server.getsockname())
        accepted, peer = server.accept()
        with client, accepted:
            assert peer_uid(peer, accepted.getsockname()) == os.getuid()
            # A pair the kernel does not list is nobody's.
            assert peer_uid(("127.0.0.1", 1), accepted.getsockname()) is None


def test_the_owner_is_read_from_the_row_of_that_pair_only(tmp_path: Path) -> None:
    # /proc/net/tcp: local and remote address in host order, then the uid in the eighth column.
    local, remote = "0100007F:1F90", "0100007F:D431"
    table = tmp_path / "tcp"
    table.write_text(
        "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid\n"
        f"   0: {remote} {local} 01 00000000:00000000 00:00000000 00000000  1001\n"
        f"   1: {local} {remote} 01 00000000:00000000 00:00000000 00000000    65534\n"
    )
    if socket.htonl(1) != 1:  # little-endian host: 127.0.0.1 prints as 0100007F
        assert peer_uid(("127.0.0.1", 0xD431), ("127.0.0.1", 0x1F90), table) == 1001
    assert peer_uid(("127.0.0.1", 0xD432), ("127.0.0.1", 0x1F90), table) is None
    assert peer_uid(("127.0.0.1", 0xD431), ("127.0.0.1", 0x1F90), tmp_path / "missing") is None
