"""The Viser 3D knee view in the browser, on the whole system (simulated EPOS, controller, backend):
it renders and moves with the knee, the angle it shows is the telemetry's, it shows none of the viewer's
developer chrome (live and replay) and its caption whole, it can be hidden (and the
browser remembers that), and a recorded session replays under the review screen's time slider.
Screenshots in test-artifacts/e2e/."""

from __future__ import annotations

import io
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import ARTIFACTS, Backend, login
from tests.e2e.plain_words import check_view_chrome

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

#: Records the console's own live telemetry (seq -> knee angle in degrees) as the page receives it.
RECORD_LIVE_JS = """
(() => {
  if (window.top !== window) return;  // the console only, not the 3D view's frame
  // The console's live socket lives in a Web Worker, which hands the page its parsed messages.
  const Real = window.Worker;
  const live = { angle: new Map() };
  window.__live = live;
  window.Worker = class extends Real {
    constructor(url, options) {
      super(url, options);
      this.addEventListener('message', (ev) => {
        const batch = ev.data;
        if (!batch || batch.type !== 'messages') return;
        for (const m of batch.messages) {
          if (m.type !== 'telemetry') continue;
          for (const s of m.samples) live.angle.set(s.seq, s.knee_angle_deg);
        }
        if (live.angle.size > 20000) {
          for (const k of [...live.angle.keys()].slice(0, 10000)) live.angle.delete(k);
        }
      });
    }
  };
})();
"""
#: The telemetry samples next to `seq` the page has: [[seq, angle], ...] of the nearest below and above.
NEIGHBOURS_JS = """
(seq) => {
  let below = null, above = null;
  for (const [k, v] of window.__live.angle) {
    if (k <= seq && (below === null || k > below[0])) below = [k, v];
    if (k >= seq && (above === null || k < above[0])) above = [k, v];
  }
  return [below, above];
}
"""
#: The read-out's words stay, but hidden for screenshots: only the 3D canvas may make them differ.
HIDE_READOUT_CSS = ".genu-knee-readout { visibility: hidden !important; }"


@contextmanager
def _api(stack: Backend) -> Iterator[httpx.Client]:
    """The clinician's API session beside the browser's (setup and checks the screen does not do)."""
    with httpx.Client(base_url=stack.base_url, headers={"Origin": stack.base_url}, timeout=20) as client:
        client.headers["X-Genu-CSRF"] = login(client, "clinician")
        yield client


def _behaviour(client: httpx.Client, behaviour: str) -> None:
    r = client.post("/api/sim/behaviour", json={"behaviour": behaviour, "params": {}})
    assert r.status_code == 200, r.text


def _changed_fraction(png_a: bytes, png_b: bytes) -> float:
    from PIL import Image, ImageChops

    a = Image.open(io.BytesIO(png_a)).convert("RGB")
    b = Image.open(io.BytesIO(png_b)).convert("RGB")
    assert a.size == b.size
    histogram = ImageChops.difference(a, b).convert("L").histogram()
    changed = sum(histogram[17:])  # pixels whose grey level moved by more than 16 of 255
    return changed / (a.size[0] * a.size[1])


def _readout(frame: Any) -> dict[str, float]:
    """What the 3D view says it shows (data attributes of its read-out); `frame` a playwright Frame."""
    # One evaluation in the frame, no locator: the read-out element is replaced at every update,
    # and a locator's polling waits on the busy (software WebGL) frame's animation frames.
    values = frame.evaluate(
        """() => {
             const e = document.querySelector('.genu-knee-readout[data-t-s]');
             return e && {seq: e.dataset.seq ?? 'nan', t_s: e.dataset.tS, angle: e.dataset.kneeAngleDeg};
           }"""
    )
    assert values, "the 3D view shows no read-out"
    return {k: float(v) for k, v in values.items()}


def _view_shot(page: Any, view: Any) -> bytes:
    """A screenshot of the 3D view's box, taken by the page (the busy WebGL frame is not asked)."""
    box = view.bounding_box()
    assert box is not None, "the 3D view has no box on screen"
    shot: bytes = page.screenshot(clip=box, timeout=60_000)
    return shot


def _hide_readout(frame: Any) -> None:
    frame.evaluate(
        "(c) => { const s = document.createElement('style'); s.textContent = c; document.head.append(s) }",
        HIDE_READOUT_CSS,
    )


