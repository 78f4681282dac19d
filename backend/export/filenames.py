"""Content-Disposition for exports in any script (RFC 6266 with the RFC 5987 `filename*` parameter).

A record number may be "患者-1" or "Łódź": HTTP header values are Latin-1 at most, so the name goes
out twice, percent-encoded UTF-8 in `filename*` (which browsers prefer) and an ASCII fallback in
`filename` for the few clients that only read that.
"""

from __future__ import annotations

import unicodedata
from urllib.parse import quote


def ascii_fallback(name: str) -> str:
    """The name in printable ASCII: accents dropped where Unicode can (Ł stays "_"), the rest "_"."""
    folded = "".join(
        unicodedata.normalize("NFKD", c).encode("ascii", "ignore").decode("ascii") or "_" for c in name
    )
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in folded)


def content_disposition(name: str) -> str:
    """`attachment` with an ASCII `filename` and the exact UTF-8 name in `filename*`."""
    return f"attachment; filename=\"{ascii_fallback(name)}\"; filename*=UTF-8''{quote(name, safe='')}"
