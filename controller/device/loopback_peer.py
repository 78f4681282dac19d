"""Who is at the other end of a loopback TCP connection: the owner of the peer's socket, from the
kernel's table (/proc/net/tcp), the TCP counterpart of a unix socket's peer credentials.

`genu sim` serves its CAN bus through python-can-remote, a websocket server without authentication
and with no unix-socket option. Its client's TLS (`wss://` with an `ssl_context`) waits for data with
select() on the raw socket, so a second frame already decrypted into the TLS buffer waits for the
next one to arrive: a SYNC could sit behind the frame before it for a whole tick. The server instead
admits a connection only if the socket at its other end belongs to Genu's own user (the user who can
read the link's keys, controller/link/keys.py): the check runs once per connection, before any byte
of it is read, and changes nothing on the wire. Linux only; an address not found is refused.
"""

from __future__ import annotations

import socket
import struct
from pathlib import Path

#: The kernel's table of IPv4 TCP sockets of this network namespace.
PROC_NET_TCP = Path("/proc/net/tcp")


def _hex_address(ip: str, port: int) -> str:
    """An address as /proc/net/tcp prints it: the 32-bit address in host order, then the port."""
    (value,) = struct.unpack("=I", socket.inet_aton(ip))
    return f"{value:08X}:{port:04X}"


def peer_uid(peer: tuple[str, int], local: tuple[str, int], table: Path = PROC_NET_TCP) -> int | None:
    """The uid owning the socket `peer` connected to `local`, or None when the kernel lists none."""
    try:
        want_local, want_remote = _hex_address(*peer), _hex_address(*local)
        lines = table.read_text().splitlines()[1:]
    except (OSError, ValueError):
        return None
    for line in lines:
        fields = line.split()
        if len(fields) > 7 and fields[1] == want_local and fields[2] == want_remote:
            return int(fields[7])
    return None
