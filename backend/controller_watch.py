"""The controller's death, recorded: an open session is marked interrupted within a second.

A watch thread looks at the telemetry stream during a session. When no sample has come for
`silence_s` (at 200 Hz that is 50 missing samples) and the controller does not answer STATUS either,
the session is aborted with the reason and the time, its record is closed naming the samples that
are missing, the live sockets are woken, and every screen shows the fault `controller_lost` until
the clinician resets it on the device screen (backend/device.py). A restarted controller comes up
with no session open and its drive in fault (the heartbeat consumer's stop), so nothing moves until
that reset.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable

from backend.context import Services
from controller.contract.messages import CommandKind

log = logging.getLogger(__name__)


def _iso(unix_s: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(unix_s)) + f".{int(unix_s % 1 * 1000):03d}Z"


class ControllerWatch:
    def __init__(
        self,
        svc: Services,
        *,
        silence_s: float = 0.25,
        status_timeout_s: float = 0.25,
        period_s: float = 0.05,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self._svc = svc
        self._silence_s = silence_s
        self._status_timeout_s = status_timeout_s
        self._period_s = period_s
        self._wall = wall_clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def check(self) -> int | None:
        """One look; the id of the session it marked interrupted, if it did."""
        svc = self._svc
        hub, link, recorder = svc.hub, svc.link, svc.recorder
        if hub is None or link is None or recorder is None or recorder.session_id is None:
            return None
        now = self._wall()
        last = hub.last_arrival_unix_s
        if last == 0.0 or now - last < self._silence_s:
            return None
        if link.request(CommandKind.STATUS, None, timeout_s=self._status_timeout_s).ok:
            return None  # alive, only silent (a loaded machine): the recorder fills the gap
        session_id = recorder.session_id
        return self._interrupt(session_id, last) if session_id is not None else None

    def _interrupt(self, session_id: int, last_arrival_unix_s: float) -> int:
        svc = self._svc
        from backend.session_models import EventKind, SessionState
        from backend.session_service import finish_recording
        from backend.session_store import add_event

        at = self._wall()
        newest = svc.hub.latest() if svc.hub is not None else None
        last_seq = newest.seq if newest is not None else None
        reason = (
            f"controller lost at {_iso(at)} (no telemetry since {_iso(last_arrival_unix_s)},"
            f" last sample seq {last_seq}, no answer to STATUS)"
        )
        with svc.store.write() as db:
            row = next(iter(db.query("SELECT state FROM sessions WHERE id = ?", [session_id])), None)
            if row is None or row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
                return session_id
            db.execute(
                "UPDATE sessions SET state = ?, stopped_at_unix_s = ? WHERE id = ?",
                [SessionState.ABORTED.value, at, session_id],
            )
            detail = {"code": "controller_lost", "reason": reason, "at_unix_s": at, "last_seq": last_seq}
            add_event(svc, db, session_id, EventKind.FAULT, detail, None)
            svc.audit(db, None, "session.interrupted.controller_lost", "session", session_id)
        svc.extras["controller_lost"] = reason
        if svc.hub is not None:
            svc.hub.wake_all()
        log.error("session %d interrupted: %s", session_id, reason)
        # The record names what is missing; nothing is replayed from a ring that died with the process.
        finish_recording(svc, session_id, reason=reason)
        log.info("session %d record closed: %s", session_id, json.dumps(reason))
        return session_id

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            try:
                self.check()
            except Exception:  # the watch must outlive one bad look
                log.exception("controller watch failed; it carries on")

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="genu-controller-watch", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
