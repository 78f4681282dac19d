"""Bench: frame rate of the live-session charts in headless chromium against the real backend.

No controller runs here, so the page's live-socket worker is replaced (init script) by an in-page
source of a synthetic normal-gait stream (Winter/Kirtley knee key points from
controller.control.gait_reference, gait cycle 2.2 s as in CEP 2015 sec. 5.2, 200 samples/s in 100
messages/s, the live socket's own batching). What is measured is the console's rendering path (ring
buffer, requestAnimationFrame, uPlot), not the controller. Everything else (sign-in, session, REST
calls, the 3D view) is the real backend from tests/e2e/launch_backend.py.

    .venv/bin/python frontend/bench/live_fps.py [--seconds 10]

Prints the charts' frames per second beside the anchor (>= 30 fps) and the rate the feed really
delivered on this machine: a chart draws at most once per new batch and never replays old ones.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from playwright.sync_api import sync_playwright

from bench.browser import CHROMIUM, UNTHROTTLED_ARGS
from controller.control.gait_reference import NORMAL_GAIT_KEY_POINTS_DEG

REPO = Path(__file__).resolve().parents[2]
PASSWORD = "genu-bench-password-1"
ANCHOR_FPS = 30.0
GAIT_CYCLE_S = 2.2
SAMPLE_RATE_HZ = 200.0
MESSAGES_PER_S = 100.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: Replaces the live-socket Web Worker: telemetry batches from a timer, like the server's.
FEED_JS = """
(() => {
  const KEYS = %(keys)s;
  const PHASES = [[12,'loading_response'],[31,'mid_stance'],[50,'terminal_stance'],[62,'pre_swing'],
                  [75,'initial_swing'],[87,'mid_swing'],[100,'terminal_swing']];
  const angle = (pct) => {
    const pts = KEYS.concat([[100, KEYS[0][1]]]);
    for (let i = 1; i < pts.length; i++) if (pct <= pts[i][0]) {
      const [x0, y0] = pts[i-1], [x1, y1] = pts[i];
      return y0 + (y1 - y0) * (pct - x0) / (x1 - x0);
    }
    return KEYS[0][1];
  };
  // The console's live socket lives in a Web Worker: the feed stands in for that worker and hands
  // the page its batches of parsed messages, as the worker does.
  window.__feed = { sent: 0, sockets: 0 };
  class FeedWorker extends EventTarget {
    constructor() {
      super();
      this.onmessage = null; this.timer = null;
    }
    emit(data) {
      const ev = new MessageEvent('message', { data });
      this.onmessage && this.onmessage(ev);
      this.dispatchEvent(ev);
    }
    postMessage(msg) {
      if (msg.type === 'start' && this.timer === null) this.start();
      else if (msg.type === 'stop') this.terminate();
    }
    start() {
      let seq = 0;
      window.__feed.sockets += 1;
      setTimeout(() => this.emit({ type: 'state', state: 'open' }), 10);
      this.timer = setInterval(() => {
        const samples = [];
        for (let i = 0; i < %(per_msg)d; i++, seq++) {
          const t = seq / %(rate)f, pct = ((t / %(cycle)f) %% 1) * 100;
          const ref = angle(pct), knee = angle((pct + 98) %% 100);
          const stance = pct < 62, k = stance ? 100 : 25, tau = k * (ref - knee) * Math.PI / 180;
          samples.push({ seq, t_s: t, knee_angle_deg: knee, reference_angle_deg: ref,
            desired_torque_nm: tau, measured_torque_nm: 0.92 * tau,
            gait_phase: PHASES.find(([end]) => pct < end)[1], gait_progress: pct / 100,
            stiffness_nm_per_rad: k, damping_nm_s_per_rad: 0, drive_state: 'OPERATION_ENABLED', fault: '' });
        }
        window.__feed.sent += samples.length;
        this.emit({ type: 'messages', messages: [{ type: 'telemetry', samples }] });
      }, %(period_ms)f);
    }
    terminate() { clearInterval(this.timer); this.timer = null; }
  }
  window.Worker = FeedWorker;
})();
"""


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--no-3d", action="store_true", help="leave the viser iframe empty (2D charts only)")
    args = parser.parse_args(argv)
    if not (REPO / "frontend" / "dist" / "index.html").exists():
        print("build the console first: cd frontend && npm run build", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.sqlite"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "controller.cli",
                "admin",
                "--db",
                str(db),
                "create",
                "--username",
                "clinician",
                "--role",
                "clinician",
                "--password-stdin",
            ],
            input=PASSWORD + "\n",
            text=True,
            check=True,
            capture_output=True,
            cwd=REPO,
        )
        port, viser_port = free_port(), free_port()
        base = f"http://127.0.0.1:{port}"
        proc = subprocess.Popen(
            [
                sys.executable,
                str(REPO / "tests" / "e2e" / "launch_backend.py"),
                str(db),
                str(port),
                str(viser_port),
            ],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=os.environ.copy(),
        )
        try:
            deadline = time.monotonic() + 60.0
            while True:
                try:
                    if httpx.get(f"{base}/api/health", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    print("the backend did not start", file=sys.stderr)
                    return 1
                time.sleep(0.2)
            with httpx.Client(base_url=base, headers={"Origin": base}) as c:
                csrf = c.post("/api/auth/login", json={"username": "clinician", "password": PASSWORD}).json()[
                    "csrf_token"
                ]
                h = {"X-Genu-CSRF": csrf}
                patient = c.post(
                    "/api/patients",
                    headers=h,
                    json={
                        "record_number": "B-1",
                        "first_name": "Bench",
                        "last_name": "Walker",
                        "birth_date": "1970-01-01",
                        "sex": "male",
                        "body_mass_kg": 75,
                        "height_m": 1.78,
                        "treated_side": "left",
                        "knee_min_deg": 0,
                        "knee_max_deg": 100,
                        "torque_limit_nm": 15,
                    },
                ).json()
                session = c.post(
                    "/api/sessions",
                    headers=h,
                    json={
                        "patient_id": patient["id"],
                        "schedule_version_id": None,
                        "mode": "transparent",
                        "torque_controller": "hinf",
                        "device": "simulated",
                        "device_serial": "SIM-0001",
                    },
                ).json()
            feed = FEED_JS % {
                "keys": json.dumps(NORMAL_GAIT_KEY_POINTS_DEG),
                "per_msg": int(SAMPLE_RATE_HZ / MESSAGES_PER_S),
                "rate": SAMPLE_RATE_HZ,
                "cycle": GAIT_CYCLE_S,
                "period_ms": 1000.0 / MESSAGES_PER_S,
            }
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=UNTHROTTLED_ARGS)
                page = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=base).new_page()
                page.add_init_script(feed)
                if args.no_3d:
                    page.route("**/api/viser", lambda route: route.fulfill(status=503, body="{}"))
                page.goto("/")
                page.get_by_label("User name").fill("clinician")
                page.get_by_label("Password").fill(PASSWORD)
                page.get_by_role("button", name="Sign in").click()
                page.get_by_role("heading", name="Patients", exact=True).wait_for()
                page.goto(f"/#/sessions/{session['id']}/live")
                page.get_by_test_id("chart-angle").wait_for()
                page.wait_for_timeout(2000)  # warm-up
                frames_js = (
                    "[...document.querySelectorAll('[data-testid^=chart-] > div')]"
                    ".map(e => Number(e.dataset.frames || 0))"
                )
                state_js = f"[window.__feed.sent, performance.now(), {frames_js}]"
                sent0, t0_ms, frames0 = page.evaluate(state_js)
                page.wait_for_timeout(args.seconds * 1000)
                sent1, t1_ms, frames1 = page.evaluate(state_js)
                window_s = (t1_ms - t0_ms) / 1000.0
                sent = int(sent1 - sent0)
                fps = [(f1 - f0) / window_s for f0, f1 in zip(frames0, frames1, strict=True)]
                charts = len(fps)
                sockets = int(page.evaluate("window.__feed.sockets"))
                visibility = page.evaluate("document.visibilityState")
                shown_t = page.locator(".stat-value").first.inner_text()
                out = REPO / "test-artifacts" / "bench"
                out.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(out / "live-session.png"), full_page=True)
                browser.close()
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    slowest = min(fps) if fps else 0.0
    print(
        f"live charts, slowest of {charts}, mean over {window_s:.1f} s: {slowest:.0f} fps"
        f"   (anchor: >= {ANCHOR_FPS:.0f} fps)"
    )
    print(
        f"feed delivered {sent / window_s:.0f} samples/s (asked {SAMPLE_RATE_HZ:.0f}/s in"
        f" {MESSAGES_PER_S:.0f} messages/s) to {charts} charts; knee readout at end: {shown_t}"
    )
    print(f"live feeds opened by the page: {sockets}; page visibility: {visibility}")
    print(f"screenshot: {out / 'live-session.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
