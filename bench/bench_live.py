"""Live console in the real browser: latency from a control tick to its point on the chart, hop by
hop, and the 3D knee view's update rate, on the whole system (`genu sim`, `genu controller`,
`genu serve` and headless chromium). What each figure measures and how: docs/bench-live.md.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.browser import CHROMIUM, UNTHROTTLED_ARGS
from bench.live_stack import _session, _Stack, _Ticks, _ViewWire

Figure = dict[str, Any]

LATENCY_TARGET_P95_MS = 50.0
VIEW_RATE_TARGET_HZ = 30.0
CHART_FPS_TARGET = 30.0
#: Time on the live screen before the window; a shorter run (a smoke test) warms up as long as it
#: measures.
WARM_UP_S = 3.0
#: How much longer than asked a window may last until its charts and 3D read-out drew once.
MAX_WINDOW_EXTENSION_S = 30.0
#: Page clock reads for the clock offset, before and after the measured window.
CLOCK_READS = 40

#: In the console: arrival of each /api/live sample, per message its newest sample with the backend's
#: times, and per knee-angle chart draw the samples it drew. In the 3D view's frame: each distinct
#: sample its read-out showed, with the time the server applied it and the time it showed.
PAGE_JS = """
(() => {
  const now = () => performance.timeOrigin + performance.now();
  if (window.top === window) {
    const bench = { pending: [], drawn: [], arrived: [], messages: [], draws: 0 };
    window.__bench = bench;
    // The console's live socket lives in a Web Worker: a sample arrives in the page when the
    // worker's batch holding it reaches the page's main thread.
    const Real = window.Worker;
    window.Worker = class extends Real {
      constructor(url, options) {
        super(url, options);
        this.addEventListener('message', (ev) => {
          const batch = ev.data;
          if (!batch || batch.type !== 'messages') return;
          const t = now();
          for (const m of batch.messages) {
            if (m.type !== 'telemetry' || !m.samples.length) continue;
            for (const s of m.samples) { bench.pending.push(s.seq); bench.arrived.push([s.seq, t]); }
            const newest = m.samples[m.samples.length - 1].seq;
            bench.messages.push([newest, m.received_unix_s ?? NaN, m.sent_unix_s ?? NaN, t]);
          }
        });
      }
    };
    const watch = () => {
      const box = document.querySelector('[data-testid=chart-angle] > div');
      if (!box) { setTimeout(watch, 50); return; }
      new MutationObserver(() => {
        const t = now();
        bench.draws += 1;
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
        if (r && r.dataset.seq !== last) {
          last = r.dataset.seq;
          view.shown.push([Number(last), Number(r.dataset.appliedUnixS ?? NaN), now()]);
        }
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


def _clock_offset_ms(page: Any, reads: int = CLOCK_READS) -> tuple[float, float]:
    """(page clock - host clock, uncertainty) in ms, NTP-style: the page clock is read between two
    host clock reads, many times, and the read with the shortest round trip is kept. Its page read
    lies somewhere inside that round trip, so the offset is the page time minus the round trip's
    midpoint, within half the round trip. A read that waited in the busy page's task queue comes
    back late and biased (the page read sits near the end of its round trip); the shortest did not
    wait, which is why one short read beats the average of many."""
    best: tuple[float, float] | None = None
    for _ in range(reads):
        before = time.time()
        page_ms = float(page.evaluate("performance.timeOrigin + performance.now()"))
        after = time.time()
        estimate = (page_ms - 500.0 * (before + after), 500.0 * (after - before))
        if best is None or estimate[1] < best[1]:
            best = estimate
    assert best is not None
    return best


#: The page's WebGL renderer, as WEBGL_debug_renderer_info names it: SwiftShader, Mesa llvmpipe or a GPU.
WEBGL_RENDERER_JS = """() => {
  const gl = document.createElement('canvas').getContext('webgl2');
  if (!gl) return 'no WebGL';
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  gl.getExtension('WEBGL_lose_context')?.loseContext();  // a probe, not a context kept beside the charts
  return name;
}"""


def _view_isolated(browser: Any, view_url: str) -> bool:
    """Whether chromium runs the 3D view's frame in a renderer process of its own: an out-of-process
    iframe is a target of its own in the DevTools protocol (an in-process one is not)."""
    cdp = browser.new_browser_cdp_session()
    try:
        targets = cdp.send("Target.getTargets")["targetInfos"]
    finally:
        cdp.detach()
    return any(t["type"] == "iframe" and str(t["url"]).startswith(view_url) for t in targets)


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


_CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """User plus system CPU time of a process so far (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS_PER_S


def _cpu_snapshot(stack_pids: dict[str, int]) -> dict[str, float]:
    """CPU seconds so far of the stack's processes and of chromium's, by chromium process type."""
    out = {name: _cpu_s(pid) for name, pid in stack_pids.items()}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().replace(b"\0", b" ").split()
        except OSError:
            continue
        if not argv or b"chrom" not in argv[0]:
            continue
        kind = next((a[7:].decode() for a in argv if a.startswith(b"--type=")), "browser")
        key = f"chromium {kind}"
        out[key] = out.get(key, 0.0) + _cpu_s(int(entry))
    return out


@dataclass(frozen=True)
class _Window:
    """What the page and the 3D view's frame noted during one measured window."""

    view_3d: bool
    t0_unix_s: float
    t1_unix_s: float
    bench: dict[str, Any]
    shown: list[list[float]]
    wire_poses: list[tuple[int, float, float]]
    clock_before_ms: tuple[float, float]
    clock_after_ms: tuple[float, float]
    #: CPU per second of wall time during the window, by process (ms/s)
    cpu_ms_per_s: dict[str, float]


@dataclass(frozen=True)
class _Watched:
    with_view: _Window
    without_view: _Window
    view_isolated: bool
    webgl_renderer: str


def _measure(
    page: Any, frame: Any | None, seconds: float, wire: _ViewWire | None, stack_pids: dict[str, int]
) -> _Window:
    """`seconds` of the live screen as it is, between two page clock measurements."""
    clock_before = _clock_offset_ms(page)
    page.evaluate("Object.assign(window.__bench, {drawn: [], arrived: [], messages: [], draws: 0})")
    if frame is not None:
        frame.evaluate("window.__view.shown = []")
    cpu_before = _cpu_snapshot(stack_pids)
    t0 = time.time()
    wire_start = len(wire.poses) if wire is not None else 0
    page.wait_for_timeout(seconds * 1000)
    # A short window (a smoke run) on a loaded machine may end before the charts or the 3D view's
    # read-out drew anything: it goes on until each did once, so that every figure has a sample.
    until = time.monotonic() + MAX_WINDOW_EXTENSION_S
    while not _drew_once(page, frame):
        if time.monotonic() > until:
            raise RuntimeError(
                f"the live screen drew {'no chart point or no 3D read-out' if frame else 'no chart point'}"
                f" within {seconds + MAX_WINDOW_EXTENSION_S:.0f} s"
            )
        page.wait_for_timeout(100)
    t1 = time.time()
    cpu_after = _cpu_snapshot(stack_pids)
    cpu = {k: 1000.0 * (v - cpu_before.get(k, 0.0)) / (t1 - t0) for k, v in cpu_after.items()}
    wire_poses = list(wire.poses[wire_start:]) if wire is not None else []
    bench: dict[str, Any] = page.evaluate("window.__bench")
    shown: list[list[float]] = [] if frame is None else frame.evaluate("window.__view.shown")
    clock_after = _clock_offset_ms(page)
    return _Window(frame is not None, t0, t1, bench, shown, wire_poses, clock_before, clock_after, cpu)


def _drew_once(page: Any, frame: Any | None) -> bool:
    """Whether the window has a chart draw with samples and, with the view, a 3D read-out."""
    if not page.evaluate("window.__bench.drawn.length > 0"):
        return False
    return frame is None or bool(frame.evaluate("window.__view.shown.length > 0"))


def _watch(stack: _Stack, session_id: int, seconds: float, wire: _ViewWire) -> _Watched:
    """Sign in, open the live session screen in headless chromium and note `seconds` of it with the
    3D view, then `seconds` with the view hidden by the screen's button."""
    from playwright.sync_api import sync_playwright

    warm_up_ms = min(WARM_UP_S, seconds) * 1000
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=UNTHROTTLED_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=stack.base_url)
            context.add_init_script(PAGE_JS)
            page = context.new_page()
            page.set_default_timeout(60_000)
            page.goto("/")
            page.get_by_label("User name").fill(stack.username)
            page.get_by_label("Password").fill(stack.password)
            page.get_by_role("button", name="Sign in").click()
            page.get_by_role("heading", name="Patients", exact=True).wait_for()
            page.goto(f"/#/sessions/{session_id}/live")
            view = page.get_by_test_id("knee-view")
            view.wait_for()
            frame = view.element_handle().content_frame()
            assert frame is not None
            page.wait_for_timeout(warm_up_ms)
            isolated = _view_isolated(browser, frame.url)
            renderer = str(page.evaluate(WEBGL_RENDERER_JS))
            names = ("simulated EPOS", "controller", "backend")  # the order _Stack starts them in
            pids = {name: proc.pid for name, proc in zip(names, stack.procs, strict=True)}
            # This process too: its viser client decodes every pose, and it drives the browser.
            pids["bench process"] = os.getpid()
            with_view = _measure(page, frame, seconds, wire, pids)

            wire.close()  # the bench's own viser client: without the view, the server has none
            toggle = page.get_by_test_id("knee-view-toggle")
            if toggle.inner_text() != "Hide the 3D view":
                raise RuntimeError(f"the live screen's 3D view button says {toggle.inner_text()!r}")
            toggle.click()
            page.get_by_test_id("knee-view-hidden").wait_for()
            if view.count() != 0:
                raise RuntimeError("the 3D view stayed on the page after 'Hide the 3D view'")
            page.wait_for_timeout(warm_up_ms)
            without_view = _measure(page, None, seconds, None, pids)
        finally:
            browser.close()
    return _Watched(with_view, without_view, isolated, renderer)


def run(seconds: float = 20.0) -> list[Figure]:
    """The live screen with its 3D view, then with the view hidden: `seconds` each."""
    repo = Path(__file__).resolve().parents[1]
    if not (repo / "frontend" / "dist" / "index.html").exists():
        raise RuntimeError("build the console first: cd frontend && npm run build")
    with tempfile.TemporaryDirectory(prefix="genu-bench-live-") as tmp:
        stack = _Stack(Path(tmp))
        ticks: _Ticks | None = None
        wire: _ViewWire | None = None
        try:
            ticks = _Ticks(stack.endpoints.telemetry)
            wire = _ViewWire(stack.viser_port)
            session_id = _session(stack.base_url, stack.username, stack.password)
            # In a thread of its own: playwright's sync API refuses a thread that already runs one
            # (a test session's own browser, say).
            with ThreadPoolExecutor(1, thread_name_prefix="bench-live-browser") as pool:
                watched = pool.submit(_watch, stack, session_id, seconds, wire).result()
            time.sleep(0.2)  # the last ticks' telemetry
            ticks.close()
            unix, link_arrived = ticks.unix_time_s, ticks.arrived_unix_s
            ticks = None
        finally:
            if wire is not None:
                wire.close()
            if ticks is not None:
                ticks.close()
            stack.close()
    return [
        *_figures(watched.with_view, watched, unix, link_arrived, wire.error),
        *_figures(watched.without_view, watched, unix, link_arrived, ""),
    ]


def _figures(
    window: _Window,
    watched: _Watched,
    unix: dict[int, float],
    link_arrived: dict[int, float],
    wire_error: str,
) -> list[Figure]:
    """The figures of one window; latencies against the tick times the bench's subscriber saw."""
    window_s = window.t1_unix_s - window.t0_unix_s
    bench, shown, wire_poses = window.bench, window.shown, window.wire_poses
    messages: list[list[float]] = bench["messages"]
    offset_ms, offset_err_ms = min(window.clock_before_ms, window.clock_after_ms, key=lambda c: c[1])
    clock_drift_ms = window.clock_after_ms[0] - window.clock_before_ms[0]

    def page_ms(rows: list[list[float]], at: int) -> list[float]:
        return [
            float(r[at]) - offset_ms - 1000.0 * unix[int(r[0])]
            for r in rows
            if int(r[0]) in unix and math.isfinite(float(r[at]))
        ]

    def host_ms(rows: Sequence[Sequence[float]], at: int) -> list[float]:
        return [
            1000.0 * (float(r[at]) - unix[int(r[0])])
            for r in rows
            if int(r[0]) in unix and math.isfinite(float(r[at]))
        ]

    window_seqs = {int(r[0]) for r in bench["arrived"]}
    link_ms = [1000.0 * (link_arrived[q] - unix[q]) for q in window_seqs if q in link_arrived]
    hub_ms = host_ms(messages, 1)
    sent_ms = host_ms(messages, 2)
    arrival_ms = page_ms(bench["arrived"], 1)
    chart_ms = page_ms(bench["drawn"], 1)
    chart_fps = bench["draws"] / window_s if window_s > 0 else math.nan
    condition = (
        f"200 Hz loop, walking simulated patient, chromium headless (WebGL: {watched.webgl_renderer}),"
        f" {'with the 3D view' if window.view_3d else 'the 3D view hidden'}, {window_s:.0f} s;"
        f" {len(chart_ms)} chart samples, {len(messages)} messages; load average {os.getloadavg()[0]:.1f}"
    )
    per_message = condition + "; newest sample of each /api/live message"

    def pair(name: str, values: list[float], cond: str, target: float | None = None) -> list[Figure]:
        anchor = ("issue 8 target p95 <=", target) if target is not None else ("none", math.nan)
        return [
            _figure(f"{name}, p50", _percentile(values, 50), "ms", cond, "none", math.nan),
            _figure(f"{name}, p95", _percentile(values, 95), "ms", cond, *anchor),
        ]

    figures = [
        *pair("tick to the link (a subscriber like the backend's)", link_ms, condition),
        *pair("tick to the backend's telemetry hub", hub_ms, per_message),
        *pair("tick to the backend's send on /api/live", sent_ms, per_message),
        *pair("tick to arrival in the page", arrival_ms, condition),
        *pair("tick to chart point", chart_ms, condition, LATENCY_TARGET_P95_MS),
        _figure("knee-angle chart draws per second", chart_fps, "fps", condition, "issue 8 target >=",
                CHART_FPS_TARGET),
    ]  # fmt: skip
    if window.view_3d:
        process = "a renderer process of its own" if watched.view_isolated else "the console renderer process"
        view_condition = (
            f"{condition}; {len(wire_poses)} poses on the wire, {len(shown)} shown in the browser"
            f" (software WebGL: the browser's rate is a floor set by this machine);"
            f" the view's frame in {process}"
        )
        if wire_error:
            view_condition += f"; the bench's viser client failed: {wire_error}"
        figures += [
            _figure("3D poses the server sent per second (on the wire)",
                    len(wire_poses) / window_s if window_s > 0 else math.nan, "Hz", view_condition,
                    "issue 8 target >=", VIEW_RATE_TARGET_HZ),
            _figure("3D view updates in the browser per second",
                    len(shown) / window_s if window_s > 0 else math.nan, "Hz", view_condition,
                    "issue 8 target >=", VIEW_RATE_TARGET_HZ),
            _figure("tick to 3D pose applied on the server, p50", _percentile(host_ms(wire_poses, 1), 50),
                    "ms", view_condition, "none", math.nan),
            _figure("tick to 3D pose on the wire, p50", _percentile(host_ms(wire_poses, 2), 50), "ms",
                    view_condition, "none", math.nan),
            *pair("tick to 3D view read-out in the browser", page_ms(shown, 2), view_condition),
        ]  # fmt: skip
    # Where the machine's CPU went during the window (two cores in all: 2000 ms/s).
    figures += [
        _figure(f"CPU of the {name}", value, "ms/s", condition, "none", math.nan)
        for name, value in sorted(window.cpu_ms_per_s.items())
        if value > 0.0
    ]
    figures.append(
        _figure(
            "page clock minus host clock",
            offset_ms,
            "ms",
            f"measured to +/- {offset_err_ms:.2f} ms (shortest of {CLOCK_READS} round trips before and after"
            f" the window; they differ by {clock_drift_ms:+.2f} ms) and removed from the latencies",
            "none",
            math.nan,
        )
    )
    return figures


if __name__ == "__main__":
    from bench.cli import format_table

    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    print(format_table(run(seconds)))
