"""The audit chain's anchor, kept outside the database: the newest record's id and hash, with an
HMAC-SHA256 under a key that is not in the database either.

The hash chain alone (backend/audit_chain.py) shows an edited or deleted record in the middle, but
not the newest records deleted, nor an edit with every later hash recomputed: both leave a chain
that is valid in itself. The anchor names the head the chain must still contain: truncation
leaves the anchored id missing, re-chaining changes its hash. The head is written after every
commit that added records (`sync`, from the store); a crash between the commit and the write leaves
the newest records unanchored (verify counts them), never a false alarm. An anchor that no longer
matches is left as it is, so a restart never makes tampering look intact.

Both files are 0600 and live beside the database unless GENU_AUDIT_ANCHOR_DIR names another
folder (better: one the database's writer cannot change).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import sqlite_utils

from backend.audit_chain import GENESIS_SHA256
from controller.contract.errors import ConfigurationError

if TYPE_CHECKING:
    from backend.db import Store
    from backend.settings import BackendSettings


def _write_private(path: Path, data: bytes) -> None:
    """Write atomically (rename over the old file) with mode 0600, synced to disk."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


@dataclass(frozen=True)
class Head:
    id: int
    sha256: str


class AuditAnchor:
    def __init__(self, key_path: Path, head_path: Path) -> None:
        self.key_path = key_path
        self.head_path = head_path
        self._lock = threading.Lock()
        self._written_id: int | None = None
        key_path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not key_path.exists()
        if fresh:
            _write_private(key_path, secrets.token_hex(32).encode("ascii"))
        os.chmod(key_path, 0o600)
        self._key = bytes.fromhex(key_path.read_text(encoding="ascii").strip())
        if fresh:
            # A new anchor starts at the empty chain; from now on a missing head file is tampering.
            self._write(Head(0, GENESIS_SHA256))

    @classmethod
    def beside(cls, db_path: Path, anchor_dir: Path | None = None) -> AuditAnchor:
        folder = anchor_dir if anchor_dir is not None else db_path.parent
        return cls(folder / f"{db_path.name}.audit-key", folder / f"{db_path.name}.audit-head")

    def _mac(self, head: Head) -> str:
        return hmac.new(self._key, f"{head.id}:{head.sha256}".encode("ascii"), hashlib.sha256).hexdigest()

    def read(self) -> Head | None:
        """The anchored head; None when there is none yet. A forged or damaged anchor is an error."""
        try:
            data: dict[str, Any] = json.loads(self.head_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            raise ConfigurationError(f"audit anchor {self.head_path} is unreadable: {exc}") from exc
        head = Head(int(data["id"]), str(data["sha256"]))
        if not hmac.compare_digest(self._mac(head), str(data.get("mac", ""))):
            raise ConfigurationError(f"audit anchor {self.head_path} does not carry a valid MAC")
        return head

    def sync(self, db: sqlite_utils.Database) -> None:
        """Anchor the newest record, unless the old anchor no longer matches the chain (evidence kept)."""
        rows = list(db.query("SELECT id, sha256 FROM audit_log ORDER BY id DESC LIMIT 1"))
        if not rows or rows[0]["id"] == self._written_id:
            return
        newest = Head(int(rows[0]["id"]), str(rows[0]["sha256"]))
        with self._lock:
            try:
                old = self.read()
            except ConfigurationError:
                return
            if old is not None and not _chain_holds(db, old):
                return
            if old is None:
                return  # the key exists but its head was removed: leave the evidence
            self._write(newest)

    def anchor_newest(self, db: sqlite_utils.Database) -> None:
        """Anchor the newest record whatever the old head says (a backup's copy, checked after)."""
        rows = list(db.query("SELECT id, sha256 FROM audit_log ORDER BY id DESC LIMIT 1"))
        with self._lock:
            self._write(Head(int(rows[0]["id"]), str(rows[0]["sha256"])) if rows else Head(0, GENESIS_SHA256))

    def _write(self, head: Head) -> None:
        payload = {"id": head.id, "sha256": head.sha256, "mac": self._mac(head)}
        _write_private(self.head_path, json.dumps(payload).encode("utf-8"))
        self._written_id = head.id


def _chain_holds(db: sqlite_utils.Database, head: Head) -> bool:
    if head.id == 0:
        return True
    rows = list(db.query("SELECT sha256 FROM audit_log WHERE id = ?", [head.id]))
    return bool(rows) and rows[0]["sha256"] == head.sha256


def attach_anchor(store: Store, settings: BackendSettings) -> AuditAnchor:
    """The anchor of this store's audit log, kept up to date after every commit from now on."""
    anchor = AuditAnchor.beside(settings.db_path, settings.audit_anchor_dir)
    store.after_commit = anchor.sync
    with store.read() as db:
        anchor.sync(db)  # records a crash left unanchored
    return anchor
