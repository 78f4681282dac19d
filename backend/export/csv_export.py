"""CSV: one row per sample, a header naming each channel with its unit, streamed chunk by chunk.

Written by Arrow's `CSVWriter` straight from the stored batches (shortest round-trip decimal for every
float, formatted in C); booleans as 0/1. Float formatting is nearly all of the export's time.
"""

from __future__ import annotations

from collections.abc import Iterator

import pyarrow as pa
import pyarrow.csv as pacsv

from backend.export.source import ChunkSink, ExportSource
from backend.sample_store import SAMPLE_FIELDS, SCHEMA, UNITS

_OVERRUN = SAMPLE_FIELDS.index("overrun")


def header() -> list[str]:
    return [f"{name} [{UNITS[name]}]" if UNITS[name] else name for name in SAMPLE_FIELDS]


def csv_schema() -> pa.Schema:
    """The stored schema with unit-bearing column names and the overrun flag as 0/1."""
    fields = [pa.field(name, f.type, nullable=False) for name, f in zip(header(), SCHEMA, strict=True)]
    fields[_OVERRUN] = fields[_OVERRUN].with_type(pa.int8())
    return pa.schema(fields)


def stream_csv(source: ExportSource) -> Iterator[bytes]:
    sink = ChunkSink()
    sch = csv_schema()
    options = pacsv.WriteOptions(include_header=True, quoting_style="needed", batch_size=8192)
    with pacsv.CSVWriter(sink, sch, write_options=options) as writer:
        yield sink.drain()  # the header, before the first samples are read
        # Contiguous batches: the writer's cost per chunk makes the stored 100-sample blocks twice as slow.
        for batch in source.batches():
            columns = batch.columns
            columns[_OVERRUN] = columns[_OVERRUN].cast(pa.int8())
            writer.write_batch(pa.RecordBatch.from_arrays(columns, schema=sch))
            yield sink.drain()
    yield sink.drain()
