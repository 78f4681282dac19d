"""The README links every screenshot the browser tests refresh (tests/e2e/plain_words.py
`check_layout`), and each file is there at the size its name gives."""

from __future__ import annotations

import struct
from pathlib import Path

from tests.e2e.plain_words import SCREENS, SIZES, screenshot_path

ROOT = Path(__file__).resolve().parents[1]


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", f"{path} is not a PNG"
    width, height = struct.unpack(">II", head[16:24])
    return width, height


def test_the_readme_links_each_screen_at_each_size() -> None:
    readme = (ROOT / "README.md").read_text()
    for screen in SCREENS:
        for width, height in SIZES:
            path = screenshot_path(screen, width, height)
            assert f"]({path.relative_to(ROOT).as_posix()})" in readme, path.name
            assert _png_size(path) == (width, height), path.name
