"""`Store.write_grouped`: concurrent small writes share commits, each caller returns once it is durable,
and a failing job fails only its own caller. Reads never wait for the writer."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from backend.db import Store
from backend.settings import BackendSettings

MIGRATIONS = BackendSettings().migrations_dir


@pytest.fixture
def store(tmp_path: Path):  # type: ignore[no-untyped-def]
    s = Store(tmp_path / "g.sqlite", MIGRATIONS)
    with s.write() as db:
        db.execute("CREATE TABLE t (n INTEGER PRIMARY KEY)")
    yield s
    s.close()


def _committed(store: Store) -> list[int]:
    conn = store.reader()
    try:
        return [n for (n,) in conn.execute("SELECT n FROM t ORDER BY n")]
    finally:
        conn.close()


def test_concurrent_jobs_share_a_commit_and_each_is_durable_on_return(store: Store) -> None:
    seen_after_return: list[bool] = []

    def writer(n: int) -> None:
        store.write_grouped(lambda db: db.execute("INSERT INTO t (n) VALUES (?)", [n]))
        seen_after_return.append(n in _committed(store))

    with store.write():  # hold the writer so that all 20 jobs queue behind one commit
        threads = [threading.Thread(target=writer, args=(n,)) for n in range(20)]
        for t in threads:
            t.start()
        time.sleep(0.2)
        assert _committed(store) == []
    for t in threads:
        t.join(timeout=10)
    assert _committed(store) == list(range(20))
    assert seen_after_return == [True] * 20


def test_a_failing_job_fails_its_caller_only(store: Store) -> None:
    errors: list[Exception] = []

    def run(n: int) -> None:
        try:
            store.write_grouped(lambda db: db.execute("INSERT INTO t (n) VALUES (?)", [n]))
        except Exception as exc:
            errors.append(exc)

    with store.write() as db:
        db.execute("INSERT INTO t (n) VALUES (5)")
    with store.write():
        threads = [threading.Thread(target=run, args=(n,)) for n in (4, 5, 6)]
        for t in threads:
            t.start()
        time.sleep(0.2)
    for t in threads:
        t.join(timeout=10)
    assert len(errors) == 1 and "UNIQUE" in str(errors[0])
    assert _committed(store) == [4, 5, 6]


def test_inside_a_transaction_the_job_joins_it(store: Store) -> None:
    with pytest.raises(RuntimeError, match="undo"), store.write():
        store.write_grouped(lambda db: db.execute("INSERT INTO t (n) VALUES (1)"))
        raise RuntimeError("undo")
    assert _committed(store) == []


def test_reads_do_not_wait_for_a_writer(store: Store) -> None:
    with store.write() as db:
        db.execute("INSERT INTO t (n) VALUES (1)")
    got: list[object] = []
    with store.write() as db:  # a long transaction holding the writer
        db.execute("INSERT INTO t (n) VALUES (2)")
        reader = threading.Thread(target=lambda: got.append(store.query_all("SELECT n FROM t")))
        reader.start()
        reader.join(timeout=2)
        assert got == [[{"n": 1}]]  # answered during the transaction, from the last commit
