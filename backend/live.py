"""WebSocket /api/live: telemetry pushed as it arrives, device status on change and every second,
faults as they appear; the console's heartbeat goes on to the controller (CommandKind.HEARTBEAT).

Telemetry is pushed, not polled: the telemetry hub wakes this socket as soon as samples are in its
ring, and the socket sends what is new since its last message (decimated to about
`LIVE_SAMPLES_PER_S`). The wake-ups are coalesced, so a slow socket is never behind a queue of
messages: when a send is slow, the next message carries everything that came meanwhile (at most
`CATCH_UP_S` of it: the newest wins). `live_rate_hz` caps the messages per second. Each telemetry
message carries when its newest sample reached the backend and when it was sent (host wall clock),
so the console's latency can be split hop by hop (`genu bench live`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from backend.chart_samples import live_sample
from backend.context import Services, User, websocket_user
from backend.device import device_status
from backend.session_service import emergency_stop
from controller.contract.messages import CommandKind, TelemetrySample

router = APIRouter()

#: Samples per second sent to the console (its plots need no more).
LIVE_SAMPLES_PER_S = 100.0
#: Most telemetry one message catches up on after a slow send; older samples are skipped.
CATCH_UP_S = 2.0
_STATUS_PERIOD_S = 1.0


def decimate(
    samples: list[TelemetrySample], samples_per_s: float = LIVE_SAMPLES_PER_S
) -> list[TelemetrySample]:
    """Every k-th sample by sequence number, k from the loop period the samples carry.

    By sequence number, not by position, so that samples arriving a few at a time are thinned to the
    same ones as a whole second at once; a small batch may therefore keep none."""
    if not samples:
        return []
    period_us = samples[-1].period_us
    rate_hz = 1e6 / period_us if period_us > 0 else samples_per_s
    stride = max(1, round(rate_hz / samples_per_s))
    return [s for s in samples if s.seq % stride == 0]


def newest_span(samples: list[TelemetrySample], span_s: float = CATCH_UP_S) -> int:
    """Index of the first of `samples` within the newest `span_s` seconds (by the loop period)."""
    if not samples:
        return 0
    period_us = samples[-1].period_us
    keep = round(span_s * 1e6 / period_us) if period_us > 0 else len(samples)
    return max(0, len(samples) - max(1, keep))


class Wakeup:
    """Wakes one asyncio task from any thread; wakes that come before the task looks count as one."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self.event = asyncio.Event()
        self._scheduled = False

    def __call__(self) -> None:
        if self._scheduled:
            return
        self._scheduled = True
        with contextlib.suppress(RuntimeError):  # a closed loop: the socket is gone
            self._loop.call_soon_threadsafe(self._set)

    def _set(self) -> None:
        self._scheduled = False
        self.event.set()


async def _receive(websocket: WebSocket, svc: Services, user: User) -> None:
    while True:
        text = await websocket.receive_text()
        try:
            message: dict[str, Any] = json.loads(text)
        except ValueError:
            continue
        kind = message.get("type")
        if kind == "heartbeat" and svc.link is not None:
            link = svc.link
            await run_in_threadpool(link.request, CommandKind.HEARTBEAT, None, 0.2)
        elif kind == "estop":
            await run_in_threadpool(emergency_stop, svc, user, "emergency stop from the console (live)")


@router.websocket("/api/live")
async def live(websocket: WebSocket) -> None:
    try:
        user = websocket_user(websocket)
    except HTTPException as exc:
        await websocket.close(code=4401 if exc.status_code == 401 else 4403, reason=str(exc.detail))
        return
    svc: Services = websocket.app.state.services
    await websocket.accept()
    receiver = asyncio.create_task(_receive(websocket, svc, user))
    loop = asyncio.get_running_loop()
    hub = svc.hub
    wake = Wakeup(loop)
    unsubscribe = hub.on_fresh(wake) if hub is not None else None
    fresh_wait: asyncio.Task[bool] | None = None
    position: int | None = None
    last_fault = ""
    last_drive_state = ""
    last_lost = ""
    next_status_s = 0.0
    next_send_s = 0.0
    min_interval_s = 1.0 / svc.settings.live_rate_hz
    try:
        while not receiver.done():
            now = loop.time()
            if hub is not None and now >= next_send_s:
                wake.event.clear()  # samples arriving from here on wake the next round
                first_read = position is None
                fresh, arrivals, position = hub.since(position)
                if fresh:
                    start = 0 if first_read else newest_span(fresh)  # the first read fills the charts
                    shown = decimate(fresh[start:])
                    if shown:
                        next_send_s = now + min_interval_s
                        i = len(fresh) - 1
                        while fresh[i] is not shown[-1]:  # from the end: one or two steps
                            i -= 1
                        await websocket.send_json(
                            {
                                "type": "telemetry",
                                "samples": [live_sample(s) for s in shown],
                                # the newest shown sample's arrival in the backend, and the send
                                "received_unix_s": arrivals[i],
                                "sent_unix_s": time.time(),
                            }
                        )
                    newest = fresh[-1]
                    if newest.drive_state != last_drive_state:
                        last_drive_state = newest.drive_state
                        next_status_s = 0.0  # the drive changed state: tell the console now
                    if newest.fault != last_fault:
                        last_fault = newest.fault
                        if last_fault:
                            reason = f"drive state {newest.drive_state}"
                            await websocket.send_json({"type": "fault", "code": last_fault, "reason": reason})
            lost = str(svc.extras.get("controller_lost", ""))
            if lost != last_lost:  # the controller died (backend/controller_watch.py): say so at once
                last_lost = lost
                if lost:
                    await websocket.send_json({"type": "fault", "code": "controller_lost", "reason": lost})
                next_status_s = 0.0
            now = loop.time()
            if now >= next_status_s:
                status = await run_in_threadpool(device_status, svc)
                await websocket.send_json({"type": "status", **status})
                next_status_s = now + _STATUS_PERIOD_S
            if hub is not None and wake.event.is_set():
                # fresh samples came during the sends: go again, once the message cap allows
                await asyncio.wait({receiver}, timeout=max(0.0, next_send_s - loop.time()))
                continue
            if fresh_wait is None or fresh_wait.done():
                fresh_wait = asyncio.ensure_future(wake.event.wait())
            timeout = max(0.0, next_status_s - loop.time())
            await asyncio.wait({receiver, fresh_wait}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
    except WebSocketDisconnect:
        pass
    finally:
        if unsubscribe is not None:
            unsubscribe()
        receiver.cancel()
        if fresh_wait is not None:
            fresh_wait.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await fresh_wait
