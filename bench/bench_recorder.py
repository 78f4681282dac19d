"""Recorder throughput, storage cost and API latency while recording.

Figures:
- ingest_samples_per_s: samples one recorder stores per second (batched executemany transactions,
  synchronous=FULL, WAL) when fed as fast as it takes them; anchor 20 streams at 1 kHz = 20000/s.
- storage_bytes_per_sample: database file growth per stored sample.
- api_p99_latency_ms: p99 of GET requests from 4 concurrent clients to a real uvicorn server on
  loopback while the recorder ingests a paced 1 kHz stream.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import random
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from backend.accounts import create_account
from backend.context import Role
from backend.db import Store
from backend.recorder import Recorder
from backend.sample_store import VALUES
from backend.settings import BackendSettings
from controller.link.messages import TelemetrySample

_PASSWORD = "bench password 123"


def _samples(first_seq: int, count: int) -> list[TelemetrySample]:
    """Walking-like samples at 1 kHz with sensor noise (noise is what a real recording cannot compress)."""
    rng = random.Random(first_seq)
    out = []
    for s in range(first_seq, first_seq + count):
        t = s * 1e-3
        progress = (t / 2.2) % 1.0
        angle = 0.3 * (1.0 - math.cos(2 * math.pi * progress)) + rng.gauss(0.0, 0.0015)  # ~ 1 encoder count
        k = 100.0 if progress < 0.6 else 25.0
        desired = k * (0.3 - angle)
        measured = desired + rng.gauss(0.0, 0.3)
        out.append(
            TelemetrySample(
                s,
                t,
                1.8e9 + t,
                "operation_enabled",
                "variable_impedance",
                "hinf",
                "mid_stance" if progress < 0.6 else "mid_swing",
                progress,
                angle,
                rng.gauss(0.0, 0.05),
                0.3,
                0.0,
                k,
                0.0,
                desired,
                measured,
                measured / 105.0,
                1000.0 * math.sin(t) + rng.gauss(0, 5),
                990.0 * math.sin(t),
                0.5 + rng.gauss(0, 0.02),
                1000.0 + rng.gauss(0, 20),
                120.0 + rng.gauss(0, 10),
                False,
                0,
                "",
            )
        )
    return out


def _new_session(store: Store) -> int:
    with store.write() as db:
        account = create_account(
            db,
            username=f"bench{time.monotonic_ns()}",
            display_name="Bench",
            role=Role.CLINICIAN,
            password=_PASSWORD,
            now=time.time(),
        )
        db.execute(
            "INSERT INTO patients (record_number, first_name, last_name, birth_date, sex, body_mass_kg,"
            " height_m, treated_side, knee_min_deg, knee_max_deg, torque_limit_nm, is_demo, created_by,"
            " created_at_unix_s, updated_at_unix_s) VALUES (?, 'B', 'B', '1970-01-01', 'male', 70, 1.7,"
            " 'left', 0, 60, 5, 1, ?, 0, 0)",
            [f"B{time.monotonic_ns()}", account],
        )
        patient = db.execute("SELECT MAX(id) FROM patients").fetchone()[0]
        cursor = db.execute(
            "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial,"
            " state, created_by, created_at_unix_s) VALUES (?, 'transparent', 'hinf',"
            " 'simulated', '', 'running', ?, 0)",
            [patient, account],
        )
        return int(cursor.lastrowid or 0)


def _db_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in (path, Path(f"{path}-wal")) if p.exists())


def _ingest(folder: Path, seconds: float, batch: int) -> tuple[int, float, int]:
    """(samples, elapsed s, bytes grown) feeding one recorder `batch` samples per transaction."""
    store = Store(folder / f"ingest-{batch}.sqlite", BackendSettings().migrations_dir)
    session_id = _new_session(store)
    recorder = Recorder(store, None, time.monotonic, batch_size=batch)
    recorder.begin(session_id)
    # Pre-made values so that the timing is the recorder's, not the sample generator's.
    pool = [VALUES(s)[1:] for s in _samples(0, 20_000)]
    store.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    before = _db_bytes(store.path)
    seq = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        recorder.ingest([TelemetrySample(seq + i, *pool[(seq + i) % len(pool)]) for i in range(batch)])
        seq += batch
    recorder.flush()
    elapsed = time.perf_counter() - start
    store.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    grown = _db_bytes(store.path) - before
    recorder.finish()
    store.close()
    return seq, elapsed, grown


def _ingest_figures(folder: Path, seconds: float) -> list[dict[str, Any]]:
    figures = []
    # 2000: the recorder's throughput limit; 100: a live 1 kHz stream, flushed every 100 ms.
    for batch, name in ((2000, "ingest_samples_per_s"), (100, "ingest_samples_per_s_100_sample_blocks")):
        seq, elapsed, grown = _ingest(folder, seconds / 2, batch)
        condition = f"{seq} noisy walking samples, {batch} per transaction, WAL + synchronous=FULL"
        figures.append(
            {
                "bench": "recorder",
                "figure": name,
                "value": seq / elapsed,
                "unit": "samples/s",
                "condition": condition,
                "anchor": "1 kHz stream x20",
                "anchor_value": 20000,
            }
        )
        figures.append(
            {
                "bench": "recorder",
                "figure": f"storage_bytes_per_sample_{batch}_sample_blocks",
                "value": grown / max(seq, 1),
                "unit": "B",
                "condition": condition,
                "anchor": "TelemetrySample on the link (msgpack)",
                "anchor_value": 150,
            }
        )
    return figures


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _client_process(base: str, session_id: int, seconds: float, go: Any, results: Any) -> None:
    """One console client: log in, then GET the usual screens in turn for `seconds` after `go`."""
    paths = (
        "/api/patients",
        f"/api/sessions/{session_id}",
        "/api/device/status",
        f"/api/sessions/{session_id}/samples?max_points=200",
    )
    measured: list[tuple[str, float]] = []
    with httpx.Client(base_url=base, timeout=10) as client:
        client.post("/api/auth/login", json={"username": "latency", "password": _PASSWORD}).raise_for_status()
        results.put([])
        go.wait()
        end = time.monotonic() + seconds
        i = 0
        while time.monotonic() < end:
            path = paths[i % len(paths)]
            t0 = time.perf_counter()
            client.get(path).raise_for_status()
            measured.append((path, time.perf_counter() - t0))
            i += 1
    results.put(measured)


def _p99_ms(values: list[float]) -> float:
    return statistics.quantiles(values, n=100)[98] * 1000 if len(values) >= 2 else float("nan")


def _latency_figure(folder: Path, seconds: float) -> dict[str, Any]:
    import uvicorn

    from backend.app import create_app

    port = _free_port()
    settings = BackendSettings(db_path=folder / "api.sqlite", port=port, frontend_dist=folder / "none")
    app = create_app(settings, None, pump=False)
    svc = app.state.services
    session_id = _new_session(svc.store)
    with svc.store.write() as db:
        create_account(
            db, username="latency", display_name="L", role=Role.CLINICIAN, password=_PASSWORD, now=time.time()
        )
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 10
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    recorder = svc.recorder
    recorder.begin(session_id)
    # The clients run in processes of their own: in the server's process they would compete with it
    # for the interpreter lock, and the figure would measure the benchmark as much as the backend.
    context = multiprocessing.get_context("spawn")
    results: Any = context.Queue()
    go = context.Event()
    clients = [
        context.Process(target=_client_process, args=(base, session_id, seconds, go, results))
        for _ in range(4)
    ]
    for c in clients:
        c.start()
    for _ in clients:  # logged in (Argon2id verification is deliberately slow)
        results.get(timeout=60)
    go.set()
    seq = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        # Paced like one 1 kHz controller: 20 samples every 20 ms, flushed by poll() every 100 ms.
        recorder.ingest(_samples(seq, 20))
        recorder.poll()
        seq += 20
        time.sleep(max(0.0, start + seq / 1000.0 - time.perf_counter()))
    latencies: list[float] = []
    by_path: dict[str, list[float]] = {}
    for _ in clients:
        for path, latency in results.get(timeout=60):
            latencies.append(latency)
            by_path.setdefault(path.split("?")[0].replace(str(session_id), "{id}"), []).append(latency)
    for c in clients:
        c.join(timeout=10)
    recorder.finish()
    server.should_exit = True
    thread.join(timeout=10)
    p99_ms = _p99_ms(latencies)
    per_path = ", ".join(f"{path} {_p99_ms(values):.0f}" for path, values in sorted(by_path.items()))
    return {
        "bench": "recorder",
        "figure": "api_p99_latency_ms",
        "value": p99_ms,
        "unit": "ms",
        "condition": f"4 concurrent client processes, {len(latencies)} GETs, uvicorn on loopback, recording"
        f" a 1 kHz stream, {os.cpu_count()} cores shared (load {os.getloadavg()[0]:.1f}); p99 ms per path:"
        f" {per_path}",
        "anchor": "issue 7 target, p99 under concurrent requests",
        "anchor_value": 50,
    }


def run(seconds: float) -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="genu-bench-recorder-") as tmp:
        folder = Path(tmp)
        figures = _ingest_figures(folder, seconds / 2)
        figures.append(_latency_figure(folder, seconds / 2))
    return figures
