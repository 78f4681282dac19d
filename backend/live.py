"""WebSocket /api/live: decimated telemetry (>= 50 Hz), device status on change and every second,
faults as they appear; the console's heartbeat goes on to the controller (CommandKind.HEARTBEAT)."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from backend.chart_samples import live_sample
from backend.context import Services, User, websocket_user
from backend.device import device_status
from backend.sessions import emergency_stop
from controller.link.messages import CommandKind, TelemetrySample

router = APIRouter()

#: Samples per second sent to the console (its plots need no more).
LIVE_SAMPLES_PER_S = 100.0
_STATUS_PERIOD_S = 1.0


def decimate(
    samples: list[TelemetrySample], samples_per_s: float = LIVE_SAMPLES_PER_S
) -> list[TelemetrySample]:
    """Every k-th sample by sequence number, k from the loop period the samples carry."""
    if not samples:
        return []
    period_us = samples[-1].period_us
    rate_hz = 1e6 / period_us if period_us > 0 else samples_per_s
    stride = max(1, round(rate_hz / samples_per_s))
    return [s for s in samples if s.seq % stride == 0] or samples[-1:]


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
    last_seq: int | None = None
    last_fault = ""
    last_drive_state = ""
    next_status_s = 0.0
    loop = asyncio.get_running_loop()
    try:
        while not receiver.done():
            hub = svc.hub
            if hub is not None:
                fresh = hub.recent(last_seq)
                if fresh:
                    last_seq = fresh[-1].seq
                    await websocket.send_json(
                        {"type": "telemetry", "samples": [live_sample(s) for s in decimate(fresh)]}
                    )
                    if fresh[-1].drive_state != last_drive_state:
                        last_drive_state = fresh[-1].drive_state
                        next_status_s = 0.0  # the drive changed state: tell the console now
                    if fresh[-1].fault != last_fault:
                        last_fault = fresh[-1].fault
                        if last_fault:
                            await websocket.send_json(
                                {
                                    "type": "fault",
                                    "code": last_fault,
                                    "reason": f"drive state {fresh[-1].drive_state}",
                                }
                            )
            now = loop.time()
            if now >= next_status_s:
                status = await run_in_threadpool(device_status, svc)
                await websocket.send_json({"type": "status", **status})
                next_status_s = now + _STATUS_PERIOD_S
            await asyncio.wait({receiver}, timeout=1.0 / svc.settings.live_rate_hz)
    except WebSocketDisconnect:
        pass
    finally:
        receiver.cancel()