def test_live_view_renders_moves_and_shows_the_telemetry_angle(stack_console: Any) -> None:
    console, page = stack_console, stack_console.page
    with _api(console.backend) as api:
        _behaviour(api, "walker")
        try:
            session = api.post(
                "/api/sessions",
                json={
                    "patient_id": console.backend.demo_patient_id,
                    "mode": "transparent",
                    "device": "simulated",
                    "device_serial": "SIM-0001",
                },
            )
            assert session.status_code == 201, session.text
            page.add_init_script(RECORD_LIVE_JS)
            console.sign_in("clinician")
            page.goto(f"/#/sessions/{session.json()['id']}/live")
            view = page.get_by_test_id("knee-view")
            expect(view).to_be_visible(timeout=20_000)
            # The view connects to its server and shows the newest sample (walking: it changes).
            readout = page.frame_locator("[data-testid=knee-view]").locator(".genu-knee-readout[data-seq]")
            expect(readout).to_have_text(
                re.compile(r"^Knee -?\d+\.\d° · torque [+-]\d+\.\d N·m"), timeout=60_000
            )
            console.shot("20-knee-view-live")
            frame = view.element_handle().content_frame()
            check_view_chrome(frame)  # the viewer's own developer chrome: none of it, the caption whole

            # The angle the view shows is the telemetry's for that very sample (the console's live
            # stream carries every other sample: the shown one lies between its neighbours).
            for _ in range(5):
                shown = _readout(frame)
                seq = int(shown["seq"])
                deadline = time.monotonic() + 5.0
                while True:
                    below, above = page.evaluate(NEIGHBOURS_JS, seq)
                    if (below and above) or time.monotonic() > deadline:
                        break
                    page.wait_for_timeout(100)
                assert below and above, f"telemetry around seq {seq} never reached the console"
                assert above[0] - below[0] <= 10, (below, above)
                low, high = sorted((below[1], above[1]))
                assert low - 0.5 <= shown["angle"] <= high + 0.5, (shown, below, above)
                page.wait_for_timeout(300)

            # Two screenshots of the canvas differ while the knee moves. In mid-stance the knee
            # hardly moves for a few tenths of a second, so the second shot is taken until one
            # differs, within 3 s (more than two strides of the walker).
            _hide_readout(frame)
            page.wait_for_timeout(500)
            a = _view_shot(page, view)
            moved, b = 0.0, a
            deadline = time.monotonic() + 3.0
            while moved <= 0.002 and time.monotonic() < deadline:
                page.wait_for_timeout(300)
                b = _view_shot(page, view)
                moved = _changed_fraction(a, b)
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            (ARTIFACTS / "21-knee-view-a.png").write_bytes(a)
            (ARTIFACTS / "21-knee-view-b.png").write_bytes(b)
            assert moved > 0.002, f"only {moved:.4%} of the canvas changed in 3 s of walking"

            # The view is fed at its render rate, measured in the browser from the read-out's changes.
            rate_hz = frame.evaluate(
                """() => new Promise((done) => {
                     let n = 0;
                     const seen = new Set();
                     const obs = new MutationObserver(() => {
                       const r = document.querySelector('.genu-knee-readout[data-seq]');
                       if (r && !seen.has(r.dataset.seq)) { seen.add(r.dataset.seq); n += 1; }
                     });
                     const what = { subtree: true, childList: true, attributes: true, characterData: true };
                     obs.observe(document.body, what);
                     const t0 = performance.now();
                     setTimeout(() => { obs.disconnect(); done(n * 1000 / (performance.now() - t0)); }, 3000);
                   })"""
            )
            # Not a speed target (that is `genu bench live`; software WebGL on a loaded machine can
            # draw a frame a second or less): the view must be updating, not frozen.
            assert rate_hz > 0.0, "the 3D view showed no new sample in 3 s"

            # Hidden, the view's page is unloaded; the browser remembers it over a reload; shown
            # again, its page is back (that it then draws is what the checks above showed).
            toggle = page.get_by_test_id("knee-view-toggle")
            expect(toggle).to_have_text("Hide the 3D view")
            toggle.click()
            expect(view).to_have_count(0)
            expect(page.get_by_test_id("knee-view-hidden")).to_be_visible()
            page.reload()
            expect(page.get_by_test_id("knee-view-hidden")).to_be_visible(timeout=20_000)
            expect(view).to_have_count(0)
            expect(page.get_by_test_id("chart-angle")).to_be_visible()
            expect(toggle).to_have_text("Show the 3D view")
            toggle.click()
            expect(view).to_be_visible()
            expect(toggle).to_have_text("Hide the 3D view")
        finally:
            _behaviour(api, "held")


