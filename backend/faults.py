"""Faults seen in telemetry become session events and audit records, once per new fault code."""

from __future__ import annotations

import json
from collections.abc import Sequence

from backend.audit_chain import append
from backend.context import Services
from controller.contract.messages import TelemetrySample


class FaultRecorder:
    def __init__(self, svc: Services) -> None:
        self._svc = svc
        self._last = ""

    def __call__(self, samples: Sequence[TelemetrySample]) -> None:
        for sample in samples:
            if sample.fault == self._last:
                continue
            self._last = sample.fault
            if sample.fault:
                self._record(sample)

    def _record(self, sample: TelemetrySample) -> None:
        svc = self._svc
        session_id = svc.recorder.session_id if svc.recorder is not None else None
        with svc.store.write() as db:
            if session_id is not None:
                db.execute(
                    "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
                    " VALUES (?, ?, 'fault', ?, NULL)",
                    [
                        session_id,
                        svc.clock(),
                        json.dumps(
                            {"code": sample.fault, "seq": sample.seq, "drive_state": sample.drive_state}
                        ),
                    ],
                )
            append(
                db,
                at_unix_s=svc.clock(),
                account_id=None,
                action="fault",
                target_type="session" if session_id is not None else "device",
                target_id=session_id,
            )
