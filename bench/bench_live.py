"""Live console in the real browser: latency from a control tick to its point on the chart, and the
3D knee view's update rate, on the whole system.

A real `genu sim`, `genu controller` (over python-can-remote on loopback) and `genu serve` (with its
3D view) run as processes, as in `genu demo`; headless Debian chromium (playwright) shows the live
session screen. The bench subscribes to the controller's telemetry itself: every sample carries the
controller's `unix_time_s`, taken at its tick. In the page, an init script notes when each sample
arrives on /api/live, and a MutationObserver on the knee-angle chart notes each draw (the chart sets
`data-frames` right after uPlot drew the frame; the observer runs before any other task, so every
sample that arrived before it is on the canvas). Latency = draw time (performance.timeOrigin +
performance.now()) - the tick's unix_time_s; both clocks are this machine's, and their offset is
measured (page clock read between two host clock reads) and removed. The 3D view's rate is counted
in its own frame: distinct samples its read-out showed per second.

Figures: chart latency p50 and p95 (target p95 <= 50 ms, issue 8), its first part (tick to the
sample's arrival on the page's socket), the 3D view's update rate in the browser (target >= 30 Hz),
the 3D view's latency p50 (tick to its read-out; no target), and the page clock's offset. Software
WebGL on a shared 2-core machine: the 3D figures are a floor.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench.browser import CHROMIUM, UNTHROTTLED_ARGS
from controller.link.endpoints import LinkEndpoints
from controller.link.subscriber import TelemetrySubscriber
from controller.processes import free_ports, genu_argv, port_open, start_sim

Figure = dict[str, Any]

LATENCY_TARGET_P95_MS = 50.0
VIEW_RATE_TARGET_HZ = 30.0
WARM_UP_S = 3.0

#: In the console: arrival of each /api/live sample, and per knee-angle chart draw the samples it drew.
#: In the 3D view's frame: each distinct sample its read-out showed, with the time.
PAGE_JS = """
(() => {
  const now = () => performance.timeOrigin + performance.now();
  if (window.top === window) {
    const bench = { pending: [], drawn: [], arrived: [] };
    window.__bench = bench;
    const Real = window.WebSocket;
    window.WebSocket = class extends Real {
      constructor(url, protocols) {
        super(url, protocols);
        if (!String(url).endsWith('/api/live')) return;
        this.addEventListener('message', (ev) => {
          let m;
          try { m = JSON.parse(ev.data); } catch { return; }
          if (m.type !== 'telemetry') return;
          const t = now();
          for (const s of m.samples) { bench.pending.push(s.seq); bench.arrived.push([s.seq, t]); }
        });
      }
    };
    const watch = () => {
      const box = document.querySelector('[data-testid=chart-angle] > div');
      if (!box) { setTimeout(watch, 50); return; }
      new MutationObserver(() => {
        const t = now();
        for (const seq of bench.pending) bench.drawn.push([seq, t]);
        bench.pending = [];
      }).observe(box, { attributes: true, attributeFilter: ['data-frames'] });
    };
    watch();
  } else {
    const view = { shown: [] };
    window.__view = view;
    let last = null;
    const start = () => {
      if (!document.body) { setTimeout(start, 50); return; }
      new MutationObserver(() => {
        const r = document.querySelector('.genu-knee-readout[data-seq]');
        if (r && r.dataset.seq !== last) { last = r.dataset.seq; view.shown.push([Number(last), now()]); }
      }).observe(document.body, { subtree: true, childList: true, attributes: true, characterData: true });
    };
    start();
  }
})();
"""


def _figure(figure: str, value: float, unit: str, condition: str, anchor: str, anchor_value: float) -> Figure:
    return {
        "bench": "live",
        "figure": figure,
        "value": value,
        "unit": unit,
        "condition": condition,
        "anchor": anchor,
        "anchor_value": anchor_value,
    }


class _Stack:
    """Simulated EPOS, controller and backend (`genu serve` with its 3D view) on loopback ports."""

    def __init__(self, workdir: Path, *, view_3d: bool = True) -> None:
        calibration = workdir / "calibration"
        subprocess.run(
            genu_argv("characterize", "--quiet", "--spring", "3", "spring",
                      "--calibration-dir", str(calibration), "--dwell-s", "0.3"),
            check=True, capture_output=True,
        )  # fmt: skip
        sim_port, control_port, self.port, self.viser_port, *link = free_ports(7)
        self.endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link))
        env = {
            **os.environ,
            "GENU_CAN_INTERFACE": "remote",
            "GENU_CAN_CHANNEL": f"ws://127.0.0.1:{sim_port}/",
            "GENU_CALIBRATION_DIR": str(calibration),
            "GENU_LINK_COMMAND_ENDPOINT": self.endpoints.command,
            "GENU_LINK_TELEMETRY_ENDPOINT": self.endpoints.telemetry,
            "GENU_LINK_ESTOP_ENDPOINT": self.endpoints.estop,
            "GENU_CONTROLLER_COMMAND_ENDPOINT": self.endpoints.command,
            "GENU_CONTROLLER_TELEMETRY_ENDPOINT": self.endpoints.telemetry,
            "GENU_CONTROLLER_ESTOP_ENDPOINT": self.endpoints.estop,
        }
        self.procs: list[subprocess.Popen[bytes]] = []
        self._logs = [(workdir / f"{name}.log").open("wb") for name in ("controller", "backend")]
        try:
            sim = start_sim(
                log_path=workdir / "sim.log", port=sim_port, control_port=control_port,
                args=("--behaviour", "walker"), env=env,
            )  # fmt: skip
            self.procs.append(sim.proc)
            self.procs.append(
                subprocess.Popen(
                    genu_argv("controller"), env=env, stdout=self._logs[0], stderr=subprocess.STDOUT
                )
            )
            db = workdir / "genu.sqlite"
            self.username, self.password = _clinician_account(db)
            self.procs.append(
                subprocess.Popen(
                    genu_argv(
                        "serve",
                        "--port",
                        str(self.port),
                        "--db",
                        str(db),
                        "--viser-port",
                        str(self.viser_port if view_3d else 0),
                    ),
                    env=env,
                    stdout=self._logs[1],
                    stderr=subprocess.STDOUT,
                )
            )
            deadline = time.monotonic() + 60.0
            while not (port_open(self.port) and (port_open(self.viser_port) or not view_3d)):
                if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
                    raise RuntimeError(f"the stack did not start; logs in {workdir}")
                time.sleep(0.2)
        except BaseException:
            self.close()
            raise
        self.base_url = f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        for proc in reversed(self.procs):  # backend, controller, then the simulated drive
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        for log in self._logs:
            log.close()


def _clinician_account(db: Path) -> tuple[str, str]:
    """(username, one-time password) of the demo clinician, as `genu demo` creates it."""
    from backend.context import Role
    from backend.db import Store
    from backend.demo_accounts import DEMO_USERS, create_demo_accounts
    from backend.settings import BackendSettings

    store = Store(db, BackendSettings.model_fields["migrations_dir"].default)
    try:
        passwords = create_demo_accounts(store, time.time())
    finally:
        store.close()
    username = DEMO_USERS[Role.CLINICIAN]
    return username, passwords[username]


def _session(base_url: str, username: str, password: str) -> int:
    with httpx.Client(base_url=base_url, headers={"Origin": base_url}, timeout=20) as c:
        login = c.post("/api/auth/login", json={"username": username, "password": password})
        login.raise_for_status()
        c.headers["X-Genu-CSRF"] = login.json()["csrf_token"]
        patient = c.post(
            "/api/patients",
            json={
                "record_number": "BENCH-LIVE", "first_name": "Bench", "last_name": "Walker",
                "birth_date": "1970-01-01", "sex": "male", "body_mass_kg": 75.0, "height_m": 1.78,
                "treated_side": "left", "knee_min_deg": 0.0, "knee_max_deg": 100.0,
                "torque_limit_nm": 8.0, "is_demo": True,
            },
        )  # fmt: skip
        patient.raise_for_status()
        session = c.post(
            "/api/sessions",
            json={"patient_id": patient.json()["id"], "mode": "transparent", "device": "simulated"},
        )
        session.raise_for_status()
        return int(session.json()["id"])


class _Ticks:
    """The controller's telemetry as the bench receives it: seq -> unix_time_s of its tick."""

    def __init__(self, endpoint: str) -> None:
        self.unix_time_s: dict[int, float] = {}
        self._sub = TelemetrySubscriber(endpoint)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-live-ticks", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for s in self._sub.receive(0.05):
                self.unix_time_s[s.seq] = s.unix_time_s

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sub.close()


