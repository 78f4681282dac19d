"""Append-only, hash-chained audit log.

Each record holds ids and an action, and for a controller command its arguments (`detail`: numbers
and enumerations only, never free text, names of patients or secrets; backend/controller_session.py).
Its hash is SHA-256(previous hash + canonical JSON of the record, `detail` included when present),
so changing, inserting or deleting any record breaks the chain from there on; `verify_chain` finds
the first broken link. Triggers in the schema refuse UPDATE and DELETE through SQL; the chain catches
edits made around them, and the anchor outside the database (backend/audit_anchor.py) a cut-off end
or a chain rewritten from some record on.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import sqlite_utils

from controller.contract.errors import ConfigurationError

if TYPE_CHECKING:
    from backend.audit_anchor import AuditAnchor

GENESIS_SHA256 = "0" * 64


def canonical_json(record: dict[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def record_sha256(prev_sha256: str, record: dict[str, Any]) -> str:
    return hashlib.sha256((prev_sha256 + canonical_json(record)).encode("ascii")).hexdigest()


def append(
    db: sqlite_utils.Database,
    *,
    at_unix_s: float,
    account_id: int | None,
    action: str,
    target_type: str,
    target_id: int | None,
    detail: dict[str, Any] | None = None,
) -> str:
    """Add one record inside the caller's transaction; returns its hash."""
    last = list(db.query("SELECT id, sha256 FROM audit_log ORDER BY id DESC LIMIT 1"))
    prev = last[0]["sha256"] if last else GENESIS_SHA256
    next_id = (last[0]["id"] + 1) if last else 1
    record = {
        "id": next_id,
        "at_unix_s": at_unix_s,
        "account_id": account_id,
        "action": action,
        "target_type": target_type,
        "target_id": target_id,
    }
    detail_json = None
    if detail is not None:
        record["detail"] = detail
        detail_json = canonical_json(detail)
    digest = record_sha256(prev, record)
    db.execute(
        "INSERT INTO audit_log (id, at_unix_s, account_id, action, target_type, target_id,"
        " prev_sha256, sha256, detail_json)"
        " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [next_id, at_unix_s, account_id, action, target_type, target_id, prev, digest, detail_json],
    )
    return digest


@dataclass(frozen=True)
class AuditVerdict:
    records: int
    ok: bool
    first_bad_id: int | None
    problem: str
    #: Newest records not yet anchored (a crash between a commit and the anchor's write).
    unanchored: int = 0


def verify_chain(db: sqlite_utils.Database, anchor: AuditAnchor | None = None) -> AuditVerdict:
    """The chain checked link by link, then against the anchor kept outside the database (when one
    is given): the anchored record must still be there with the anchored hash."""
    verdict = _verify_links(db)
    if not verdict.ok or anchor is None:
        return verdict
    try:
        head = anchor.read()
    except ConfigurationError as exc:
        return AuditVerdict(verdict.records, False, None, str(exc))
    if head is None:
        return AuditVerdict(verdict.records, False, None, f"the audit anchor {anchor.head_path} is missing")
    if head.id > verdict.records:
        return AuditVerdict(
            verdict.records,
            False,
            verdict.records + 1,
            f"records {verdict.records + 1}..{head.id} are missing (the log was cut after record"
            f" {verdict.records}; the anchor names record {head.id})",
        )
    if head.id:
        row = next(iter(db.query("SELECT sha256 FROM audit_log WHERE id = ?", [head.id])))
        if row["sha256"] != head.sha256:
            return AuditVerdict(
                verdict.records, False, head.id, "the chain was rewritten: its hash differs from the anchor's"
            )
    return AuditVerdict(verdict.records, True, None, "", unanchored=verdict.records - head.id)


def _verify_links(db: sqlite_utils.Database) -> AuditVerdict:
    prev = GENESIS_SHA256
    count = 0
    expected_id = 1
    for row in db.query("SELECT * FROM audit_log ORDER BY id"):
        count += 1
        if row["id"] != expected_id:
            return AuditVerdict(count, False, row["id"], f"record {expected_id} is missing")
        record = {k: row[k] for k in ("id", "at_unix_s", "account_id", "action", "target_type", "target_id")}
        if row.get("detail_json") is not None:
            record["detail"] = json.loads(row["detail_json"])
        if row["prev_sha256"] != prev:
            return AuditVerdict(count, False, row["id"], "previous-hash link broken")
        if record_sha256(prev, record) != row["sha256"]:
            return AuditVerdict(count, False, row["id"], "record content does not match its hash")
        prev = row["sha256"]
        expected_id += 1
    return AuditVerdict(count, True, None, "")
