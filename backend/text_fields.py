"""Text fields of the API's requests: no control characters (NUL, escapes, bell...) in what is stored.

One-line fields (names, record numbers, reasons) take none; free text (notes, diagnosis) also takes
tab and line breaks. The rule is a pattern, so the OpenAPI schema states it.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import StringConstraints

ONE_LINE_PATTERN = r"^[^\x00-\x1f\x7f]*$"
FREE_TEXT_PATTERN = r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f]*$"


#: A string of printable characters only (lengths as each field's Field says).
OneLine = Annotated[str, StringConstraints(pattern=ONE_LINE_PATTERN)]
#: Printable characters, tabs and line breaks.
FreeText = Annotated[str, StringConstraints(pattern=FREE_TEXT_PATTERN)]
