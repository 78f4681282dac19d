"""The 3D knee view's replay: a recorded session loaded into the replay scene, and seeking in it.

POST /api/sessions/{id}/replay loads the session's samples (decimated to `REPLAY_RATE_HZ`, at most
`REPLAY_MAX_SAMPLES`) into the replay scene and answers its page (on this origin,
backend/viser_proxy.py) and time span; POST /api/sessions/{id}/replay/seek shows the sample at a
time and answers the pose shown. The live view is a separate scene, so a review never hides what
the orthosis does now. Roles as for the samples themselves: clinicians and trainees, a trainee only
for demo patients' simulated sessions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pyarrow as pa
from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, Field

from backend.context import CareUser, RowId, Services, Svc
from backend.knee_pose import ReplaySample, ScenePose
from backend.sample_store import iter_batches
from backend.session_service import visible_session
from backend.viser_proxy import REPLAY_VIEW_PATH
from backend.viser_scene import KneeViews

router = APIRouter(tags=["sessions"])

#: Samples per second of session time kept for the replay: above the 3D view's 30 Hz, so a slider
#: step or a played-back second never lacks a pose, and far below the 200 Hz to 1 kHz loop.
REPLAY_RATE_HZ = 50.0
#: Cap for long sessions (33 min at 50 Hz; about 10 MB in the replay scene).
REPLAY_MAX_SAMPLES = 100_000
_COLUMNS = ("seq", "t_s", "knee_angle_rad", "reference_angle_rad", "measured_torque_nm", "gait_phase")


class PoseOut(BaseModel):
    """What the 3D view shows: the sample at the sought time (angles in degrees)."""

    seq: int | None
    t_s: float
    knee_angle_deg: float
    reference_angle_deg: float
    torque_nm: float
    gait_phase: str


class ReplayOut(BaseModel):
    session_id: int
    url: str = Field(description="page of the replay scene on this origin, for the review screen's iframe")
    t_start_s: float
    t_end_s: float
    samples: int = Field(description="samples loaded into the scene after decimation")
    stride: int = Field(description="every stride-th recorded sample was kept")
    pose: PoseOut


class SeekIn(BaseModel):
    t_s: float = Field(allow_inf_nan=False, ge=-1e9, le=1e9, description="session time (controller clock), s")


def pose_out(pose: ScenePose) -> PoseOut:
    return PoseOut(
        seq=pose.seq,
        t_s=pose.t_s,
        knee_angle_deg=math.degrees(pose.knee_angle_rad),
        reference_angle_deg=math.degrees(pose.reference_angle_rad),
        torque_nm=pose.torque_nm,
        gait_phase=pose.gait_phase,
    )


def _views(svc: Services) -> KneeViews:
    views = svc.extras.get("knee_views")
    if not isinstance(views, KneeViews):
        raise HTTPException(status_code=503, detail="3D view not running")
    return views


def replay_stride(loop_rate_hz: float, span_samples: int) -> int:
    """Keep every stride-th sample: about REPLAY_RATE_HZ, and never more than REPLAY_MAX_SAMPLES."""
    by_rate = round(loop_rate_hz / REPLAY_RATE_HZ) if math.isfinite(loop_rate_hz) and loop_rate_hz > 0 else 1
    return max(1, by_rate, math.ceil(span_samples / REPLAY_MAX_SAMPLES))


def load_replay_samples(svc: Services, row: dict[str, Any]) -> tuple[list[ReplaySample], int]:
    """The session's samples for a replay, decimated by seq (as the review charts are), block by block."""
    lo, hi = row["first_seq"], row["last_seq"]
    if lo is None or hi is None or hi < lo:
        return [], 1
    conn = svc.store.reader()
    kept: list[ReplaySample] = []
    stride = 0
    try:
        for batch in iter_batches(conn, row["id"], lo, hi):
            if stride == 0:
                period_us = float(np.median(batch.column("period_us").to_numpy()))
                stride = replay_stride(1e6 / period_us if period_us > 0 else math.nan, hi - lo + 1)
            keep = (batch.column("seq").to_numpy() - lo) % stride == 0
            part = batch.select(list(_COLUMNS)).filter(pa.array(keep))
            columns = [part.column(name).to_pylist() for name in _COLUMNS]
            kept.extend(ReplaySample(*values) for values in zip(*columns, strict=True))
    finally:
        conn.close()
    return kept, max(stride, 1)


@router.post("/api/sessions/{session_id}/replay")
def start_replay(session_id: RowId, user: CareUser, svc: Svc) -> ReplayOut:
    row = visible_session(svc, user, session_id)
    views = _views(svc)
    samples, stride = load_replay_samples(svc, row)
    if not samples:
        raise HTTPException(status_code=409, detail=f"session {session_id} has no recorded samples to replay")
    scene = views.replay_scene()
    # Named before it is shown: a socket opened for another session checks this id before each
    # message it passes on (backend/viser_proxy.py).
    views.replay_session_id = session_id
    scene.replay(samples, show_slider=False)
    svc.audit_now(user, "session.replay", "session", session_id)
    return ReplayOut(
        session_id=session_id,
        url=REPLAY_VIEW_PATH,
        t_start_s=samples[0].t_s,
        t_end_s=samples[-1].t_s,
        samples=len(samples),
        stride=stride,
        pose=pose_out(scene.seek(samples[0].t_s)),
    )


@router.post("/api/sessions/{session_id}/replay/seek")
def seek_replay(session_id: RowId, body: SeekIn, user: CareUser, svc: Svc) -> PoseOut:
    visible_session(svc, user, session_id)
    views = _views(svc)
    scene = views.current_replay()
    span = scene.replay_span_s if scene is not None else None
    if scene is None or span is None or views.replay_session_id != session_id:
        shown = views.replay_session_id
        raise HTTPException(
            status_code=409,
            detail=f"the 3D replay shows {'no session' if shown is None else f'session {shown}'};"
            f" load session {session_id} first",
        )
    t0, t1 = span
    if not (t0 <= body.t_s <= t1):
        raise HTTPException(
            status_code=422,
            detail=[
                {
                    "loc": ["body", "t_s"],
                    "msg": f"t_s must be within the session, {t0:.3f} to {t1:.3f} s",
                    "type": "value_error",
                }
            ],
        )
    return pose_out(scene.seek(body.t_s))
