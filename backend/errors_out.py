"""The error answers every API route may give, declared in the OpenAPI schema.

`detail` is a sentence, or (422) a list naming each refused field (`loc`) and its limit (`msg`).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


class FieldError(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class ErrorOut(BaseModel):
    detail: str | list[FieldError]


def _error(description: str) -> dict[str, Any]:
    return {"model": ErrorOut, "description": description}


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: _error("not logged in, or the login expired"),
    403: _error("this role may not do this, or the CSRF or origin check failed"),
    404: _error("no such record, or not visible to this user"),
    409: _error("refused in the current state (by the console or the controller)"),
    422: _error("bad input: each refused field with its limit"),
    429: _error("too many failed logins; try again later"),
    503: _error("the controller or the simulator does not answer"),
}
