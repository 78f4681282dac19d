"""C3D (ezc3d): the loop's channels as analog signals at the loop rate, the knee angle as an angle point.

A C3D file holds at most 65535 frames (16-bit frame counts in the header and POINT:FRAMES; ezc3d
writes and reads no more), which is 65.5 s at 1 kHz. A longer session is exported as consecutive
parts of at most `MAX_FRAMES` frames each, named -part01, -part02, ...; each part carries its first
sequence number in GENU:FIRST_SEQ. One part is served as a .c3d file, several as a zip of parts.
ezc3d builds a file in memory before writing it, so memory is bounded by one part (about 60 MB).
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
from collections.abc import Iterator

import ezc3d
import numpy as np

from backend.export.source import ChunkSink, ExportSource
from backend.sample_store import SAMPLE_FIELDS, TEXT_FIELDS, UNITS

ANALOG_CHANNELS = tuple(n for n in SAMPLE_FIELDS if n not in TEXT_FIELDS and n not in {"seq", "unix_time_s"})
KNEE_POINT = "KneeAngles"
MAX_FRAMES = 65535
_READ_BYTES = 1 << 20


def part_count(sample_count: int) -> int:
    return max(1, math.ceil(sample_count / MAX_FRAMES))


def _parts(source: ExportSource) -> Iterator[tuple[int, np.ndarray]]:
    """(first seq, (channels, frames) float64) per part, filled chunk by chunk."""
    buffer = np.zeros((len(ANALOG_CHANNELS), MAX_FRAMES))
    filled = 0
    first_seq = 0
    for batch in source.batches():
        columns = [batch.column(n).to_numpy(zero_copy_only=False) for n in ANALOG_CHANNELS]
        seqs = batch.column("seq").to_numpy(zero_copy_only=False)
        start = 0
        while start < batch.num_rows:
            if filled == 0:
                first_seq = int(seqs[start])
            take = min(MAX_FRAMES - filled, batch.num_rows - start)
            for i, column in enumerate(columns):
                buffer[i, filled : filled + take] = column[start : start + take]
            filled += take
            start += take
            if filled == MAX_FRAMES:
                yield first_seq, buffer
                buffer = np.zeros_like(buffer)
                filled = 0
    if filled:
        yield first_seq, buffer[:, :filled]


def build_c3d(source: ExportSource, analogs: np.ndarray, first_seq: int, path: str) -> None:
    frames = analogs.shape[1]
    rate = source.loop_rate_hz()
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [KNEE_POINT]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["deg"]
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [rate]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = list(ANALOG_CHANNELS)
    c3d["parameters"]["ANALOG"]["UNITS"]["value"] = [UNITS[n] for n in ANALOG_CHANNELS]
    c3d.add_parameter("POINT", "ANGLES", [KNEE_POINT])
    c3d.add_parameter("POINT", "ANGLE_UNITS", ["deg"])
    subject = source.pseudonym if source.pseudonymised else str(source.patient["record_number"])
    c3d.add_parameter("SUBJECTS", "NAMES", [subject])
    c3d.add_parameter("GENU", "SESSION", [source.session_id])
    c3d.add_parameter("GENU", "FIRST_SEQ", [first_seq])
    points = np.zeros((4, 1, frames))
    # Knee flexion about the joint axis, in degrees (the C3D convention for angle points).
    points[0, 0, :] = analogs[ANALOG_CHANNELS.index("knee_angle_rad")] * (180.0 / math.pi)
    points[3, 0, :] = 1.0
    c3d["data"]["points"] = points
    c3d["data"]["analogs"] = analogs[np.newaxis, :, :]
    c3d.write(path)


def c3d_files(source: ExportSource) -> Iterator[tuple[str, str]]:
    """(member name, temporary path) per part, built one after the other; the caller streams each file
    before asking for the next, and the file is deleted when the caller moves on."""
    many = part_count(int(source.session["sample_count"] or 0)) > 1
    for number, (first_seq, analogs) in enumerate(_parts(source), start=1):
        handle, path = tempfile.mkstemp(suffix=".c3d", prefix="genu-export-")
        os.close(handle)
        try:
            build_c3d(source, analogs, first_seq, path)
            del analogs
            name = f"{source.file_stem()}-part{number:02d}.c3d" if many else f"{source.file_stem()}.c3d"
            yield name, path
        finally:
            os.unlink(path)


def _read(path: str) -> Iterator[bytes]:
    with open(path, "rb") as f:
        while block := f.read(_READ_BYTES):
            yield block


def stream_c3d(source: ExportSource) -> Iterator[bytes]:
    """One .c3d file, or a zip of parts when the session exceeds one file's 65535 frames."""
    if part_count(int(source.session["sample_count"] or 0)) == 1:
        for _, path in c3d_files(source):
            yield from _read(path)
        return
    sink = ChunkSink()
    with zipfile.ZipFile(sink, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, path in c3d_files(source):
            with archive.open(name, mode="w", force_zip64=True) as member:
                for block in _read(path):
                    member.write(block)
                    yield sink.drain()
    yield sink.drain()
