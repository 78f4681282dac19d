"""Checks every console e2e test can make: no developer language on screen (nor in the 3D view's
frame: none of the viewer's own developer chrome), and a layout that holds at the three screen sizes
the clinics use (screenshots of each into docs/img/)."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

#: Strings a therapist should never read on the console: validation internals, fault codes, hex
#: error codes, drive states, server paths. The engineer's detail lines (`.detail`) keep the codes.
DEVELOPER_LANGUAGE = (
    "String should",
    "Input should",
    "Value error",
    "Traceback",
    "_lost",
    "_limit",
    "0x",
    "operation_enabled",
    "switch_on_disabled",
    "variable_impedance",
    # A session's stored states where its words belong ("Ended by STOP", "Finished", "Prepared").
    "aborted",
    "/home/",
    "/work/",
    "/tmp/",
    "/var/",
    ".json",
    "ws://",
    "Dev Settings",
    "Software WebGL",
    "Fault: ",
    "drive state:",
    "undefined",
    "NaN",
    "[object Object]",
)

#: A number in exponent form ("1.8e+09", "5e-05"): digits, e, signed digits (not "torque-0.9"), a
#: number of its own (not the "2e3" within a pseudonym's hex digits, "P-f1793eb212e3").
EXPONENT = re.compile(r"(?<![\w.])\d+(?:\.\d+)?e[+-]?\d+\b")

#: A program's names: snake_case identifiers ("operation_enabled", "torque_limit", "stored_in").
IDENTIFIER = re.compile(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b")

#: The screen sizes of the clinic's laptops and tablets.
SIZES = ((1366, 768), (1280, 800), (1024, 768))
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
#: The screens whose layout the browser tests check and shoot at every size, into
#: docs/img/console-{screen}-{width}x{height}.png (the README links each).
SCREENS = ("new-session", "live", "stop", "review", "patient-progress")


def screenshot_path(screen: str, width: int, height: int) -> Path:
    return DOCS_IMG / f"console-{screen}-{width}x{height}.png"


_VISIBLE_TEXT = """() => {
  const copy = document.body.cloneNode(true);
  copy.querySelectorAll('.detail, script, style, iframe, [hidden]').forEach((e) => e.remove());
  return copy.innerText || copy.textContent || '';
}"""

_OVERLAPS = """() => {
  const out = [];
  if (document.documentElement.scrollWidth > window.innerWidth + 1) {
    // Name the innermost elements past the right edge, so that a failure says what to fix.
    const past = [...document.querySelectorAll('body *')].filter(
      (e) => e.getBoundingClientRect().right > window.innerWidth + 1 &&
        ![...e.children].some((c) => c.getBoundingClientRect().right > window.innerWidth + 1));
    const names = past.slice(0, 3).map(
      (e) => e.tagName.toLowerCase() + (e.className ? '.' + String(e.className).split(' ').join('.') : ''));
    const wide = document.documentElement.scrollWidth;
    out.push(`page scrolls sideways: ${wide} > ${window.innerWidth} (${names.join(', ')})`);
  }
  for (const el of document.querySelectorAll('main input, main select, main textarea, main button')) {
    const box = el.closest('.card, fieldset, .notice');
    if (!box || el.offsetParent === null) continue;
    const r = el.getBoundingClientRect(), b = box.getBoundingClientRect();
    if (r.right > b.right + 1 || r.left < b.left - 1)
    {
      const name = el.id || el.getAttribute('aria-label') || el.textContent.trim().slice(0, 30);
      const px = Math.round(Math.max(r.right - b.right, b.left - r.left));
      out.push(`${el.tagName.toLowerCase()} ${name} runs ${px} px out of its box`);
    }
  }
  return out;
}"""


def developer_language(page: Any) -> list[str]:
    """The developer strings on the page now (outside the engineer's detail lines)."""
    return developer_words(page.evaluate(_VISIBLE_TEXT))


def developer_words(text: str) -> list[str]:
    """The developer strings in `text` (a screen's, a report's), each with the words beside it."""

    def around(at: int, length: int) -> str:  # the words beside it say where on the screen it is
        return " ".join(text[max(at - 30, 0) : at + length + 30].split())

    found = [f"{s!r} in '{around(text.index(s), len(s))}'" for s in DEVELOPER_LANGUAGE if s in text]
    names = [f"{m.group()!r} in '{around(m.start(), len(m.group()))}'" for m in IDENTIFIER.finditer(text)]
    exponents = [f"{m.group()!r} in '{around(m.start(), len(m.group()))}'" for m in EXPONENT.finditer(text)]
    return found + names + exponents


def assert_plain(page: Any, where: str) -> None:
    found = developer_language(page)
    assert not found, f"developer language on the {where} screen: {found}"


def check_layout(page: Any, name: str) -> list[Path]:
    """At each size: nothing runs out of its box or makes the page scroll sideways; the STOP button
    stays in view; a screenshot of the screen's top into docs/img/. The viewport is restored
    afterwards (the scroll position is not)."""
    assert name in SCREENS, f"{name!r} is not one of the screens the README shows: {SCREENS}"
    before = page.viewport_size
    shots = []
    try:
        for width, height in SIZES:
            page.set_viewport_size({"width": width, "height": height})
            page.wait_for_timeout(300)  # the resize's layout and the charts' redraw, not a state
            overlaps = page.evaluate(_OVERLAPS)
            assert not overlaps, f"{name} at {width}x{height}: {overlaps}"
            stop = page.get_by_test_id("estop").bounding_box()
            assert stop is not None and stop["x"] + stop["width"] <= width and stop["y"] >= 0, (name, stop)
            DOCS_IMG.mkdir(parents=True, exist_ok=True)
            path = screenshot_path(name, width, height)
            page.evaluate("window.scrollTo(0, 0)")  # the screen from its top, as it opens
            page.wait_for_timeout(100)  # the scroll's repaint, not a state
            page.screenshot(path=str(path))
            shots.append(path)
    finally:
        if before:
            page.set_viewport_size(before)
    return shots


#: Words of the 3D viewer's own developer chrome (viser's toasts and its configuration panel: the
#: server's address, Dev Settings), in the frame's text or in its fields.
VIEWER_CHROME = ("Software WebGL", "WebGL is running", "WebGL unavailable", "Dev Settings", "ws://", "wss://")

#: Whether a pointer reaches element `e` now: a box on screen, on top at its centre.
_ON_TOP = """const onTop = (e) => {
  const r = e.getBoundingClientRect();
  if (r.width < 1 || r.height < 1) return false;
  const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
  return hit !== null && (hit === e || e.contains(hit));
};"""

#: The frame's text and the values of the fields one can reach (a hidden field's value is not shown).
_VIEWER_WORDS = f"""() => {{ {_ON_TOP}
  const fields = [...document.querySelectorAll('input, textarea')].filter(onTop).map((e) => e.value);
  return [document.body.innerText, ...fields].join('\\n');
}}"""

#: The controls a pointer can reach now, each marked with its number for `_CLICK`; their names.
_REACHABLE = f"""() => {{ {_ON_TOP}
  const controls = [...document.querySelectorAll('button, [role=button], a[href]')].filter(onTop);
  controls.forEach((e, i) => {{ e.dataset.genuProbe = String(i); }});
  return controls.map((e) => e.getAttribute('aria-label') || e.textContent.trim());
}}"""

#: Clicks the control marked `i` if it is still there; whether it was.
_CLICK = """(i) => {
  const e = document.querySelector(`[data-genu-probe="${i}"]`);
  if (e) e.click();
  return e !== null;
}"""

_CAPTION = f"""() => {{ {_ON_TOP}
  const e = document.querySelector('.genu-knee-readout');
  if (!e) return null;
  const r = e.getBoundingClientRect();
  return {{ box: [r.left, r.top, r.right, r.bottom], width: window.innerWidth, height: window.innerHeight,
           clipped: e.scrollHeight > e.clientHeight + 1 || e.scrollWidth > e.clientWidth + 1,
           onTop: onTop(e), text: e.innerText }};
}}"""


def _viewer_chrome(frame: Any) -> list[str]:
    words = frame.evaluate(_VIEWER_WORDS)
    return [w for w in VIEWER_CHROME if w in words]


def _whole(caption: dict[str, Any]) -> bool:
    left, top, right, bottom = caption["box"]
    inside = left >= 0 and top >= 0 and right <= caption["width"] + 0.5 and bottom <= caption["height"] + 0.5
    return bool(inside and not caption["clipped"] and caption["onTop"])


def check_view_chrome(frame: Any) -> None:
    """Inside the 3D view (`frame`, a playwright Frame): none of the viewer's developer notices or
    controls shows, while it connects neither; the read-out's caption lies whole and uncovered
    within the frame; and none of the controls a pointer can reach opens the viewer's developer
    controls (each is clicked, then clicked again to put the panel back)."""
    deadline = time.monotonic() + 30.0  # a loaded machine's software WebGL page connects in seconds
    while True:  # until the caption is whole: the panel slides in once the page has connected
        shown, caption = _viewer_chrome(frame), frame.evaluate(_CAPTION)
        assert not shown, f"the 3D view shows the viewer's own developer chrome: {shown}"
        if (caption is not None and _whole(caption)) or time.monotonic() > deadline:
            break
        frame.wait_for_timeout(200)
    assert caption is not None, "the 3D view shows no read-out"
    assert _whole(caption), f"the 3D view's caption is not whole: {caption}"
    for i, name in enumerate(frame.evaluate(_REACHABLE)):
        if not frame.evaluate(_CLICK, i):
            continue
        frame.wait_for_timeout(300)  # the panel's own transition, not a state
        opened = _viewer_chrome(frame)
        frame.evaluate(_CLICK, i)
        assert not opened, f"the 3D view's control {name!r} opens the viewer's developer chrome: {opened}"
