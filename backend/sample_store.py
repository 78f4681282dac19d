"""How telemetry samples are stored: blocks of consecutive samples, columnar, in SQLite.

Table `sample_blocks` (WITHOUT ROWID, keyed (session_id, first_seq)) holds one row per run of
consecutive sequence numbers written in one recorder transaction (normally 100 ms of samples; a
replayed gap is a small block of its own). The payload is one Arrow record batch with every
`TelemetrySample` channel, zstd-compressed (see `encode`).

Why blocks and not a row per sample: a 30-minute session at 1 kHz is 1.8 M samples; read back row
by row through sqlite3 it costs about 1 us per value (45 M values: tens of seconds per export or
metrics pass), whereas blocks decode in C at memory speed. Storage is about the same (measured
129 B per sample with 100-sample blocks of noisy walking data, 137 B with a row per sample).
Blocks never overlap (the recorder stores each sequence number once), so blocks in first_seq order
are samples in seq order.

When a recording ends, `compact` merges its runs of small blocks into blocks of up to
`COMPACT_BLOCK_SAMPLES` samples, LZ4-compressed: decoding costs about 100 us per block whatever its
size, so 18 000 blocks of a 30-minute session took seconds to read back for an export, 220 merged
blocks take a fraction of that, and LZ4 decodes about twice as fast as zstd (at 25 % more bytes per
sample). Each merge is one transaction: a crash leaves either the small blocks or the merged one.

Every block written also writes its row of `sample_overview` (min and max of each chart channel,
`overview_row`): a chart of a whole session reads those rows (backend/chart_samples.py).
"""

from __future__ import annotations

import math
import operator
import sqlite3
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from controller.contract.errors import ConfigurationError
from controller.contract.messages import TELEMETRY_UNITS, TelemetrySample

SAMPLE_FIELDS = TelemetrySample.field_names()
TEXT_FIELDS = ("drive_state", "mode", "torque_controller", "gait_phase", "fault")

#: Unit of each channel (the contract: controller/contract/messages.py).
UNITS = TELEMETRY_UNITS

_TYPES = {"seq": pa.int64(), "limit_flags": pa.int64(), "overrun": pa.bool_()}
#: The sample's values in field order. `TelemetrySample.to_row` (dataclasses.astuple) deep-copies every
#: field and costs about 50 times more; this is the recorder's hot path.
VALUES = operator.attrgetter(*SAMPLE_FIELDS)


def schema() -> pa.Schema:
    """Arrow schema of the samples, each field carrying its unit."""
    return pa.schema(
        [
            pa.field(
                name,
                pa.string() if name in TEXT_FIELDS else _TYPES.get(name, pa.float64()),
                nullable=False,
                metadata={"unit": UNITS[name]},
            )
            for name in SAMPLE_FIELDS
        ]
    )


SCHEMA = schema()


#: Samples per block after `compact` (8 s at 1 kHz, about 2 MB decoded): large enough that decoding
#: costs per sample, not per block; small enough that a zoomed chart window decodes little around it.
COMPACT_BLOCK_SAMPLES = 8192
COMPACT_CODEC = "lz4"

#: Chart channels summarised in `sample_overview`, with the (min, max) column of each.
OVERVIEW_CHANNELS: dict[str, tuple[str, str]] = {
    "knee_angle_rad": ("knee_angle_min_rad", "knee_angle_max_rad"),
    "reference_angle_rad": ("reference_angle_min_rad", "reference_angle_max_rad"),
    "desired_torque_nm": ("desired_torque_min_nm", "desired_torque_max_nm"),
    "measured_torque_nm": ("measured_torque_min_nm", "measured_torque_max_nm"),
    "stiffness_nm_per_rad": ("stiffness_min_nm_per_rad", "stiffness_max_nm_per_rad"),
    "damping_nm_s_per_rad": ("damping_min_nm_s_per_rad", "damping_max_nm_s_per_rad"),
    "gait_progress": ("gait_progress_min", "gait_progress_max"),
}
_OVERVIEW_INDEX = tuple(SAMPLE_FIELDS.index(name) for name in OVERVIEW_CHANNELS)
_OVERVIEW_COLUMNS = (
    "session_id", "level", "first_seq", "last_seq", "first_t_s", "last_t_s",
    *(c for pair in OVERVIEW_CHANNELS.values() for c in pair),
    "gait_phase", "drive_state", "fault",
)  # fmt: skip
_INSERT_OVERVIEW = (
    f"INSERT INTO sample_overview ({', '.join(_OVERVIEW_COLUMNS)})"
    f" VALUES ({', '.join('?' for _ in _OVERVIEW_COLUMNS)})"
)
_SEQ, _T = SAMPLE_FIELDS.index("seq"), SAMPLE_FIELDS.index("t_s")
_PHASE, _STATE, _FAULT = (SAMPLE_FIELDS.index(n) for n in ("gait_phase", "drive_state", "fault"))
#: First bytes of a compressed payload (after its 8-byte size): the frame magic of each codec.
_MAGIC = {b"\x28\xb5\x2f\xfd": "zstd", b"\x04\x22\x4d\x18": "lz4"}


