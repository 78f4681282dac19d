"""The link's keys: ZeroMQ CURVE, made at first start in a directory only Genu's user can read.

Every socket of the controller link and of the simulator's control endpoint is a CURVE server with
one server key pair; a client must hold a key pair whose public half is in `authorized/`, checked by
a ZAP handler (pyzmq's ThreadAuthenticator) at the handshake. A client without keys, or with keys of
its own, never gets a message through and receives nothing (docs/safety.md, "The link").

    $GENU_LINK_KEYS_DIR (default var/link-keys), mode 0700, owned by Genu's user
      server.key, server.key_secret      controller and simulator (CURVE server)
      client.key, client.key_secret      the backend and Genu's own tools
      authorized/client.key              public keys allowed to connect

The directory is made atomically (built beside it, then renamed), so processes starting together
(the compose deployment shares it as a volume) agree on one set of keys. A directory that others can
read or write is refused, never used.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator

from controller.contract.errors import ConfigurationError

#: Environment variable naming the keys directory (one home for every Genu process).
KEYS_DIR_ENV = "GENU_LINK_KEYS_DIR"
DEFAULT_KEYS_DIR = Path("var/link-keys")
#: ZAP domain of every Genu socket.
ZAP_DOMAIN = b"genu"

_SERVER = "server"
_CLIENT = "client"
_AUTHORIZED = "authorized"


def keys_dir_from_env() -> Path:
    return Path(os.environ.get(KEYS_DIR_ENV) or DEFAULT_KEYS_DIR)


@dataclass(frozen=True, slots=True)
class LinkKeys:
    """The CURVE keys of this host's Genu processes (z85-encoded, as zmq.auth stores them)."""

    directory: Path
    server_public: bytes
    server_secret: bytes
    client_public: bytes
    client_secret: bytes

    @property
    def authorized_dir(self) -> Path:
        return self.directory / _AUTHORIZED

    def serve(self, sock: zmq.Socket[bytes]) -> None:
        """Make a bound socket a CURVE server whose clients the authenticator checks."""
        sock.setsockopt(zmq.ZAP_DOMAIN, ZAP_DOMAIN)
        sock.setsockopt(zmq.CURVE_SECRETKEY, self.server_secret)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, self.server_public)
        sock.setsockopt(zmq.CURVE_SERVER, 1)

    def connect(self, sock: zmq.Socket[bytes]) -> None:
        """Give a connecting socket Genu's client keys and the server key to expect."""
        sock.setsockopt(zmq.CURVE_SERVERKEY, self.server_public)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, self.client_public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, self.client_secret)

    def authenticator(self, context: zmq.Context[zmq.Socket[bytes]]) -> ThreadAuthenticator:
        """A started ZAP handler on `context` that admits only the public keys in `authorized/`."""
        auth = ThreadAuthenticator(context)
        auth.start()
        if auth.thread is not None:
            auth.thread.name = "genu-zap"  # raised with the link's other threads (app.controller_threads)
        auth.configure_curve(domain=ZAP_DOMAIN.decode(), location=str(self.authorized_dir))
        return auth


def _check_private(path: Path) -> None:
    info = path.stat()
    if info.st_uid != os.getuid():
        raise ConfigurationError(
            f"{KEYS_DIR_ENV}={path}: owned by uid {info.st_uid}, not by this user ({os.getuid()})"
        )
    if stat.S_IMODE(info.st_mode) & 0o077:
        raise ConfigurationError(
            f"{KEYS_DIR_ENV}={path}: mode {stat.S_IMODE(info.st_mode):o} lets others read the link's"
            " keys; it must be 700 (chmod 700, or remove it to have new keys made)"
        )


def _make(directory: Path) -> None:
    """Build a complete key directory beside `directory` and rename it into place (first one wins)."""
    directory.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=".link-keys-", dir=directory.parent))  # mode 0700
    try:
        zmq.auth.create_certificates(str(building), _SERVER)
        zmq.auth.create_certificates(str(building), _CLIENT)
        (building / _AUTHORIZED).mkdir(mode=0o700)
        (building / _AUTHORIZED / f"{_CLIENT}.key").write_bytes((building / f"{_CLIENT}.key").read_bytes())
        for path in building.rglob("*"):
            path.chmod(0o700 if path.is_dir() else 0o600)
        try:
            os.rename(building, directory)
        except OSError:
            if not directory.is_dir():
                raise
    finally:
        if building.exists():
            for path in sorted(building.rglob("*"), reverse=True):
                path.rmdir() if path.is_dir() else path.unlink()
            building.rmdir()


_cache: dict[Path, LinkKeys] = {}
_cache_lock = threading.Lock()


def load_keys(directory: Path | None = None) -> LinkKeys:
    """The keys in `directory` (default: $GENU_LINK_KEYS_DIR or var/link-keys), made at first use."""
    path = (directory or keys_dir_from_env()).absolute()
    with _cache_lock:
        found = _cache.get(path)
        if found is not None:
            return found
        if not path.exists():
            _make(path)
        _check_private(path)
        try:
            server_public, server_secret = zmq.auth.load_certificate(str(path / f"{_SERVER}.key_secret"))
            client_public, client_secret = zmq.auth.load_certificate(str(path / f"{_CLIENT}.key_secret"))
        except (OSError, ValueError) as exc:
            raise ConfigurationError(
                f"{KEYS_DIR_ENV}={path}: the link's keys cannot be read ({exc})"
            ) from exc
        if server_secret is None or client_secret is None:
            raise ConfigurationError(f"{KEYS_DIR_ENV}={path}: a secret key file has no secret key")
        with contextlib.suppress(FileNotFoundError):
            _check_private(path / _AUTHORIZED)
        keys = LinkKeys(path, server_public, server_secret, client_public, client_secret)
        _cache[path] = keys
        return keys
