"""Text fields and integers of the API's requests: no control characters (NUL, escapes, bell...) in
what is stored, and no number given as text.

One-line fields (names, record numbers, reasons) take none; free text (notes, diagnosis) also takes
tab and line breaks. The rule is a pattern, so the OpenAPI schema states it.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BeforeValidator, StringConstraints

ONE_LINE_PATTERN = r"^[^\x00-\x1f\x7f]*$"
FREE_TEXT_PATTERN = r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$"


#: A string of printable characters only (lengths as each field's Field says).
OneLine = Annotated[str, StringConstraints(pattern=ONE_LINE_PATTERN)]
#: Printable characters, tabs and line breaks.
FreeText = Annotated[str, StringConstraints(pattern=FREE_TEXT_PATTERN)]


def _not_text_or_bool(value: object) -> object:
    # JSON's 3.0 is an integer to JSON Schema (and to OpenAPI), "3" and true are not.
    if isinstance(value, (str, bytes, bool)):
        raise ValueError("must be a JSON integer, not a string or a boolean")
    return value


#: An integer as JSON Schema means it: 3 or 3.0, never "3" or true.
JsonInt = Annotated[int, BeforeValidator(_not_text_or_bool)]