def _columns(samples: Sequence[TelemetrySample]) -> list[tuple[Any, ...]]:
    return list(zip(*map(VALUES, samples), strict=True))


def to_batch(samples: Sequence[TelemetrySample]) -> pa.RecordBatch:
    """Samples (in seq order) as one record batch; the transpose and conversions run in C."""
    return _batch(_columns(samples))


def _batch(columns: Sequence[tuple[Any, ...]]) -> pa.RecordBatch:
    return pa.RecordBatch.from_arrays(
        [pa.array(values, field.type) for values, field in zip(columns, SCHEMA, strict=True)], schema=SCHEMA
    )


def _finite_extremes(values: tuple[float, ...]) -> tuple[float | None, float | None]:
    """(min, max) ignoring NaN (None when every value is NaN). Python's min skips a NaN unless it
    comes first, so the filtered pass runs only then."""
    lo, hi = min(values), max(values)
    if math.isnan(lo) or math.isnan(hi):
        finite = [v for v in values if not math.isnan(v)]
        return (min(finite), max(finite)) if finite else (None, None)
    return lo, hi


def overview_row(session_id: int, columns: Sequence[tuple[Any, ...]]) -> tuple[Any, ...]:
    """The `sample_overview` row of one block (its channels as columns, in `SAMPLE_FIELDS` order)."""
    extremes = [e for i in _OVERVIEW_INDEX for e in _finite_extremes(columns[i])]
    fault = next((f for f in reversed(columns[_FAULT]) if f), "")
    seqs, times = columns[_SEQ], columns[_T]
    return (
        session_id, 0, seqs[0], seqs[-1], times[0], times[-1], *extremes,
        columns[_PHASE][-1], columns[_STATE][-1], fault,
    )  # fmt: skip


def encode(batch: pa.RecordBatch, codec: str = "zstd") -> bytes:
    """8-byte little-endian raw size, then the compressed Arrow IPC record-batch message.

    The schema is not repeated in every block (it is `SCHEMA`, fixed by the migrations): a block of
    100 ms at 1 kHz is 100 samples, and a schema message per block would cost more than the data.
    The codec (zstd for live blocks, LZ4 for merged ones) is told by its frame magic.
    """
    raw = batch.serialize()
    compressed: bytes = pa.compress(raw, codec=codec, asbytes=True)
    return int(raw.size).to_bytes(8, "little") + compressed


def decode(payload: bytes) -> pa.RecordBatch:
    size = int.from_bytes(payload[:8], "little")
    codec = _MAGIC.get(bytes(payload[8:12]))
    if codec is None:
        raise ConfigurationError(f"sample block payload: unknown compression (magic {payload[8:12].hex()})")
    raw = pa.decompress(memoryview(payload)[8:], decompressed_size=size, codec=codec)
    return pa.ipc.read_record_batch(raw, SCHEMA)


def rechunk(batches: Iterable[pa.RecordBatch], rows: int) -> Iterator[pa.RecordBatch]:
    """Consecutive batches merged into batches of at least `rows` (the last may be shorter)."""
    pending: list[pa.RecordBatch] = []
    count = 0
    for batch in batches:
        pending.append(batch)
        count += batch.num_rows
        if count >= rows:
            yield pa.Table.from_batches(pending, schema=SCHEMA).combine_chunks().to_batches()[0]
            pending, count = [], 0
    if pending:
        yield pa.Table.from_batches(pending, schema=SCHEMA).combine_chunks().to_batches()[0]


def runs(samples: Sequence[TelemetrySample]) -> Iterator[list[TelemetrySample]]:
    """Sorted, de-duplicated samples split into runs of consecutive sequence numbers."""
    ordered = sorted(samples, key=operator.attrgetter("seq"))
    run: list[TelemetrySample] = []
    for sample in ordered:
        if run and sample.seq == run[-1].seq:
            continue
        if run and sample.seq != run[-1].seq + 1:
            yield run
            run = []
        run.append(sample)
    if run:
        yield run


