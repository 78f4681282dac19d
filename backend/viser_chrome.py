"""The 3D view's page as the console frames it: viser's page with a style sheet that takes away the
viewer's developer chrome.

viser's panel (which carries the view's read-out and the replay slider) has a toggle in its title
bar ("Configuration & diagnostics") that opens the viewer's own controls: the server's ws://
address as an editable field, Dev Settings, the scene tree; the panel shows those same controls
while the page connects, before the read-out arrives. Its toasts ("Software WebGL rendering
detected", "WebGL unavailable") cover the view. viser 1.1.1 has no option for any of these
(`configure_theme` sets the layout, width, colours, logo and share button, the deprecated
`control_layout` only docks the panel, `main_panel` only places it), so the backend adds a style sheet
to the page it forwards (backend/viser_proxy.py), in place from the first paint. The console says in
its own words when the browser draws 3D in software or not at all (frontend/src/components/KneeView.tsx).
tests/e2e/test_knee_view.py and the therapy session test check, in chromium, that none of it shows and
that nothing a pointer can reach in the view opens it.
"""

from __future__ import annotations

import functools
import gzip

#: The parts of viser's page hidden: the toggle to its configuration (found by the Tabler icon it
#: draws, "adjustments"), the configuration itself (the stack holding its server-address field, the
#: panel's only text field: the view's own panel has none), and its notification layer (viser's
#: toasts; the view sends none of its own).
#: Child combinators only: the browser then re-matches a rule when those very children change, not
#: at every change below (viser rewrites its panel and scene tree many times a second).
VIEW_STYLE_CSS = (
    ".mantine-ActionIcon-root:has(> .mantine-ActionIcon-icon > .tabler-icon-adjustments),"
    " .mantine-Stack-root:has(> .mantine-TextInput-root),"
    " .mantine-Notifications-root { display: none !important; }"
)
_STYLE = f"<style>{VIEW_STYLE_CSS}</style>".encode()
_HEAD_END = b"</head>"


class ViewPageError(ValueError):
    """viser's page is not the HTML this module expects (no </head>)."""


@functools.lru_cache(maxsize=4)  # viser's page is the same on every load; compressing it costs ~30 ms
def styled_view_page(body: bytes, content_encoding: str) -> bytes:
    """viser's page (`body`, as encoded by viser: "gzip" or "identity") with the style sheet at the
    end of its head, encoded the same way."""
    gzipped = content_encoding == "gzip"
    html = gzip.decompress(body) if gzipped else body
    at = html.rfind(_HEAD_END)
    if at < 0:
        raise ViewPageError("viser's page has no </head> to put the console's style sheet in")
    styled = html[:at] + _STYLE + html[at:]
    return gzip.compress(styled, compresslevel=6) if gzipped else styled
