"""Checks every console e2e test can make: no developer language on screen, and a layout that holds
at the three screen sizes the clinics use (screenshots of each into docs/img/)."""

from __future__ import annotations

import re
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

#: A number in exponent form ("1.8e+09", "5e-05"): a digit, e, a signed digit (not "torque-0.9").
EXPONENT = re.compile(r"\de[+-]?\d")

#: A program's names: snake_case identifiers ("operation_enabled", "torque_limit", "stored_in").
IDENTIFIER = re.compile(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b")

#: The screen sizes of the clinic's laptops and tablets.
SIZES = ((1366, 768), (1280, 800), (1024, 768))
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"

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
    text = page.evaluate(_VISIBLE_TEXT)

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
    stays in view; a screenshot into docs/img/. The viewport is restored afterwards."""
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
            path = DOCS_IMG / f"console-{name}-{width}x{height}.png"
            page.screenshot(path=str(path))
            shots.append(path)
    finally:
        if before:
            page.set_viewport_size(before)
    return shots
