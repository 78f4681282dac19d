"""Response models shared by several routers: the OpenAPI schema (and the console's generated
client) describes every response through them."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


class OkOut(BaseModel):
    """An action that was carried out (logout, emergency stop)."""

    ok: bool


class CommandOut(BaseModel):
    """A controller command the controller accepted, with its reply's data (command-specific)."""

    ok: bool
    data: dict[str, Any]


class HealthOut(BaseModel):
    ok: bool
    #: Number of database migrations applied (migrations/).
    schema_version: int


class ViserOut(BaseModel):
    """Where the console finds the live 3D knee view: a page on this origin (backend/viser_proxy.py)."""

    url: str
