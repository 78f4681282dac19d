"""Export time and peak memory per format for one recorded session at 1 kHz.

`seconds` is the session's length (the registry runs 1800 s: a 30-minute session, 1.8 M samples).
Peak memory is the largest resident-set growth above the level before the export, sampled every
5 ms from /proc/self/statm (it sees numpy, pyarrow and ezc3d allocations alike).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from backend.db import Store
from backend.export.c3d_export import stream_c3d
from backend.export.csv_export import stream_csv
from backend.export.parquet_export import stream_parquet
from backend.export.pdf_export import stream_pdf
from backend.export.source import ExportSource
from backend.export.zip_export import stream_zip
from backend.metrics import compute_metrics
from backend.sample_store import compact, insert_blocks, summarise_overview
from backend.settings import BackendSettings
from bench.bench_recorder import _new_session, _samples

RATE_HZ = 1000.0
#: Samples per stored block in a live recording at 1 kHz (the recorder flushes every 100 ms).
BLOCK_SAMPLES = 100
_PAGE = os.sysconf("SC_PAGE_SIZE")
#: Targets for a 30-minute 1 kHz session.
ANCHORS = {"parquet": ("30 min at 1 kHz, target", 1.0), "csv": ("30 min at 1 kHz, target", 5.0)}
MEMORY_ANCHOR_MB = 500.0


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


def _record(store: Store, seconds: float) -> tuple[ExportSource, float]:
    """The session as the recorder stores it live: blocks of 100 samples (100 ms at 1 kHz); here many
    blocks share one transaction, to build a long session quickly. Then merged as at the end of every
    recording (`compact`, timed: the second value)."""
    session_id = _new_session(store)
    total = int(seconds * RATE_HZ)
    per_transaction = 10_000
    for first in range(0, total, per_transaction):
        samples = _samples(first, min(per_transaction, total - first))
        with store.write() as db:
            for i in range(0, len(samples), BLOCK_SAMPLES):
                insert_blocks(db.conn, session_id, samples[i : i + BLOCK_SAMPLES])
    with store.write() as db:
        db.execute(
            "UPDATE sessions SET state = 'stopped', started_at_unix_s = 1.8e9, first_seq = 0, last_seq = ?,"
            " sample_count = ?, recording_complete = 1 WHERE id = ?",
            [total - 1, total, session_id],
        )
    start = time.perf_counter()
    compact(store, session_id)
    with store.write() as db:
        summarise_overview(db, session_id)
    compact_s = time.perf_counter() - start
    session = store.query_one("SELECT * FROM sessions WHERE id = ?", (session_id,))
    assert session is not None
    patient = store.query_one("SELECT * FROM patients WHERE id = ?", (session["patient_id"],))
    assert patient is not None
    conn = store.reader()
    metrics = compute_metrics(conn, session_id)
    conn.close()
    source = ExportSource(
        store=store,
        session=session,
        patient=patient,
        schedule=None,
        events=[],
        metrics=metrics,
        pseudonymised=False,
        pseudonym="P-bench",
    )
    return source, compact_s


def _measure(
    write: Callable[[ExportSource], Iterator[bytes]], source: ExportSource
) -> tuple[float, float, int, int]:
    """(wall s, CPU s of this process, bytes out, peak memory growth). CPU time shows the export's own
    cost when the machine's cores are shared; the targets are wall-clock."""
    baseline = _rss_bytes()
    peak = baseline
    done = threading.Event()

    def sample() -> None:
        nonlocal peak
        while not done.is_set():
            peak = max(peak, _rss_bytes())
            done.wait(0.005)

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    size = 0
    start = time.perf_counter()
    cpu_start = time.process_time()
    for chunk in write(source):
        size += len(chunk)
    elapsed = time.perf_counter() - start
    cpu_s = time.process_time() - cpu_start
    done.set()
    watcher.join()
    return elapsed, cpu_s, size, max(peak, _rss_bytes()) - baseline


def run(seconds: float) -> list[dict[str, Any]]:
    figures: list[dict[str, Any]] = []
    writers: dict[str, Callable[[ExportSource], Iterator[bytes]]] = {
        "csv": stream_csv,
        "parquet": stream_parquet,
        "c3d": stream_c3d,
        "json": lambda s: iter([json.dumps(s.metadata()).encode()]),
        "pdf": stream_pdf,
        "zip": stream_zip,
    }
    with tempfile.TemporaryDirectory(prefix="genu-bench-export-") as tmp:
        store = Store(Path(tmp) / "export.sqlite", BackendSettings().migrations_dir)
        t0 = time.perf_counter()
        source, compact_s = _record(store, seconds)
        record_s = time.perf_counter() - t0 - compact_s
        n = int(source.session["sample_count"])
        condition = f"session of {seconds:g} s at 1 kHz ({n} samples, 25 channels)"
        for fmt, write in writers.items():
            elapsed, cpu_s, size, peak = _measure(write, source)
            anchor, anchor_value = ANCHORS.get(fmt, ("30 min at 1 kHz (no target)", float("nan")))
            # Targets are for 30 minutes; scale them to this session's length for comparison.
            scaled = anchor_value * seconds / 1800.0 if math.isfinite(anchor_value) else None
            figures += [
                {
                    "bench": "export",
                    "figure": f"{fmt}_export_s",
                    "value": elapsed,
                    "unit": "s",
                    "condition": f"{condition}, {size / 1e6:.1f} MB out",
                    "anchor": anchor,
                    "anchor_value": anchor_value if scaled is None else scaled,
                },
                {
                    "bench": "export",
                    "figure": f"{fmt}_export_cpu_s",
                    "value": cpu_s,
                    "unit": "s",
                    "condition": f"{condition}, CPU time of the exporting process (load"
                    f" {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)",
                    "anchor": anchor,
                    "anchor_value": anchor_value if scaled is None else scaled,
                },
                {
                    "bench": "export",
                    "figure": f"{fmt}_peak_memory_mb",
                    "value": peak / 1e6,
                    "unit": "MB",
                    "condition": condition,
                    "anchor": "30 min at 1 kHz, target",
                    "anchor_value": MEMORY_ANCHOR_MB,
                },
            ]
        figures.append(
            {
                "bench": "export",
                "figure": "compact_session_s",
                "value": compact_s,
                "unit": "s",
                "condition": f"{condition}: 100-sample blocks merged after the recording ends",
                "anchor": "background merge after a 30-minute session's stop (no target)",
                "anchor_value": float("nan"),
            }
        )
        figures.append(
            {
                "bench": "export",
                "figure": "record_session_s",
                "value": record_s,
                "unit": "s",
                "condition": condition,
                "anchor": "ingest at 20000 samples/s",
                "anchor_value": n / 20000.0,
            }
        )
        store.close()
    return figures
