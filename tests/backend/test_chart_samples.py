"""Chart samples: windows found through the block index, min/max overview of long windows, merging
of a finished recording's blocks, and the overview of sessions recorded before schema version 5."""

from __future__ import annotations

import dataclasses
import random
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.chart_samples import RAW_SPAN_MAX, chart_samples
from backend.db import Store, connect, migrate
from backend.recorder import recover_interrupted
from backend.sample_store import (
    backfill_overview,
    compact,
    decode,
    insert_blocks,
    read_table,
    summarise_overview,
    to_samples,
)
from backend.settings import BackendSettings
from controller.errors import ConfigurationError
from controller.link.messages import TelemetrySample
from tests.backend.conftest import FakeController

MIGRATIONS = BackendSettings().migrations_dir
SPIKE_SEQ = 12_345
SPIKE_NM = 55.0


def samples(first: int, count: int) -> list[TelemetrySample]:
    """Walking samples at 1 kHz with noise and one torque spike at SPIKE_SEQ."""
    maker = FakeController(rate_hz=1000.0)
    rng = random.Random(first)
    out = []
    for seq in range(first, first + count):
        s = maker.make_sample(seq)
        torque = SPIKE_NM if seq == SPIKE_SEQ else s.measured_torque_nm + rng.gauss(0.0, 0.2)
        out.append(dataclasses.replace(s, measured_torque_nm=torque))
    return out


def new_session(db: object) -> int:
    conn = db.conn  # type: ignore[attr-defined]
    conn.execute(
        "INSERT INTO accounts (username, display_name, role, password_hash, created_at_unix_s)"
        " VALUES ('c', 'C', 'clinician', 'x', 0)"
    )
    conn.execute(
        "INSERT INTO patients (record_number, first_name, last_name, birth_date, sex, body_mass_kg,"
        " height_m, treated_side, knee_min_deg, knee_max_deg, torque_limit_nm, created_by,"
        " created_at_unix_s, updated_at_unix_s) VALUES ('R1', 'A', 'B', '1970-01-01', 'male', 70, 1.7,"
        " 'left', 0, 60, 5, 1, 0, 0)"
    )
    conn.execute(
        "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial, state,"
        " created_by, created_at_unix_s) VALUES (1, 'transparent', 'hinf', 'simulated', '', 'stopped', 1, 0)"
    )
    return 1


def record(store: Store, ranges: list[tuple[int, int]], block: int = 100) -> list[TelemetrySample]:
    """Store the samples of each (first, count) range in blocks of `block` samples, as live."""
    made: list[TelemetrySample] = []
    with store.write() as db:
        session = new_session(db)
        for first, count in ranges:
            run = samples(first, count)
            made += run
            for i in range(0, len(run), block):
                insert_blocks(db.conn, session, run[i : i + block])
    return made


@pytest.fixture
def store(tmp_path: Path):
    s = Store(tmp_path / "chart.sqlite", MIGRATIONS)
    yield s
    s.close()


@pytest.mark.parametrize(("finished", "max_points"), [(False, 400), (True, 400), (True, 60)])
def test_long_window_is_min_max_per_bucket_and_keeps_the_peak(
    store: Store, finished: bool, max_points: int
) -> None:
    made = record(store, [(0, 60_000)])
    if finished:  # level-1 rows (1000 seqs each) serve buckets of 1000 samples and more
        with store.write() as db:
            summarise_overview(db, 1)
        assert store.query_one("SELECT COUNT(*) AS n FROM sample_overview WHERE level = 1") == {"n": 60}
    conn = store.reader()
    out = chart_samples(conn, 1, 0, 59_999, max_points)
    conn.close()
    assert out.min_max and max_points * 3 // 4 <= len(out.samples) <= max_points
    seqs = [p.seq for p in out.samples]
    assert seqs == sorted(seqs) and seqs[0] == 0 and seqs[-1] == 59_999
    torque = np.array([s.measured_torque_nm for s in made])
    shown = np.array([p.measured_torque_nm for p in out.samples])
    # A stride of 150 would most likely step over the one-sample spike; min/max keeps it.
    assert shown.max() == SPIKE_NM and shown.min() == torque.min()
    # Each pair of points is its bucket's exact range.
    for low, high in zip(out.samples[::2], out.samples[1::2], strict=True):
        window = torque[low.seq : high.seq + 1]
        assert (low.measured_torque_nm, high.measured_torque_nm) == (window.min(), window.max())
        angles = np.degrees([s.knee_angle_rad for s in made[low.seq : high.seq + 1]])
        assert low.knee_angle_deg == pytest.approx(angles.min()) and high.knee_angle_deg == pytest.approx(
            angles.max()
        )


def test_short_window_is_every_stride_th_sample(store: Store) -> None:
    made = record(store, [(0, 60_000)])
    conn = store.reader()
    out = chart_samples(conn, 1, 30_050, 30_050 + RAW_SPAN_MAX - 1, 1000)
    conn.close()
    assert not out.min_max and out.stride == RAW_SPAN_MAX // 1000
    assert [p.seq for p in out.samples] == list(range(30_050, 30_050 + RAW_SPAN_MAX, out.stride))
    assert out.samples[3].measured_torque_nm == made[out.samples[3].seq].measured_torque_nm


