"""Search that finds a name however it is typed: "orsted" finds Ørsted, "muller" finds Müller.

Both sides are transliterated to ASCII (anyascii: ø -> o, ß -> ss, ł -> l, é -> e) and case-folded.
"""

from __future__ import annotations

from anyascii import anyascii


def fold(text: str) -> str:
    return anyascii(text).casefold()


def matches(query: str, *fields: str | None) -> bool:
    """Whether the folded query is part of any folded field."""
    wanted = fold(query)
    return any(wanted in fold(f) for f in fields if f)
