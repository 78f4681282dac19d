"""`genu admin backup` / `restore`: a consistent copy of the database while the backend runs.

SQLite's online backup API copies the pages of one snapshot (WAL readers do not block the recorder,
and the copy holds every transaction committed before it started, none after), so a backup taken
during a recording restores to a database whose sessions read back up to that moment. Beside the
copy go the audit anchor's key and a head written for the copy's own newest record (the live head
may already name records the copy does not hold). Every file is 0600, the folder 0700: the copy
holds what the database holds (password hashes, the pseudonym key).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from backend.audit_anchor import AuditAnchor
from backend.audit_chain import verify_chain
from backend.db import connect
from controller.contract.errors import ConfigurationError

BACKUP_DB = "genu.sqlite"
#: Pages copied per step: the live database is locked only for the steps, never for the whole copy.
_PAGES_PER_STEP = 4096


@dataclass(frozen=True)
class BackupResult:
    path: Path
    audit_records: int
    sessions: int


def _copy(source: sqlite3.Connection, target_path: Path) -> None:
    os.close(os.open(target_path, os.O_RDWR | os.O_CREAT, 0o600))
    os.chmod(target_path, 0o600)
    target = sqlite3.connect(str(target_path))
    try:
        source.backup(target, pages=_PAGES_PER_STEP)
    finally:
        target.close()


def backup(db_path: Path, dest_dir: Path, anchor_dir: Path | None = None) -> BackupResult:
    """Copy the database into `dest_dir` (a new or empty folder) with the anchor's key and a head."""
    if not db_path.is_file():
        raise ConfigurationError(f"no database at {db_path}")
    if dest_dir.exists() and any(dest_dir.iterdir()):
        raise ConfigurationError(f"backup folder {dest_dir} is not empty: choose a new one")
    dest_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(dest_dir, 0o700)
    live_anchor = AuditAnchor.beside(db_path, anchor_dir)
    target = dest_dir / BACKUP_DB
    source = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        _copy(source, target)
    finally:
        source.close()
    shutil.copyfile(live_anchor.key_path, dest_dir / f"{BACKUP_DB}.audit-key")
    os.chmod(dest_dir / f"{BACKUP_DB}.audit-key", 0o600)
    return _anchor_and_check(target, AuditAnchor.beside(target), fresh_head=True)


def _anchor_and_check(db_path: Path, anchor: AuditAnchor, *, fresh_head: bool) -> BackupResult:
    db = connect(db_path)
    try:
        if fresh_head:
            anchor.anchor_newest(db)
        verdict = verify_chain(db, anchor)
        if not verdict.ok:
            raise ConfigurationError(f"audit log of {db_path} fails its check: {verdict.problem}")
        integrity = next(iter(db.query("PRAGMA integrity_check")))
        if next(iter(integrity.values())) != "ok":
            raise ConfigurationError(f"{db_path} fails SQLite's integrity check: {integrity}")
        sessions = next(iter(db.query("SELECT count(*) AS n FROM sessions")))["n"]
        return BackupResult(db_path, verdict.records, int(sessions))
    finally:
        db.close()


def restore(src_dir: Path, db_path: Path, anchor_dir: Path | None = None) -> BackupResult:
    """Replace the database at `db_path` by the backup in `src_dir` (the backend must be stopped).

    The backup is checked first (SQLite integrity, its audit chain against its own anchor); the
    installation's anchor then takes the backup's head and key."""
    source_path = src_dir / BACKUP_DB
    if not source_path.is_file():
        raise ConfigurationError(f"no backup at {src_dir} (expected {BACKUP_DB} in it)")
    _anchor_and_check(source_path, AuditAnchor.beside(source_path), fresh_head=False)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    source = sqlite3.connect(f"file:{source_path}?mode=ro", uri=True)
    try:
        _copy(source, db_path)
    finally:
        source.close()
    folder = anchor_dir if anchor_dir is not None else db_path.parent
    for suffix in (".audit-key", ".audit-head"):
        target = folder / f"{db_path.name}{suffix}"
        shutil.copyfile(src_dir / f"{BACKUP_DB}{suffix}", target)
        os.chmod(target, 0o600)
    return _anchor_and_check(db_path, AuditAnchor.beside(db_path, anchor_dir), fresh_head=False)
