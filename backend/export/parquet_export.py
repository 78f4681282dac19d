"""Parquet (pyarrow): one row group per `EXPORT_BATCH_ROWS` samples, written into the response stream.

The stored Arrow batches go to `ParquetWriter` as they are decoded and merged into contiguous batches
(no value passes through Python; writing the 100-sample blocks as chunks costs more than merging).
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
        for batch in source.batches():
            writer.write_batch(batch)  # one row group per batch of EXPORT_BATCH_ROWS samples
            yield sink.drain()
    yield sink.drain()