def insert_blocks(conn: Any, session_id: int, samples: Sequence[TelemetrySample]) -> int:
    """Write the samples as blocks, with their overview rows, inside the caller's transaction;
    returns how many samples were written."""
    blocks, overview = [], []
    for run in runs(samples):
        columns = _columns(run)
        blocks.append((session_id, run[0].seq, run[-1].seq, len(run), encode(_batch(columns))))
        overview.append(overview_row(session_id, columns))
    conn.executemany(
        "INSERT INTO sample_blocks (session_id, first_seq, last_seq, sample_count, payload)"
        " VALUES (?, ?, ?, ?, ?)",
        blocks,
    )
    conn.executemany(_INSERT_OVERVIEW, overview)
    return sum(b[3] for b in blocks)


_LOWEST, _HIGHEST = -(2**63), 2**63 - 1


def iter_batches(
    conn: sqlite3.Connection, session_id: int, lo: int | None = None, hi: int | None = None
) -> Iterator[pa.RecordBatch]:
    """Record batches in seq order, clipped to lo..hi when given.

    The window's blocks are found by the primary key alone: from the last block starting at or
    before `lo` up to the last starting at or before `hi` (a condition on last_seq would scan every
    earlier block of the session).
    """
    low = _LOWEST if lo is None else lo
    high = _HIGHEST if hi is None else hi
    cursor = conn.execute(
        "SELECT first_seq, last_seq, payload FROM sample_blocks WHERE session_id = ?1 AND first_seq >="
        " COALESCE((SELECT MAX(first_seq) FROM sample_blocks WHERE session_id = ?1 AND first_seq <= ?2), ?2)"
        " AND first_seq <= ?3 ORDER BY first_seq",
        (session_id, low, high),
    )
    for first, last, payload in cursor:
        if last < low:
            continue  # the block before a gap that holds `lo`
        batch = decode(payload)
        if first < low or last > high:
            seq = batch.column("seq")
            batch = batch.filter(pc.and_(pc.greater_equal(seq, low), pc.less_equal(seq, high)))
        if batch.num_rows:
            yield batch


def _merge_groups(index: Sequence[tuple[int, int, int]], target: int) -> list[list[int]]:
    """First seqs of consecutive small blocks to merge, each group at most `target` samples."""
    groups: list[list[int]] = []
    group: list[int] = []
    count = 0
    previous_last: int | None = None
    for first, last, n in index:
        contiguous = previous_last is not None and first == previous_last + 1
        if group and (not contiguous or count + n > target):
            groups.append(group)
            group, count = [], 0
        previous_last = last
        if n >= target:
            continue
        group.append(first)
        count += n
    groups.append(group)
    return [g for g in groups if len(g) > 1]


#: Merged blocks per compaction transaction (about 64 k samples, 15 MB): a commit's fsync costs tens
#: of milliseconds on a busy disk, so one per merged block made a 30-minute session's merge take longer
#: than its export; larger transactions would hold the write lock (and the recorder) longer.
_MERGES_PER_TRANSACTION = 8


def compact(
    store: Any,
    session_id: int,
    target: int = COMPACT_BLOCK_SAMPLES,
    should_stop: Callable[[], bool] = lambda: False,
) -> int:
    """Merge a finished recording's runs of small blocks into blocks of up to `target` samples;
    returns how many blocks there were less; `should_stop` ends it between transactions. Each
    transaction swaps a few merged blocks for their small ones, so a crash leaves one or the other.
    The recorder must no longer write this session; a merge re-checks its blocks under the write
    lock and leaves them alone if they changed."""
    conn: sqlite3.Connection = store.reader()
    merged = 0
    try:
        index = conn.execute(
            "SELECT first_seq, last_seq, sample_count FROM sample_blocks WHERE session_id = ?"
            " ORDER BY first_seq",
            (session_id,),
        ).fetchall()
        groups = _merge_groups(index, target)
        for start in range(0, len(groups), _MERGES_PER_TRANSACTION):
            if should_stop():
                break  # the rest is merged after the next start (backend.compaction)
            # Decoded and encoded outside the write lock; only the swap holds it.
            ready = []
            for group in groups[start : start + _MERGES_PER_TRANSACTION]:
                rows = conn.execute(
                    "SELECT first_seq, payload FROM sample_blocks WHERE session_id = ? AND first_seq"
                    " BETWEEN ? AND ? ORDER BY first_seq",
                    (session_id, group[0], group[-1]),
                ).fetchall()
                if [r[0] for r in rows] != group:
                    continue
                batch = pa.concat_batches([decode(r[1]) for r in rows])
                last = int(batch.column("seq")[-1].as_py())
                ready.append((group, last, batch.num_rows, encode(batch, COMPACT_CODEC)))
            with store.write() as db:
                for group, last, count, payload in ready:
                    now = db.execute(
                        "SELECT first_seq FROM sample_blocks WHERE session_id = ? AND first_seq"
                        " BETWEEN ? AND ? ORDER BY first_seq",
                        [session_id, group[0], last],
                    ).fetchall()
                    if [r[0] for r in now] != group:
                        continue
                    db.execute(
                        "DELETE FROM sample_blocks WHERE session_id = ? AND first_seq BETWEEN ? AND ?",
                        [session_id, group[0], last],
                    )
                    db.execute(
                        "INSERT INTO sample_blocks (session_id, first_seq, last_seq, sample_count, payload)"
                        " VALUES (?, ?, ?, ?, ?)",
                        [session_id, group[0], last, count, payload],
                    )
                    merged += len(group) - 1
    finally:
        conn.close()
    return merged


