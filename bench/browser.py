"""Debian chromium as the browser tests and the browser benchmarks launch it (through playwright's
`executable_path`; playwright's own browsers are never installed)."""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
#: Without a GPU, --disable-gpu leaves WebGL to SwiftShader. Mesa's llvmpipe instead
#: (--use-gl=angle --use-angle=gl-egl) was slower on the 2-core test machine: in `genu bench live`
#: 9 chart frames per second and a 3D view at 2-3 Hz, against 38 and 17 for SwiftShader in the same
#: session.
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: For measurements: a headless page counts as a background tab, and without these its timers run
#: at 1 Hz and its frames stop.
UNTHROTTLED_ARGS = [
    *CHROMIUM_ARGS,
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]
