"""The database: one SQLite file in WAL mode, written only by the backend.

`synchronous=FULL` makes every committed transaction durable across a power loss (WAL alone with
NORMAL may lose the last transactions). Schema changes are numbered SQL files in migrations/
(`0001_initial.sql`, ...), applied in order at start through sqlite-utils' `Migrations`, each inside
one transaction with its record in `_sqlite_migrations`.
"""

from __future__ import annotations

import re
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import sqlite_utils
from sqlite_utils.migrations import Migrations

from controller.errors import ConfigurationError

MIGRATION_SET = "genu"
_MIGRATION_NAME = re.compile(r"^(\d{4})_[a-z0-9_]+\.sql$")


def split_statements(script: str) -> list[str]:
    """Split a script into statements; trigger bodies (with inner `;`) stay whole."""
    statements: list[str] = []
    pending = ""
    for line in script.splitlines(keepends=True):
        if not pending and line.strip().startswith("--"):
            continue
        pending += line
        if sqlite3.complete_statement(pending):
            if pending.strip():
                statements.append(pending.strip())
            pending = ""
    if pending.strip():
        raise ConfigurationError(f"migration ends inside an unfinished statement: {pending.strip()[:60]!r}")
    return statements


def migration_files(migrations_dir: Path) -> list[Path]:
    """Numbered migration files in order; a gap or a duplicate number is a configuration error."""
    if not migrations_dir.is_dir():
        raise ConfigurationError(f"migrations_dir={str(migrations_dir)!r} is not a folder")
    files = sorted(p for p in migrations_dir.iterdir() if p.suffix == ".sql")
    for expected, path in enumerate(files, start=1):
        match = _MIGRATION_NAME.match(path.name)
        if match is None or int(match.group(1)) != expected:
            raise ConfigurationError(
                f"migration {path.name!r}: expected number {expected:04d} and a name like 0001_initial.sql"
            )
    return files


def build_migrations(migrations_dir: Path, *, up_to: int | None = None) -> Migrations:
    """The migration set from the numbered files (optionally only the first `up_to`)."""
    migrations = Migrations(MIGRATION_SET)
    for number, path in enumerate(migration_files(migrations_dir), start=1):
        if up_to is not None and number > up_to:
            break
        statements = split_statements(path.read_text(encoding="utf-8"))

        def apply(db: sqlite_utils.Database, statements: list[str] = statements) -> None:
            for statement in statements:
                db.execute(statement)

        migrations(name=path.stem)(apply)
    return migrations


def connect(db_path: Path) -> sqlite_utils.Database:
    """Open the file with the durability settings every backend connection uses."""
    db_path.parent.mkdir(parents=True, exist_ok=True)
    # isolation_level=None: no implicit transactions; every write runs inside `Store.write()`.
    conn = sqlite3.connect(str(db_path), check_same_thread=False, isolation_level=None, timeout=10.0)
    db = sqlite_utils.Database(conn)
    db.enable_wal()
    db.execute("PRAGMA synchronous=FULL")
    db.execute("PRAGMA foreign_keys=ON")
    return db


def schema_version(db: sqlite_utils.Database) -> int:
    """Number of Genu migrations applied to this database."""
    return len(Migrations(MIGRATION_SET).applied(db))


def migrate(db: sqlite_utils.Database, migrations_dir: Path, *, up_to: int | None = None) -> int:
    """Apply pending migrations; refuse a database newer than this code. Returns the schema version."""
    known = len(migration_files(migrations_dir))
    applied = schema_version(db)
    if applied > known:
        raise ConfigurationError(
            f"database schema version {applied} is newer than this Genu ({known} migrations); upgrade Genu"
        )
    build_migrations(migrations_dir, up_to=up_to).apply(db)
    return schema_version(db)


class Store:
    """The backend's single writing connection, shared by request threads and the recorder.

    SQLite allows one writer at a time; a lock around the one connection serialises writes and keeps
    transactions from interleaving. Long reads (exports) open their own read-only connection.
    """

    def __init__(self, db_path: Path, migrations_dir: Path) -> None:
        self.path = db_path
        self.db = connect(db_path)
        self.version = migrate(self.db, migrations_dir)
        self._lock = threading.RLock()

    @contextmanager
    def write(self) -> Iterator[sqlite_utils.Database]:
        """One transaction; committed (and durable) when the block ends without error."""
        with self._lock, self.db.atomic():
            yield self.db

    @contextmanager
    def read(self) -> Iterator[sqlite_utils.Database]:
        with self._lock:
            yield self.db

    def query_one(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> dict[str, Any] | None:
        with self.read() as db:
            rows = list(db.query(sql, params))
        return rows[0] if rows else None

    def query_all(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> list[dict[str, Any]]:
        with self.read() as db:
            return list(db.query(sql, params))

    def reader(self) -> sqlite3.Connection:
        """A separate read-only connection (WAL readers do not block the recorder)."""
        conn = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, check_same_thread=False)
        return conn

    def close(self) -> None:
        with self._lock:
            self.db.close()
