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
"""

from __future__ import annotations

import operator
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from controller.link.messages import TelemetrySample

SAMPLE_FIELDS = TelemetrySample.field_names()
TEXT_FIELDS = ("drive_state", "mode", "torque_controller", "gait_phase", "fault")

#: Unit of each channel (SI; EPOS velocities in rpm at the motor shaft).
UNITS: dict[str, str] = {
    "seq": "1", "t_s": "s", "unix_time_s": "s", "drive_state": "", "mode": "", "torque_controller": "",
    "gait_phase": "", "gait_progress": "1", "knee_angle_rad": "rad", "knee_velocity_rad_per_s": "rad/s",
    "reference_angle_rad": "rad", "reference_velocity_rad_per_s": "rad/s", "stiffness_nm_per_rad": "N m/rad",
    "damping_nm_s_per_rad": "N m s/rad", "desired_torque_nm": "N m", "measured_torque_nm": "N m",
    "deflection_rad": "rad", "motor_velocity_command_rpm": "rpm", "motor_velocity_rpm": "rpm",
    "current_a": "A", "period_us": "us", "compute_us": "us", "overrun": "1", "limit_flags": "1", "fault": "",
}  # fmt: skip
assert tuple(UNITS) == SAMPLE_FIELDS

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


def to_batch(samples: Sequence[TelemetrySample]) -> pa.RecordBatch:
    """Samples (in seq order) as one record batch; the transpose and conversions run in C."""
    columns = zip(*map(VALUES, samples), strict=True)
    return pa.RecordBatch.from_arrays(
        [pa.array(values, field.type) for values, field in zip(columns, SCHEMA, strict=True)], schema=SCHEMA
    )


def encode(batch: pa.RecordBatch) -> bytes:
    """8-byte little-endian raw size, then the zstd-compressed Arrow IPC record-batch message.

    The schema is not repeated in every block (it is `SCHEMA`, fixed by the migrations): a block of
    100 ms at 1 kHz is 100 samples, and a schema message per block would cost more than the data.
    """
    raw = batch.serialize()
    compressed: bytes = pa.compress(raw, codec="zstd", asbytes=True)
    return int(raw.size).to_bytes(8, "little") + compressed


def decode(payload: bytes) -> pa.RecordBatch:
    size = int.from_bytes(payload[:8], "little")
    raw = pa.decompress(payload[8:], decompressed_size=size, codec="zstd")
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
    """Write the samples as blocks inside the caller's transaction; returns how many were written."""
    rows = [(session_id, run[0].seq, run[-1].seq, len(run), encode(to_batch(run))) for run in runs(samples)]
    conn.executemany(
        "INSERT INTO sample_blocks (session_id, first_seq, last_seq, sample_count, payload)"
        " VALUES (?, ?, ?, ?, ?)",
        rows,
    )
    return sum(r[3] for r in rows)


def iter_batches(
    conn: sqlite3.Connection, session_id: int, lo: int | None = None, hi: int | None = None
) -> Iterator[pa.RecordBatch]:
    """Record batches in seq order, clipped to lo..hi when given."""
    low = -1 if lo is None else lo
    high = 2**63 - 1 if hi is None else hi
    cursor = conn.execute(
        "SELECT payload FROM sample_blocks WHERE session_id = ? AND last_seq >= ? AND first_seq <= ?"
        " ORDER BY first_seq",
        (session_id, low, high),
    )
    for (payload,) in cursor:
        batch = decode(payload)
        if lo is not None or hi is not None:
            seq = batch.column("seq")
            batch = batch.filter(pc.and_(pc.greater_equal(seq, low), pc.less_equal(seq, high)))
        if batch.num_rows:
            yield batch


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
