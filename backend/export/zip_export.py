"""A zip of every format, written into the response stream (zipfile handles unseekable output).

Parquet and PDF are already compressed and go in stored; CSV, C3D and JSON are deflated at level 1
(most of the size gain of higher levels at a fraction of their time on hundreds of MB of CSV).
"""

from __future__ import annotations

import time
import zipfile
from collections.abc import Callable, Iterator

from backend.export.c3d_export import c3d_files
from backend.export.source import ChunkSink, ExportSource

_FAST_DEFLATE = 1


def _member(name: str, compress: bool) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=time.gmtime()[:6])
    info.compress_type = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    # A ZipInfo does not inherit the archive's level; the attribute is `_compresslevel` up to
    # Python 3.12 (`compress_level` from 3.13).
    setattr(info, "_compresslevel", _FAST_DEFLATE)  # noqa: B010
    return info


def stream_zip(source: ExportSource) -> Iterator[bytes]:
    from backend.export.router import ExportFormat, writers

    parts: dict[ExportFormat, Callable[[ExportSource], Iterator[bytes]]] = writers()
    sink = ChunkSink()
    stem = source.file_stem()
    with zipfile.ZipFile(
        sink, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=_FAST_DEFLATE, allowZip64=True
    ) as archive:
        for fmt, write in parts.items():
            if fmt is ExportFormat.ZIP:
                continue
            if fmt is ExportFormat.C3D:
                if source.session["sample_count"]:  # C3D cannot hold zero frames
                    for name, path in c3d_files(source):
                        with (
                            archive.open(
                                _member(f"{stem}/{name}", True), mode="w", force_zip64=True
                            ) as member,
                            open(path, "rb") as f,
                        ):
                            while block := f.read(1 << 20):
                                member.write(block)
                                yield sink.drain()
                continue
            compress = fmt not in (ExportFormat.PARQUET, ExportFormat.PDF)
            with archive.open(
                _member(f"{stem}/{stem}.{fmt.value}", compress), mode="w", force_zip64=True
            ) as member:
                for chunk in write(source):
                    member.write(chunk)
                    yield sink.drain()
    yield sink.drain()
