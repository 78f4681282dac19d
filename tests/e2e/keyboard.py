"""Keyboard access: Tab from the top of a screen reaches every control a pointer can use, the 3D
view's frame as one stop (tests/e2e/test_keyboard.py for the static screens, the whole-therapy-session
test for the live, stop and review screens)."""

from __future__ import annotations

from typing import Any

#: Every control a pointer can use, numbered in document order (the 3D view's frame is one stop).
_MARK_CONTROLS = """() => {
  const all = [...document.querySelectorAll(
    'a[href], button, input, select, textarea, iframe, [tabindex]:not([tabindex="-1"])')];
  const shown = all.filter((e) => !e.disabled && e.getAttribute('tabindex') !== '-1'
    && e.getClientRects().length > 0 && getComputedStyle(e).visibility !== 'hidden'
    && !e.closest('dialog:not([open])'));
  const names = [];
  shown.forEach((e, i) => {
    e.dataset.kbd = String(i);
    // A radio group is one Tab stop; the arrow keys move within it.
    const group = e.type === 'radio' ? `radio:${e.name}` : String(i);
    names.push([group, e.dataset.testid || e.getAttribute('aria-label') || e.id
      || (e.textContent || '').trim().slice(0, 40) || e.tagName]);
  });
  return names;
}"""

_FOCUSED = """() => { const e = document.activeElement;
  if (!e || e === document.body) return null;
  return e.type === 'radio' ? `radio:${e.name}` : (e.dataset.kbd ?? `unmarked:${e.tagName}`); }"""


#: Tab from the top of the page, wherever the last click left the focus: a mark that is no Tab stop
#: of its own, focused at the start of the page (removed once Tab has moved on).
_FROM_THE_TOP = """() => {
  document.activeElement?.blur();
  const mark = document.createElement('span');
  mark.tabIndex = -1;
  mark.dataset.tabStart = '';
  document.body.prepend(mark);
  mark.focus({ preventScroll: true });
  window.scrollTo(0, 0);
}"""


def _tab_stops(page: Any) -> tuple[dict[str, str], list[str]]:
    """Tab from the top of the page until focus comes round again; the controls there are and the
    Tab stops reached, in order."""
    controls = dict(page.evaluate(_MARK_CONTROLS))
    page.evaluate(_FROM_THE_TOP)
    reached: list[str] = []
    # Inside the 3D view's frame Tab moves through the viewer's own controls while the page's focus
    # stays on the frame: those presses count, the frame is one stop.
    for _ in range(2 * len(controls) + 40):
        page.keyboard.press("Tab")
        now = page.evaluate(_FOCUSED)
        if now is None or (reached and now == reached[0]):
            break
        if not reached or now != reached[-1]:
            reached.append(now)
    page.evaluate("() => document.querySelectorAll('[data-tab-start]').forEach((e) => e.remove())")
    return controls, reached


def tab_through(page: Any, where: str) -> list[str]:
    """Every control on the screen now is a Tab stop; the stops reached, in order."""
    controls, reached = _tab_stops(page)
    missed = {k: v for k, v in controls.items() if k not in reached}
    assert not missed, f"not reachable by Tab on {where}: {sorted(missed.values())}"
    return reached
