"""The database: one SQLite file in WAL mode, written only by the backend.

`synchronous=FULL` makes every committed transaction durable across a power loss (WAL alone with
NORMAL may lose the last transactions). Schema changes are numbered SQL files in migrations/
(`0001_initial.sql`, ...), applied in order at start through sqlite-utils' `Migrations`, each inside
one transaction with its record in `_sqlite_migrations`.
"""

from __future__ import annotations

import os
import re
import sqlite3
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import sqlite_utils
from sqlite_utils.migrations import Migrations

from controller.contract.errors import ConfigurationError

T = TypeVar("T")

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
    # Patients' records, password hashes and the pseudonym key: readable by the backend's user only
    # (SQLite gives the -wal and -shm files the database's mode).
    os.close(os.open(db_path, os.O_RDWR | os.O_CREAT, 0o600))
    os.chmod(db_path, 0o600)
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
    transactions from interleaving. Reads (`query_one`, `query_all`) use a read-only connection per
    thread: in WAL mode they see every committed transaction and never wait for a writer, so a request
    is not held up behind the recorder's commit. `read()` is the writing connection itself, for the
    few readers that must see their own transaction's uncommitted rows.

    Small writes that many requests make (audit records of reads) go through `write_grouped`: one
    committer thread runs every job queued while the previous commit was syncing in one transaction,
    so N concurrent requests share one fsync instead of queueing for N. Each caller still returns only
    once its own job is committed and durable.
    """

    def __init__(self, db_path: Path, migrations_dir: Path) -> None:
        self.path = db_path
        self.db = connect(db_path)
        self.version = migrate(self.db, migrations_dir)
        self.after_commit: Callable[[sqlite_utils.Database], None] | None = None
        self._lock = threading.RLock()
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()
        self._jobs: list[tuple[Callable[[sqlite_utils.Database], Any], Future[Any]]] = []
        self._jobs_ready = threading.Condition()
        self._closed = False
        self._committer = threading.Thread(target=self._commit_loop, name="genu-group-commit", daemon=True)
        self._committer.start()

    @contextmanager
    def write(self) -> Iterator[sqlite_utils.Database]:
        """One transaction; committed (and durable) when the block ends without error. After the
        outermost one commits, `after_commit` runs (the audit anchor), still holding the lock."""
        with self._lock:
            depth = getattr(self._local, "writing", 0)
            with self.db.atomic():
                self._local.writing = depth + 1
                try:
                    yield self.db
                finally:
                    self._local.writing = depth
            if depth == 0 and self.after_commit is not None:
                self.after_commit(self.db)

    def write_grouped(self, job: Callable[[sqlite_utils.Database], T]) -> T:
        """Run `job` in the committer's next transaction; return its result once committed (durable).

        The job runs inside a savepoint: if it raises, its own changes are undone and the exception
        is raised here, while the other jobs of the same transaction still commit.
        """
        if getattr(self._local, "writing", 0):
            # Called inside this thread's own transaction: the job joins it (waiting for the
            # committer here would wait for this very transaction to end).
            with self.db.atomic():
                return job(self.db)
        future: Future[T] = Future()
        with self._jobs_ready:
            if self._closed:
                raise RuntimeError("store is closed")
            self._jobs.append((job, future))
            self._jobs_ready.notify()
        return future.result()

    def _commit_loop(self) -> None:
        while True:
            with self._jobs_ready:
                while not self._jobs and not self._closed:
                    self._jobs_ready.wait()
                if not self._jobs:
                    return
                jobs, self._jobs = self._jobs, []
            results: list[tuple[Future[Any], Any, BaseException | None]] = []
            try:
                with self.write() as db:
                    for index, (job, future) in enumerate(jobs):
                        try:
                            with db.atomic():  # a savepoint: a failing job undoes only its own changes
                                value = job(db)
                        except Exception as exc:
                            results.append((future, None, exc))
                            if not db.conn.in_transaction:
                                # A RAISE(ROLLBACK) took the whole transaction: the jobs before this one
                                # are undone too (the commit below fails them); the rest go again.
                                with self._jobs_ready:
                                    self._jobs[:0] = jobs[index + 1 :]
                                jobs = jobs[: index + 1]
                                break
                        else:
                            results.append((future, value, None))
            except BaseException as exc:  # the commit failed: nothing of this batch is durable
                for _, future in jobs:
                    if not future.done():
                        future.set_exception(exc)
                continue
            for future, value, error in results:
                if error is None:
                    future.set_result(value)
                else:
                    future.set_exception(error)

    @contextmanager
    def read(self) -> Iterator[sqlite_utils.Database]:
        with self._lock:
            yield self.db

    def _thread_reader(self) -> sqlite3.Connection:
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            conn = self.reader()
            conn.row_factory = sqlite3.Row
            self._local.conn = conn
            with self._readers_lock:
                self._readers.append(conn)
        return conn

    def query_one(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> dict[str, Any] | None:
        row = self._thread_reader().execute(sql, params).fetchone()
        return None if row is None else dict(row)

    def query_all(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> list[dict[str, Any]]:
        return [dict(row) for row in self._thread_reader().execute(sql, params).fetchall()]

    def reader(self) -> sqlite3.Connection:
        """A separate read-only connection (WAL readers do not block the recorder)."""
        conn = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, check_same_thread=False)
        return conn

    def close(self) -> None:
        with self._jobs_ready:
            self._closed = True
            self._jobs_ready.notify_all()
        if threading.current_thread() is not self._committer:
            self._committer.join(timeout=10.0)
        with self._readers_lock:
            for conn in self._readers:
                conn.close()
            self._readers.clear()
        with self._lock:
            self.db.close()
