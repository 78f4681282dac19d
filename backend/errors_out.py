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
    400: _error("the body is not JSON (or not of the declared content type)"),
    401: _error("not logged in, or the login expired"),
    403: _error("this role may not do this, or the CSRF or origin check failed"),
    404: _error("no such record, or not visible to this user"),
    405: _error("this path does not take this method (the Allow header names those it takes)"),
    409: _error("refused in the current state (by the console or the controller)"),
    422: _error("bad input: each refused field with its limit"),
    413: _error("the request body is over the limit (max_request_body_bytes)"),
    429: _error("too many failed logins; try again later"),
    503: _error("the controller or the simulator does not answer"),
}