def _clock_offset_ms(page: Any) -> tuple[float, float]:
    """(page clock - host clock, uncertainty) in ms: the best of a few bracketed reads."""
    best: tuple[float, float] | None = None
    for _ in range(7):
        before = time.time()
        page_ms = float(page.evaluate("performance.timeOrigin + performance.now()"))
        after = time.time()
        estimate = (page_ms - 500.0 * (before + after), 500.0 * (after - before))
        if best is None or estimate[1] < best[1]:
            best = estimate
    assert best is not None
    return best


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def run(seconds: float = 20.0, view_3d: bool = True) -> list[Figure]:
    """`view_3d=False` runs the backend without its 3D view (the console then says so): the
    chart latency without the 3D view's cost, for comparison."""
    from playwright.sync_api import sync_playwright

    repo = Path(__file__).resolve().parents[1]
    if not (repo / "frontend" / "dist" / "index.html").exists():
        raise RuntimeError("build the console first: cd frontend && npm run build")
    with tempfile.TemporaryDirectory(prefix="genu-bench-live-") as tmp:
        stack = _Stack(Path(tmp), view_3d=view_3d)
        ticks: _Ticks | None = None
        try:
            ticks = _Ticks(stack.endpoints.telemetry)
            session_id = _session(stack.base_url, stack.username, stack.password)
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=UNTHROTTLED_ARGS)
                try:
                    context = browser.new_context(
                        viewport={"width": 1280, "height": 800}, base_url=stack.base_url
                    )
                    context.add_init_script(PAGE_JS)
                    page = context.new_page()
                    page.set_default_timeout(60_000)
                    page.goto("/")
                    page.get_by_label("User name").fill(stack.username)
                    page.get_by_label("Password").fill(stack.password)
                    page.get_by_role("button", name="Sign in").click()
                    page.get_by_role("heading", name="Patients", exact=True).wait_for()
                    page.goto(f"/#/sessions/{session_id}/live")
                    frame = None
                    if view_3d:
                        view = page.get_by_test_id("knee-view")
                        view.wait_for()
                        frame = view.element_handle().content_frame()
                        assert frame is not None
                    else:
                        page.get_by_test_id("chart-angle").wait_for()
                    page.wait_for_timeout(WARM_UP_S * 1000)
                    page.evaluate("window.__bench.drawn = []; window.__bench.arrived = []")
                    if frame is not None:
                        frame.evaluate("window.__view.shown = []")
                    t0 = time.time()
                    page.wait_for_timeout(seconds * 1000)
                    t1 = time.time()
                    drawn: list[list[float]] = page.evaluate("window.__bench.drawn")
                    arrived: list[list[float]] = page.evaluate("window.__bench.arrived")
                    shown: list[list[float]] = [] if frame is None else frame.evaluate("window.__view.shown")
                    offset_ms, offset_err_ms = _clock_offset_ms(page)
                finally:
                    browser.close()
            time.sleep(0.2)  # the last ticks' telemetry
            ticks.close()
            unix = ticks.unix_time_s
            ticks = None
        finally:
            if ticks is not None:
                ticks.close()
            stack.close()
    chart_ms = [t - offset_ms - 1000.0 * unix[int(seq)] for seq, t in drawn if int(seq) in unix]
    arrival_ms = [t - offset_ms - 1000.0 * unix[int(seq)] for seq, t in arrived if int(seq) in unix]
    view_ms = [t - offset_ms - 1000.0 * unix[int(seq)] for seq, t in shown if int(seq) in unix]
    window_s = t1 - t0
    view_rate_hz = len(shown) / window_s if window_s > 0 else math.nan
    condition = (
        f"200 Hz loop, walking simulated patient, chromium headless (software WebGL),"
        f" {'with' if view_3d else 'without'} the 3D view, {window_s:.0f} s;"
        f" {len(chart_ms)} chart samples, {len(view_ms)} 3D poses matched to their ticks"
    )
    figures = [
        _figure("tick to chart point, p50", _percentile(chart_ms, 50), "ms", condition, "none", math.nan),
        _figure(
            "tick to chart point, p95",
            _percentile(chart_ms, 95),
            "ms",
            condition,
            "issue 8 target p95 <=",
            LATENCY_TARGET_P95_MS,
        ),
        _figure(
            "tick to arrival in the page, p50", _percentile(arrival_ms, 50), "ms", condition, "none", math.nan
        ),
    ]
    if view_3d:
        figures += [
            _figure(
                "3D view updates in the browser",
                view_rate_hz,
                "Hz",
                condition,
                "issue 8 target >=",
                VIEW_RATE_TARGET_HZ,
            ),
            _figure(
                "tick to 3D view read-out, p50", _percentile(view_ms, 50), "ms", condition, "none", math.nan
            ),
        ]
    figures.append(
        _figure(
            "page clock minus host clock",
            offset_ms,
            "ms",
            f"measured to +/- {offset_err_ms:.1f} ms and removed from the latencies",
            "none",
            math.nan,
        )
    )
    return figures


if __name__ == "__main__":
    from bench.cli import format_table

    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    print(format_table(run(seconds, view_3d="--no-3d" not in sys.argv)))
