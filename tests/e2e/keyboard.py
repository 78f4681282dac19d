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

#: From here on the page notes each Tab stop the focus reaches (the 3D view's frame as one: focus
#: moving into it blurs the page's window, whose active element is then the frame).
_RECORD = """() => {
  const key = (e) => !e || e === document.body ? null
    : e.type === 'radio' ? `radio:${e.name}` : (e.dataset.kbd ?? `unmarked:${e.tagName}`);
  const seen = window.__tabStops = [];
  const note = () => { const k = key(document.activeElement);
    if (k !== null && seen[seen.length - 1] !== k) seen.push(k); };
  document.addEventListener('focusin', note, true);
  window.addEventListener('blur', note);
  window.__tabStopsOff = () => { document.removeEventListener('focusin', note, true);
    window.removeEventListener('blur', note); };
}"""

#: Whether the focus has left the page or come round to the first stop again.
_ROUND = """() => { const seen = window.__tabStops, e = document.activeElement;
  return (!e || e === document.body) || (seen.length > 1 && seen.indexOf(seen[0], 1) > 0); }"""

#: Tab from the top of the page, wherever the last click left the focus: a mark that is no Tab stop
#: of its own, focused at the start of the page (removed afterwards).
_FROM_THE_TOP = """() => {
  document.activeElement?.blur();
  const mark = document.createElement('span');
  mark.tabIndex = -1;
  mark.dataset.tabStart = '';
  document.body.prepend(mark);
  mark.focus({ preventScroll: true });
  window.scrollTo(0, 0);
}"""

_CLEAN_UP = """() => { window.__tabStopsOff?.();
  document.querySelectorAll('[data-tab-start]').forEach((e) => e.remove()); }"""

#: Tab presses between two looks at where the focus is (each look is a round trip to the page).
_BATCH = 8


def _tab_stops(page: Any) -> tuple[dict[str, str], list[str]]:
    """Tab from the top of the page until the focus leaves it or comes round again; the controls
    there are and the Tab stops reached, in order."""
    controls = dict(page.evaluate(_MARK_CONTROLS))
    page.evaluate(_FROM_THE_TOP)
    page.evaluate(_RECORD)
    try:
        # Inside the 3D view's frame Tab moves through the viewer's own controls while the page's
        # focus stays on the frame: hence the presses to spare.
        for _ in range(0, 2 * len(controls) + 40, _BATCH):
            for _ in range(_BATCH):
                page.keyboard.press("Tab")
            if page.evaluate(_ROUND):
                break
        seen: list[str] = page.evaluate("window.__tabStops")
    finally:
        page.evaluate(_CLEAN_UP)
    again = seen.index(seen[0], 1) if seen and seen[0] in seen[1:] else len(seen)
    return controls, seen[:again]


def tab_through(page: Any, where: str) -> list[str]:
    """Every control on the screen now is a Tab stop; the stops reached, in order."""
    controls, reached = _tab_stops(page)
    missed = {k: v for k, v in controls.items() if k not in reached}
    assert not missed, f"not reachable by Tab on {where}: {sorted(missed.values())}"
    return reached
