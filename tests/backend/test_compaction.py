"""The background merge of finished recordings (backend/compaction.py): it merges what it is given
and what a restart finds unmerged, while a concurrent reader sees every sample exactly once."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.compaction import Compactor
from backend.db import Store
from backend.sample_store import read_table
from tests.backend.test_chart_samples import MIGRATIONS, record


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    s = Store(tmp_path / "compaction.sqlite", MIGRATIONS)
    yield s
    s.close()


def _block_count(store: Store) -> int:
    row = store.query_one("SELECT COUNT(*) AS n FROM sample_blocks")
    assert row is not None
    return int(row["n"])


def test_a_submitted_session_is_merged_while_readers_see_every_sample(store: Store) -> None:
    made = record(store, [(0, 30_000)])
    expected = [m.seq for m in made]
    seen_wrong: list[int] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            conn = store.reader()
            try:
                got = read_table(conn, 1).column("seq").to_pylist()
            finally:
                conn.close()
            if got != expected:
                seen_wrong.append(len(got))

    thread = threading.Thread(target=reader)
    thread.start()
    compactor = Compactor(store)
    try:
        compactor.submit(1)
        assert compactor.wait_idle(60.0)
    finally:
        stop.set()
        thread.join()
        compactor.close()
    assert _block_count(store) == 4  # 300 blocks of 100 samples merged into blocks of 8100
    assert seen_wrong == []


def test_a_restart_requeues_finished_sessions_with_small_blocks(store: Store) -> None:
    record(store, [(0, 2_000)])
    compactor = Compactor(store)
    try:
        assert compactor.requeue_unmerged() == [1]
        assert compactor.wait_idle(30.0)
        assert compactor.requeue_unmerged() == []  # merged: one block left
    finally:
        compactor.close()
    assert _block_count(store) == 1


def test_running_sessions_are_left_alone(store: Store) -> None:
    record(store, [(0, 2_000)])
    with store.write() as db:
        db.execute("UPDATE sessions SET state = 'running' WHERE id = 1")
    compactor = Compactor(store)
    try:
        assert compactor.requeue_unmerged() == []
    finally:
        compactor.close()
    assert _block_count(store) == 20