def _start_recording(api: httpx.Client, patient_id: int) -> int:
    """A transparent session started as the console starts one; a fault left by the walker (or by a
    busy machine) is reset first, as a clinician would on the device panel."""
    session = api.post(
        "/api/sessions",
        json={"patient_id": patient_id, "mode": "transparent", "device": "simulated", "device_serial": "S"},
    )
    assert session.status_code == 201, session.text
    sid = int(session.json()["id"])
    reasons = []
    for _ in range(4):
        api.post("/api/device/reset-fault")
        time.sleep(0.5)
        started = api.post(f"/api/sessions/{sid}/start")
        if started.status_code == 200:
            return sid
        reasons.append(started.text[:200])
        time.sleep(1.0)
    pytest.fail(f"the session did not start: {reasons}")


def test_review_replays_the_recorded_session_under_the_slider(stack_console: Any) -> None:
    console, page = stack_console, stack_console.page
    with _api(console.backend) as api:
        api.post("/api/device/connect", json={"device": "simulated"})
        console.sign_in("clinician")
        # The console's heartbeat (live screen open) keeps the session running while it records.
        sid = _start_recording(api, console.backend.demo_patient_id)
        page.goto(f"/#/sessions/{sid}/live")
        _behaviour(api, "walker")
        try:
            page.wait_for_timeout(5000)
        finally:
            _behaviour(api, "held")
        stopped = api.post(f"/api/sessions/{sid}/stop")
        assert stopped.status_code == 200, stopped.text
        assert stopped.json()["sample_count"] > 500

        page.goto(f"/#/sessions/{sid}")
        page.get_by_role("button", name="Replay in 3D").click()
        view = page.get_by_test_id("replay-view")
        expect(view).to_be_visible(timeout=30_000)
        replay_readout = page.frame_locator("[data-testid=replay-view]").locator(".genu-knee-readout")
        expect(replay_readout).to_have_attribute("data-seq", re.compile(r"^\d+$"), timeout=60_000)
        frame = view.element_handle().content_frame()
        slider = page.get_by_label("Replay time")
        pose_line = page.get_by_test_id("replay-pose")
        lo, hi = float(slider.get_attribute("min") or 0), float(slider.get_attribute("max") or 0)
        assert hi - lo > 4.0

        angles = []
        for fraction in (0.5, 0.6, 0.7, 0.8):
            # The range input snaps the value to its step (possibly upwards): the sought time is
            # the value it took, read back.
            target = float(
                slider.evaluate(
                    """(el, v) => {
                         const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
                         set.call(el, String(v));
                         el.dispatchEvent(new Event('input', { bubbles: true }));
                         return Number(el.value);
                       }""",
                    lo + fraction * (hi - lo),
                )
            )
            _wait_for_pose_near(page, pose_line, target, tolerance_s=0.05)
            shown_t = float(pose_line.get_attribute("data-t-s") or "nan")  # the controller's clock
            # The 3D view shows the sought sample: its read-out names the same time and angle ...
            expect(replay_readout).to_have_attribute("data-t-s", f"{shown_t:.4f}", timeout=15_000)
            shown = _readout(frame)
            # ... and that angle is the recorded sample's.
            seq = int(shown["seq"])
            recorded = api.get(
                f"/api/sessions/{sid}/samples", params={"from_seq": seq, "to_seq": seq, "max_points": 2}
            ).json()["samples"]
            assert len(recorded) == 1 and recorded[0]["t_s"] == pytest.approx(shown["t_s"], abs=1e-3)
            assert shown["angle"] == pytest.approx(recorded[0]["knee_angle_deg"], abs=0.01)
            angles.append(shown["angle"])
        # The walker moved the knee over the recording (a stride is about a second): so did the view.
        assert max(angles) - min(angles) > 2.0, angles
        # Last: its check clicks every control a pointer can reach in the view, the panel's among them.
        check_view_chrome(frame)


def _wait_for_pose_near(page: Any, pose_line: Any, target_s: float, *, tolerance_s: float) -> float:
    """The session time of the pose the review screen reports, once it is the sought one (the last
    kept sample at or before the slider's time: within one replay sample, 20 ms at 50 per s)."""
    deadline = time.monotonic() + 15.0
    shown = float("nan")
    while time.monotonic() < deadline:
        shown = float(pose_line.get_attribute("data-session-t-s") or "nan")
        if target_s - tolerance_s <= shown <= target_s + 1e-6:
            return shown
        page.wait_for_timeout(100)
    raise AssertionError(f"the review shows the pose at {shown} s, not near the sought {target_s:.3f} s")
