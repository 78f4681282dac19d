"""GET /api/sessions/{id}/export/{fmt}: every format streamed; each export is audited."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from enum import StrEnum

from fastapi import APIRouter, HTTPException
from fastapi.responses import StreamingResponse

from backend.context import (
    CareUser,
    Role,
    RowId,
    Services,
    Svc,
    User,
    visible_patient,
)
from backend.export.c3d_export import part_count
from backend.export.csv_export import stream_csv
from backend.export.filenames import content_disposition
from backend.export.parquet_export import stream_parquet
from backend.export.source import ExportSource, pseudonym, pseudonym_key

router = APIRouter(tags=["export"])


class ExportFormat(StrEnum):
    CSV = "csv"
    PARQUET = "parquet"
    C3D = "c3d"
    JSON = "json"
    PDF = "pdf"
    ZIP = "zip"


MEDIA_TYPES = {
    ExportFormat.CSV: "text/csv; charset=utf-8",
    ExportFormat.PARQUET: "application/vnd.apache.parquet",
    ExportFormat.C3D: "application/octet-stream",
    ExportFormat.JSON: "application/json",
    ExportFormat.PDF: "application/pdf",
    ExportFormat.ZIP: "application/zip",
}


def load_source(svc: Services, user: User, session_id: int, pseudonymised: bool) -> ExportSource:
    from backend.session_service import session_metrics, visible_session

    session = visible_session(svc, user, session_id)
    patient = visible_patient(svc, user, session["patient_id"], include_deleted=True)
    schedule = None
    if session["schedule_version_id"] is not None:
        from backend.schedules import load_version

        schedule = load_version(svc, user, session["schedule_version_id"]).model_dump(mode="json")
    events = [
        dict(r, detail=json.loads(r.pop("detail_json")))
        for r in svc.store.query_all(
            "SELECT * FROM session_events WHERE session_id = ? ORDER BY id", (session_id,)
        )
    ]
    return ExportSource(
        store=svc.store,
        session=session,
        patient=patient,
        schedule=schedule,
        events=events,
        metrics=session_metrics(svc, session_id),
        pseudonymised=pseudonymised,
        pseudonym=pseudonym(pseudonym_key(svc.store), int(patient["id"])),
        simulated_only=user.role is Role.TRAINEE,
    )


def _json(source: ExportSource) -> Iterator[bytes]:
    yield source.metadata_json()


def writers() -> dict[ExportFormat, Callable[[ExportSource], Iterator[bytes]]]:
    from backend.export.c3d_export import stream_c3d
    from backend.export.pdf_export import stream_pdf
    from backend.export.zip_export import stream_zip

    return {
        ExportFormat.CSV: stream_csv,
        ExportFormat.PARQUET: stream_parquet,
        ExportFormat.JSON: _json,
        ExportFormat.C3D: stream_c3d,
        ExportFormat.PDF: stream_pdf,
        ExportFormat.ZIP: stream_zip,
    }


#: The body of each format, for the OpenAPI schema: a streamed file; the JSON export is the session's
#: metadata document (an object: a binary string there made every JSON export fail the schema).
_BODIES = {
    media: {
        "schema": {"type": "object"}
        if media == MEDIA_TYPES[ExportFormat.JSON]
        else {"type": "string", "format": "binary"}
    }
    for media in dict.fromkeys([*MEDIA_TYPES.values(), "application/zip"])
}


@router.get(
    "/api/sessions/{session_id}/export/{fmt}",
    response_class=StreamingResponse,
    responses={200: {"description": "The session in the format asked for, streamed", "content": _BODIES}},
)
def export_session(
    session_id: RowId, fmt: ExportFormat, user: CareUser, svc: Svc, pseudonymised: bool = False
) -> StreamingResponse:
    source = load_source(svc, user, session_id, pseudonymised)
    if fmt is ExportFormat.C3D and not source.session["sample_count"]:
        raise HTTPException(
            status_code=409, detail=f"session {session_id} has no samples: nothing to put in C3D"
        )
    action = f"export.{fmt.value}{'.pseudonymised' if pseudonymised else ''}"
    name = f"{source.file_stem()}.{fmt.value}"
    media_type = MEDIA_TYPES[fmt]
    if fmt is ExportFormat.C3D and part_count(int(source.session["sample_count"])) > 1:
        name, media_type = f"{source.file_stem()}.c3d.zip", MEDIA_TYPES[ExportFormat.ZIP]
    return StreamingResponse(
        _audited(writers()[fmt](source), lambda: svc.audit_now(user, action, "session", session_id)),
        media_type=media_type,
        headers={"Content-Disposition": content_disposition(name)},
    )


def _audited(chunks: Iterator[bytes], record: Callable[[], None]) -> Iterator[bytes]:
    """The export's bytes, then its audit record: written once the whole file went out, so a failed
    or abandoned export (the client went away: the generator is closed) leaves no record of success."""
    yield from chunks
    record()