#: Sequence numbers per level-1 overview row.
OVERVIEW_LEVEL1_SEQS = 1000
_MINS = [pair[0] for pair in OVERVIEW_CHANNELS.values()]
_MAXS = [pair[1] for pair in OVERVIEW_CHANNELS.values()]
_LEVEL1_SQL = f"""
WITH rows AS (
    SELECT first_seq / {OVERVIEW_LEVEL1_SEQS} AS part, MIN(first_seq) AS first_seq,
        MAX(first_seq) AS last_row, MAX(last_seq) AS last_seq, MIN(first_t_s) AS first_t_s,
        MAX(last_t_s) AS last_t_s,
        {", ".join(f"MIN({a}) AS {a}, MAX({b}) AS {b}" for a, b in zip(_MINS, _MAXS, strict=True))},
        MAX(fault) AS fault
    FROM sample_overview WHERE session_id = :session AND level = 0 GROUP BY part
)
INSERT INTO sample_overview
SELECT :session, 1, rows.first_seq, rows.last_seq, rows.first_t_s, rows.last_t_s,
    {", ".join(f"rows.{a}, rows.{b}" for a, b in zip(_MINS, _MAXS, strict=True))},
    o.gait_phase, o.drive_state, rows.fault
FROM rows JOIN sample_overview o ON o.session_id = :session AND o.level = 0 AND o.first_seq = rows.last_row
"""


def summarise_overview(db: Any, session_id: int) -> None:
    """Level-1 overview rows of a finished recording, from its level-0 rows (inside the caller's
    transaction). A level-1 row's fault is the greatest of its blocks' faults (any, when one had)."""
    db.execute("DELETE FROM sample_overview WHERE session_id = ? AND level = 1", [session_id])
    db.execute(_LEVEL1_SQL, {"session": session_id})


def backfill_overview(store: Any) -> list[int]:
    """Overview rows for sessions recorded before `sample_overview` existed (schema version 4 and
    older); returns the sessions filled. One transaction per session."""
    conn: sqlite3.Connection = store.reader()
    filled = []
    try:
        missing = [
            int(r[0])
            for r in conn.execute(
                "SELECT DISTINCT b.session_id FROM sample_blocks b WHERE NOT EXISTS (SELECT 1 FROM"
                " sample_overview o WHERE o.session_id = b.session_id)"
            )
        ]
        for session_id in missing:
            rows = [
                overview_row(session_id, [tuple(c.to_pylist()) for c in batch.columns])
                for batch in iter_batches(conn, session_id)
            ]
            with store.write() as db:
                db.conn.executemany(_INSERT_OVERVIEW, rows)
                summarise_overview(db, session_id)
            filled.append(session_id)
    finally:
        conn.close()
    return filled


def read_table(
    conn: sqlite3.Connection, session_id: int, lo: int | None = None, hi: int | None = None
) -> pa.Table:
    return pa.Table.from_batches(list(iter_batches(conn, session_id, lo, hi)), schema=SCHEMA)


def to_samples(table: pa.Table | pa.RecordBatch) -> list[TelemetrySample]:
    return [TelemetrySample(**row) for row in table.to_pylist()]


def stats(conn: Any, session_id: int) -> tuple[int | None, int | None, int]:
    """(first seq, last seq, sample count) stored for a session."""
    row = conn.execute(
        "SELECT MIN(first_seq), MAX(last_seq), COALESCE(SUM(sample_count), 0) FROM sample_blocks"
        " WHERE session_id = ?",
        (session_id,),
    ).fetchone()
    return row[0], row[1], int(row[2])
