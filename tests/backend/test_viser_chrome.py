"""The style sheet on viser's page (backend/viser_chrome.py): put at the end of the page's head, the
page encoded as viser sent it; viser's own page (as its server answers) takes it."""

from __future__ import annotations

import gzip
import socket

import httpx
import pytest

from backend.viser_chrome import VIEW_STYLE_CSS, ViewPageError, styled_view_page
from backend.viser_scene import KneeScene

PAGE = b"<!doctype html><html><head><title>Viser</title></head><body><style></style></body></html>"
STYLE = f"<style>{VIEW_STYLE_CSS}</style>".encode()


def test_the_style_sheet_ends_the_head_in_either_encoding() -> None:
    plain = styled_view_page(PAGE, "identity")
    assert plain == PAGE.replace(b"</head>", STYLE + b"</head>")
    assert gzip.decompress(styled_view_page(gzip.compress(PAGE), "gzip")) == plain


def test_a_page_without_a_head_is_refused() -> None:
    with pytest.raises(ViewPageError):
        styled_view_page(b"<html><body>no head</body></html>", "identity")


def test_viser_s_own_page_takes_it() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    with (
        KneeScene(port, start_render_thread=False) as scene,
        httpx.stream("GET", scene.url, headers={"accept-encoding": "gzip"}) as answer,
    ):
        raw = b"".join(answer.iter_raw())  # as viser encoded it
        status, encoding = answer.status_code, answer.headers["content-encoding"]
    assert status == 200 and encoding == "gzip"
    styled = gzip.decompress(styled_view_page(raw, encoding))
    head = styled[: styled.index(b"</head>")]
    assert head.endswith(STYLE) and b"<title>Viser</title>" in head
