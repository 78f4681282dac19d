"""Who the link lets through (controller/link/keys.py): Genu's client keys only. A stranger on the
host, without keys or with keys of their own and the controller's public key, gets no command, no
stop and no sample through, and is answered nothing."""

from __future__ import annotations

import contextlib
import os
import stat
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zmq
import zmq.auth

from controller.errors import ConfigurationError
from controller.link import CommandKind, LinkClient, LinkEndpoints, LinkServer
from controller.link.keys import LinkKeys, load_keys

Loop = Any


def _stranger(kind: int, endpoint: str, *, with_keys: bool) -> zmq.Socket[bytes]:
    sock: zmq.Socket[bytes] = zmq.Context.instance().socket(kind)
    sock.setsockopt(zmq.LINGER, 0)
    if with_keys:  # a key pair of its own, and the server's public key (the worst case: it leaked)
        public, secret = zmq.curve_keypair()
        sock.setsockopt(zmq.CURVE_SERVERKEY, load_keys().server_public)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, secret)
    sock.connect(endpoint)
    return sock


def _try_send(sock: zmq.Socket[bytes], frames: list[bytes]) -> None:
    """Send without waiting. A socket whose handshake the server refused has no peer to queue for,
    and zmq says so (Again): nothing went through, which is the point of these tests."""
    with contextlib.suppress(zmq.Again):
        sock.send_multipart(frames, zmq.NOBLOCK)


@pytest.mark.parametrize("with_keys", [False, True], ids=["no keys", "own keys"])
def test_a_stranger_gets_no_command_and_no_stop_through(
    server: LinkServer, handler: Any, run_loop: Loop, with_keys: bool
) -> None:
    stops: list[str] = []
    server.on_estop = stops.append
    with run_loop(server, handler):
        command = _stranger(zmq.DEALER, server.endpoints.command, with_keys=with_keys)
        estop = _stranger(zmq.DEALER, server.endpoints.estop, with_keys=with_keys)
        for i, kind in enumerate(("set_limits", "set_mode", "enable", "reset_fault")):
            _try_send(command, [b"", msgpack.packb({"id": i, "kind": kind, "args": {}})])
        _try_send(estop, [b"", msgpack.packb({"reason": "denial of service"})])
        answered = command.poll(1000) or estop.poll(200)
        command.close()
        estop.close()
        # Genu's own client is served at once, and its stop is the only one applied.
        with LinkClient(server.endpoints) as client:
            assert client.request(CommandKind.STATUS, timeout_s=2.0).ok
            assert client.estop("console stop", timeout_s=1.0).ok
    assert not answered
    assert [k for k in handler.kinds() if k is not CommandKind.ESTOP] == [CommandKind.STATUS]
    assert stops == ["console stop"]


@pytest.mark.parametrize("with_keys", [False, True], ids=["no keys", "own keys"])
def test_a_stranger_receives_no_telemetry(server: LinkServer, sample: Any, with_keys: bool) -> None:
    sub = _stranger(zmq.SUB, server.endpoints.telemetry, with_keys=with_keys)
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    from controller.link import TelemetrySubscriber

    genu = TelemetrySubscriber(server.endpoints.telemetry)
    got: list[Any] = []
    end = time.monotonic() + 5.0
    seq = 0
    while not got and time.monotonic() < end:
        server.publish(sample(seq))
        server.flush()
        seq += 1
        got += genu.receive(0.05)
    stranger_got = sub.poll(300)
    sub.close()
    genu.close()
    assert got, "Genu's own subscriber received nothing"
    assert not stranger_got


def test_keys_are_made_at_first_start_in_a_private_directory(tmp_path: Path) -> None:
    directory = tmp_path / "keys"
    keys = load_keys(directory)
    assert stat.S_IMODE(directory.stat().st_mode) == 0o700
    for path in directory.rglob("*"):
        assert stat.S_IMODE(path.stat().st_mode) == (0o700 if path.is_dir() else 0o600), path
    public, secret = zmq.auth.load_certificate(str(directory / "client.key_secret"))
    assert (public, secret) == (keys.client_public, keys.client_secret)
    assert keys.server_public != keys.client_public
    # Another process (another cache) finds the same keys.
    again = LinkKeys(directory, *zmq.auth.load_certificate(str(directory / "server.key_secret")),
                     *zmq.auth.load_certificate(str(directory / "client.key_secret")))  # type: ignore[arg-type]  # fmt: skip
    assert again == keys


def test_a_key_directory_others_can_read_is_refused(tmp_path: Path) -> None:
    directory = tmp_path / "open"
    directory.mkdir(mode=0o755)
    os.chmod(directory, 0o755)
    with pytest.raises(ConfigurationError, match="mode 755 lets others read"):
        load_keys(directory)


def test_a_server_with_other_keys_does_not_admit_genus_client(
    tmp_path: Path, handler: Any, run_loop: Loop
) -> None:
    """Keys are per installation: a client of another key directory is a stranger too."""
    other = load_keys(tmp_path / "other")
    with (
        LinkServer(LinkEndpoints.loopback_any(), keys=other) as server,
        run_loop(server, handler),
        LinkClient(server.endpoints) as client,
        LinkClient(server.endpoints, keys=other) as own,
    ):
        reply = client.request(CommandKind.STATUS, timeout_s=0.5)
        assert own.request(CommandKind.STATUS, timeout_s=2.0).ok  # the server itself answers
    assert not reply.ok and reply.data.get("timeout") is True
