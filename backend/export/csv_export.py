"""CSV: one row per sample, a header naming each channel with its unit, streamed chunk by chunk.

Written by Arrow's CSV writer straight from the stored batches (shortest round-trip decimal for every
float, formatted in C); booleans as 0/1. Float formatting is nearly all of the export's time, and Arrow
formats without the interpreter lock: consecutive tables of about `EXPORT_BATCH_ROWS` samples are
formatted by `FORMAT_THREADS` threads at once and streamed in order (memory: a few tables of about
13 MB each and their text).
"""

from __future__ import annotations

import io
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor

import pyarrow as pa
import pyarrow.csv as pacsv

from backend.export.source import ExportSource
from backend.sample_store import SAMPLE_FIELDS, SCHEMA, UNITS

_OVERRUN = SAMPLE_FIELDS.index("overrun")
FORMAT_THREADS = 2


def header() -> list[str]:
    return [f"{name} [{UNITS[name]}]" if UNITS[name] else name for name in SAMPLE_FIELDS]


def csv_schema() -> pa.Schema:
    """The stored schema with unit-bearing column names and the overrun flag as 0/1."""
    fields = [pa.field(name, f.type, nullable=False) for name, f in zip(header(), SCHEMA, strict=True)]
    fields[_OVERRUN] = fields[_OVERRUN].with_type(pa.int8())
    return pa.schema(fields)


_OPTIONS = pacsv.WriteOptions(include_header=False, quoting_style="needed", batch_size=8192)


def _format(table: pa.Table, sch: pa.Schema) -> bytes:
    columns = table.columns
    columns[_OVERRUN] = columns[_OVERRUN].cast(pa.int8())
    out = io.BytesIO()
    pacsv.write_csv(pa.Table.from_arrays(columns, schema=sch), out, write_options=_OPTIONS)
    return out.getvalue()


def stream_csv(source: ExportSource) -> Iterator[bytes]:
    sch = csv_schema()
    head = io.BytesIO()
    pacsv.write_csv(sch.empty_table(), head, write_options=pacsv.WriteOptions(quoting_style="needed"))
    yield head.getvalue()  # the header, before the first samples are read
    with ThreadPoolExecutor(max_workers=FORMAT_THREADS, thread_name_prefix="genu-csv") as pool:
        pending: deque[Future[bytes]] = deque()
        for table in source.tables():
            pending.append(pool.submit(_format, table, sch))
            if len(pending) > FORMAT_THREADS:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
