"""Parquet (pyarrow): one row group per `EXPORT_BATCH_ROWS` samples, written into the response stream.

The stored Arrow batches go to `ParquetWriter` as they are decoded, a row group's worth at a time as
the chunks of one table (no value passes through Python, nothing is copied before the writer; a
finished recording's blocks are 8192 samples, see sample_store.compact).
Dictionary encoding is asked for the text channels only: on noisy float channels the writer would
build a dictionary, find it useless and fall back, which cost about 3/4 of the export time (measured
with `genu bench export`). LZ4 keeps the writer well ahead of zstd at a slightly larger file.
"""

from __future__ import annotations

from collections.abc import Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from backend.export.source import ChunkSink, ExportSource
from backend.sample_store import TEXT_FIELDS, schema

COMPRESSION = "lz4"


def stream_parquet(source: ExportSource) -> Iterator[bytes]:
    sink = ChunkSink()
    sch = schema().with_metadata({"genu_session_id": str(source.session_id)})
    with pq.ParquetWriter(
        pa.PythonFile(sink, mode="w"),
        sch,
        compression=COMPRESSION,
        use_dictionary=list(TEXT_FIELDS),
        write_statistics=["seq", "t_s", "unix_time_s"],
    ) as writer:
        for table in source.tables():
            # One row group per table of about EXPORT_BATCH_ROWS samples, its stored blocks as chunks.
            writer.write_table(table, row_group_size=table.num_rows)
            yield sink.drain()
    yield sink.drain()
