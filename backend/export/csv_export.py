"""CSV: one row per sample, a header naming each channel with its unit, streamed chunk by chunk.

Written by Arrow's CSV writer (shortest round-trip decimal for every float); booleans as 0/1.
"""

from __future__ import annotations

from collections.abc import Iterator

import pyarrow as pa
import pyarrow.csv as pacsv

from backend.export.source import ChunkSink, ExportSource
from backend.sample_store import SAMPLE_FIELDS, UNITS


def header() -> list[str]:
    return [f"{name} [{UNITS[name]}]" if UNITS[name] else name for name in SAMPLE_FIELDS]


def stream_csv(source: ExportSource) -> Iterator[bytes]:
    names = header()
    overrun = SAMPLE_FIELDS.index("overrun")
    sink = ChunkSink()
    yield (",".join(names) + "\n").encode("utf-8")
    options = pacsv.WriteOptions(include_header=False, quoting_style="needed")
    for batch in source.batches():
        columns = list(batch.columns)
        columns[overrun] = columns[overrun].cast(pa.int8())
        pacsv.write_csv(pa.RecordBatch.from_arrays(columns, names=names), sink, write_options=options)
        yield sink.drain()
