"""Parquet (pyarrow): one row group per chunk of samples, written into the response stream."""

from __future__ import annotations

from collections.abc import Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from backend.export.source import ChunkSink, ExportSource
from backend.sample_store import schema


def stream_parquet(source: ExportSource) -> Iterator[bytes]:
    sink = ChunkSink()
    sch = schema().with_metadata({"genu_session_id": str(source.session_id)})
    with pq.ParquetWriter(pa.PythonFile(sink, mode="w"), sch, compression="zstd") as writer:
        for batch in source.batches():
            writer.write_batch(batch)
            yield sink.drain()
    yield sink.drain()