@settings(max_examples=20, deadline=None)
@given(
    layout=st.lists(st.tuples(st.integers(0, 40), st.integers(1, 250)), min_size=1, max_size=6),
    block=st.integers(1, 120),
    lo=st.integers(-5, 1500),
    length=st.integers(0, 900),
    merge=st.booleans(),
)
def test_window_reads_exactly_its_samples_across_gaps_and_merges(
    tmp_path_factory: pytest.TempPathFactory,
    layout: list[tuple[int, int]],
    block: int,
    lo: int,
    length: int,
    merge: bool,
) -> None:
    ranges, first = [], 0
    for gap, count in layout:
        first += gap
        ranges.append((first, count))
        first += count
    s = Store(tmp_path_factory.mktemp("w") / "w.sqlite", MIGRATIONS)
    try:
        made = record(s, ranges, block)
        if merge:
            compact(s, 1, target=300)
        conn = s.reader()
        got = read_table(conn, 1, lo, lo + length).column("seq").to_pylist()
        conn.close()
        assert got == [m.seq for m in made if lo <= m.seq <= lo + length]
    finally:
        s.close()


def test_compaction_merges_runs_keeps_every_sample_and_stops_at_gaps(store: Store) -> None:
    made = record(store, [(0, 20_000), (20_500, 300)])
    conn = store.reader()
    before = to_samples(read_table(conn, 1))
    merged = compact(store, 1)
    blocks = conn.execute(
        "SELECT first_seq, last_seq, sample_count FROM sample_blocks ORDER BY first_seq"
    ).fetchall()
    after = to_samples(read_table(conn, 1))
    payloads = [r[0] for r in conn.execute("SELECT payload FROM sample_blocks")]
    conn.close()
    assert before == after == made
    assert merged == 203 - len(blocks)
    assert blocks == [
        (0, 8099, 8100),  # 81 live blocks: an 82nd would exceed COMPACT_BLOCK_SAMPLES
        (8100, 16199, 8100),
        (16200, 19999, 3800),
        (20500, 20799, 300),
    ]
    assert all(p[8:12] == b"\x04\x22\x4d\x18" for p in payloads)  # LZ4 frames
    assert compact(store, 1) == 0  # nothing left to merge


def test_unknown_payload_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="unknown compression"):
        decode(b"\x10\x00\x00\x00\x00\x00\x00\x00nope")


def test_sessions_from_schema_version_4_get_their_overview(tmp_path: Path) -> None:
    path = tmp_path / "v4.sqlite"
    db = connect(path)
    assert migrate(db, MIGRATIONS, up_to=4) == 4
    new_session(db)
    run = samples(0, 30_000)
    payload_rows = []
    from backend.sample_store import encode, to_batch

    for i in range(0, len(run), 100):
        part = run[i : i + 100]
        payload_rows.append((1, part[0].seq, part[-1].seq, len(part), encode(to_batch(part))))
    with db.conn:
        db.conn.executemany("INSERT INTO sample_blocks VALUES (?, ?, ?, ?, ?)", payload_rows)
    db.close()

    old = Store(path, MIGRATIONS)
    assert old.query_one("SELECT COUNT(*) AS n FROM sample_overview") == {"n": 0}
    recover_interrupted(old, 0.0)
    assert backfill_overview(old) == []  # already done
    conn = old.reader()
    backfilled = chart_samples(conn, 1, 0, 29_999, 200)
    conn.close()
    old.close()

    fresh = Store(tmp_path / "v5.sqlite", MIGRATIONS)
    record(fresh, [(0, 30_000)])
    conn = fresh.reader()
    assert backfilled == chart_samples(conn, 1, 0, 29_999, 200)
    conn.close()
    fresh.close()
    assert sqlite3.connect(path).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_stopping_a_session_merges_its_blocks_and_summarises_its_overview(env) -> None:
    from backend.context import Role
    from tests.backend.test_sessions_recorder import start_session

    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    made = []
    for _ in range(6):  # six recorder transactions, six blocks
        made += env.controller.produce(1000)
        env.pump()
        env.svc.recorder.flush()
    store = env.svc.store
    before = store.query_one("SELECT COUNT(*) AS n FROM sample_blocks WHERE session_id = ?", (sid,))
    assert before is not None and before["n"] >= 6
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    # The merge runs after the reply (backend/compaction.py).
    assert env.svc.compactor is not None and env.svc.compactor.wait_idle(30.0)
    blocks = store.query_all("SELECT first_seq, sample_count FROM sample_blocks WHERE session_id = ?", (sid,))
    assert [(b["first_seq"], b["sample_count"]) for b in blocks] == [(made[0].seq, len(made))]
    level1 = store.query_one(
        "SELECT COUNT(*) AS n FROM sample_overview WHERE session_id = ? AND level = 1", (sid,)
    )
    assert level1 == {"n": 6}
    chart = client.get(f"/api/sessions/{sid}/samples", params={"max_points": 1000}).json()
    assert chart["min_max"] and chart["samples"][0]["seq"] == made[0].seq
    assert client.get(f"/api/sessions/{sid}/metrics").json()["sample_count"] == len(made)
