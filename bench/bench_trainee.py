"""Trainee session: a walking patient in transparent mode, counting every trip nothing provoked.

A real `genu sim`, `genu controller` and, with the browser, `genu serve` with its 3D view run as
processes, as in `genu demo`; with the browser, headless Debian chromium shows the live session
screen with the 3D view for the whole run (the load a clinic PC carries). The bench plays the
console (heartbeats every 200 ms, the commands) over the controller's link: transparent mode with
the simulated treadmill walker, enabled; a trip is counted at its onset in the telemetry, reset
and the drive enabled again, so one trip never hides the next.

Figures: trips by kind (feedback_stale, the drive's heartbeat consumer (EMCY 0x8130 in the
controller's log), every other fault), loop overruns (telemetry samples flagged), and samples lost
(sequence gaps after REPLAY). The targets are 0 each (issue 17: 30 minutes at 200 Hz with the
browser, 10 minutes at 1 kHz without). `genu bench trainee` runs both, one after the other
(`--minutes M` makes each M minutes); one of them alone:

    python -m bench.bench_trainee --minutes 30                       (200 Hz, with the browser)
    python -m bench.bench_trainee --minutes 10 --rate-hz 1000 --no-browser

Run `genu bench live` beside it for the load of the issue's session.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from bench.browser import CHROMIUM, UNTHROTTLED_ARGS
from bench.live_stack import _session, _Stack
from bench.pair_stack import ControllerPair, HeartbeatConsole
from controller.link.client import LinkClient
from controller.link.messages import CommandKind
from controller.link.subscriber import TelemetrySubscriber

Figure = dict[str, Any]

#: The heartbeat consumer's EMCY code as the controller logs it.
HEARTBEAT_EMCY = "0x8130"


def _figure(figure: str, value: float, unit: str, condition: str) -> Figure:
    return {
        "bench": "trainee",
        "figure": figure,
        "value": value,
        "unit": unit,
        "condition": condition,
        "anchor": "issue 17: must be",
        "anchor_value": 0,
    }


def _browser(stack: _Stack, session_id: int, stop: threading.Event) -> str:
    """The live session screen with its 3D view until `stop`; the page's WebGL renderer."""
    from playwright.sync_api import sync_playwright

    from bench.bench_live import WEBGL_RENDERER_JS

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=UNTHROTTLED_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=stack.base_url)
            page = context.new_page()
            page.set_default_timeout(60_000)
            page.goto("/")
            page.get_by_label("User name").fill(stack.username)
            page.get_by_label("Password").fill(stack.password)
            page.get_by_role("button", name="Sign in").click()
            page.get_by_role("heading", name="Patients", exact=True).wait_for()
            page.goto(f"/#/sessions/{session_id}/live")
            page.get_by_test_id("knee-view").wait_for()
            renderer = str(page.evaluate(WEBGL_RENDERER_JS))
            while not stop.is_set():
                page.wait_for_timeout(500)
            return renderer
        finally:
            browser.close()


def run(seconds: float = 120.0, rate_hz: float = 200.0, browser: bool = True) -> list[Figure]:
    trips: Counter[str] = Counter()
    overruns = 0
    seqs: set[int] = set()
    with tempfile.TemporaryDirectory(prefix="genu-bench-trainee-") as tmp:
        workdir = Path(tmp)
        rate_env = {"GENU_LOOP_RATE_HZ": str(rate_hz)}
        stack: _Stack | ControllerPair = (
            _Stack(workdir, rate_env) if browser else ControllerPair(workdir, rate_env)
        )
        stop = threading.Event()
        console: HeartbeatConsole | None = None
        link: LinkClient | None = None
        telemetry: TelemetrySubscriber | None = None
        renderer = "none"
        try:
            with ThreadPoolExecutor(1, thread_name_prefix="bench-trainee-browser") as pool:
                shown = None
                if isinstance(stack, _Stack):
                    session_id = _session(stack.base_url, stack.username, stack.password)
                    shown = pool.submit(_browser, stack, session_id, stop)
                console = HeartbeatConsole(stack.endpoints)
                link = LinkClient(stack.endpoints)
                telemetry = TelemetrySubscriber(stack.endpoints.telemetry)

                def enable() -> None:
                    assert link is not None
                    link.request(CommandKind.SET_MODE, {"mode": "transparent"}, timeout_s=2.0)
                    link.request(CommandKind.ENABLE, None, timeout_s=2.0)

                time.sleep(1.0)  # the browser's first page load and the console's first beat
                enable()
                faulted = False
                load_max = 0.0
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    if shown is not None and shown.done():
                        renderer = shown.result()  # the browser ended early: its error ends the run
                    load_max = max(load_max, os.getloadavg()[0])
                    for s in telemetry.receive(0.05):
                        seqs.add(s.seq)
                        overruns += s.overrun
                        if s.fault and not faulted:
                            trips[s.fault] += 1
                        faulted = bool(s.fault)
                    if faulted:
                        link.request(CommandKind.RESET_FAULT, None, timeout_s=2.0)
                        enable()
                stop.set()
                if shown is not None:
                    renderer = shown.result()
            seqs.update(s.seq for s in telemetry.fill_gaps(link))
        finally:
            stop.set()
            for closing in (console, telemetry, link):
                if closing is not None:
                    closing.close()
            stack.close()
        log = (workdir / "controller.log").read_text(errors="replace")
    heartbeat_lines = sum(HEARTBEAT_EMCY in line for line in log.splitlines())
    stale = trips.pop("feedback_stale", 0)
    emcy = trips.pop("drive_emcy", 0)
    heartbeat = trips.pop("drive_heartbeat_lost", 0)
    others = sum(trips.values())
    lost = (max(seqs) - min(seqs) + 1 - len(seqs)) if seqs else 0
    with_browser = f"chromium headless on the live screen with the 3D view (WebGL: {renderer})"
    condition = (
        f"{seconds / 60:.1f} min, {rate_hz:.0f} Hz, walking simulated patient in transparent mode, "
        f"{with_browser if browser else 'no browser'}; highest load average {load_max:.1f}"
    )
    return [
        _figure("feedback_stale trips", stale, "count", condition),
        _figure("drive EMCY trips", emcy, "count",
                f"{condition}; {heartbeat_lines} controller log lines name EMCY {HEARTBEAT_EMCY}, the drive's"
                " consumer missing the controller's heartbeat"),
        _figure("drive heartbeat lost trips", heartbeat, "count", condition),
        _figure("other trips", others, "count", f"{condition}; codes {sorted(trips)}"),
        _figure("loop overruns", overruns, "count", condition),
        _figure("samples lost", lost, "count", condition),
    ]


if __name__ == "__main__":
    from bench.cli import format_table

    parser = argparse.ArgumentParser(prog="bench_trainee", description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=2.0)
    parser.add_argument("--rate-hz", type=float, default=200.0)
    parser.add_argument("--no-browser", action="store_true")
    options = parser.parse_args()
    print(format_table(run(options.minutes * 60.0, options.rate_hz, not options.no_browser)))
    sys.exit(0)
