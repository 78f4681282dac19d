"""Chart samples of a recorded session: a window of seq numbers reduced to at most `max_points` points.

Two ways, chosen by the window's length:
- up to `RAW_SPAN_MAX` samples, every `stride`-th stored sample (the blocks of the window only are
  decoded, found through the block index);
- longer, min/max decimation from `sample_overview` (one row per stored block, written with the
  block, and once the recording has ended one per 1000 seq numbers, used when a bucket is at least
  that long): the window is cut into `max_points // 2` buckets of whole rows, and each bucket gives two
  points, the minimum of every channel at the bucket's first sample and the maximum at its last. A
  line through them covers each bucket's full range, so peaks a stride would step over stay on the
  chart, and a 30-minute session is one SQL aggregate over 1800 rows instead of 1.8 M decoded samples.
"""

from __future__ import annotations

import math
import sqlite3
from typing import Any

import numpy as np
import pyarrow as pa
from pydantic import BaseModel

from backend.sample_store import OVERVIEW_CHANNELS, OVERVIEW_LEVEL1_SEQS, iter_batches
from controller.contract.messages import channels

#: Longest window read sample by sample (4 s at 1 kHz: about 40 live blocks, or one or two merged
#: blocks, to decode; a live block costs about 0.1 ms to decode, a chart request should cost a few).
RAW_SPAN_MAX = 4_000

_TEXT = channels("gait_phase", "drive_state", "fault")
_NUMERIC = channels("seq", "t_s", "knee_angle_rad", "reference_angle_rad", "desired_torque_nm",
                    "measured_torque_nm", "gait_progress", "stiffness_nm_per_rad",
                    "damping_nm_s_per_rad")  # fmt: skip


class ChartSample(BaseModel):
    """A sample as the console's charts and live view take it (angles in degrees)."""

    seq: int
    t_s: float
    knee_angle_deg: float
    reference_angle_deg: float
    desired_torque_nm: float
    measured_torque_nm: float
    gait_phase: str
    gait_progress: float
    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    drive_state: str
    fault: str


class SamplesOut(BaseModel):
    #: Recorded samples per chart point (about; for min/max points, half a bucket).
    stride: int
    #: True when the points are per-bucket minima and maxima (`sample_overview`), not samples.
    min_max: bool
    samples: list[ChartSample]


def live_sample(s: Any) -> dict[str, Any]:
    """A telemetry sample as a `ChartSample` dict (the live socket sends these)."""
    return {
        "seq": s.seq,
        "t_s": s.t_s,
        "knee_angle_deg": math.degrees(s.knee_angle_rad),
        "reference_angle_deg": math.degrees(s.reference_angle_rad),
        "desired_torque_nm": s.desired_torque_nm,
        "measured_torque_nm": s.measured_torque_nm,
        "gait_phase": s.gait_phase,
        "gait_progress": s.gait_progress,
        "stiffness_nm_per_rad": s.stiffness_nm_per_rad,
        "damping_nm_s_per_rad": s.damping_nm_s_per_rad,
        "drive_state": s.drive_state,
        "fault": s.fault,
    }


def _points(columns: dict[str, list[Any]]) -> list[dict[str, Any]]:
    names = list(ChartSample.model_fields)
    rows = zip(*(columns[n] for n in names), strict=True)
    return [dict(zip(names, values, strict=True)) for values in rows]


def _raw(conn: sqlite3.Connection, session_id: int, lo: int, hi: int, stride: int) -> list[dict[str, Any]]:
    blocks = [b.select([*_NUMERIC, *_TEXT]) for b in iter_batches(conn, session_id, lo, hi)]
    if not blocks:
        return []
    table = pa.Table.from_batches(blocks)
    # One take for the whole window (a filter per block costs more than decoding it).
    keep = np.flatnonzero((table.column("seq").to_numpy() - lo) % stride == 0)
    table = table.take(pa.array(keep))
    columns: dict[str, list[Any]] = {n: table.column(n).to_pylist() for n in (*_NUMERIC, *_TEXT)}
    for name in ("knee_angle", "reference_angle"):
        radians = table.column(f"{name}_rad").to_numpy()
        columns[f"{name}_deg"] = np.degrees(radians).tolist()
    return _points(columns)


_MINS = [pair[0] for pair in OVERVIEW_CHANNELS.values()]
_MAXS = [pair[1] for pair in OVERVIEW_CHANNELS.values()]
_OVERVIEW_SQL = f"""
WITH buckets AS (
    SELECT (first_seq - :origin) / :bucket AS bucket, MIN(first_seq) AS first_seq,
        MAX(first_seq) AS last_row, MAX(last_seq) AS last_seq, MIN(first_t_s) AS first_t_s,
        MAX(last_t_s) AS last_t_s, {", ".join(f"MIN({c}) AS {c}" for c in _MINS)},
        {", ".join(f"MAX({c}) AS {c}" for c in _MAXS)}, MAX(fault) AS fault
    FROM sample_overview
    WHERE session_id = :session AND level = :level AND first_seq >= :origin AND first_seq <= :hi
    GROUP BY bucket
)
SELECT buckets.*, o.gait_phase, o.drive_state FROM buckets
JOIN sample_overview o ON o.session_id = :session AND o.level = :level AND o.first_seq = buckets.last_row
ORDER BY buckets.bucket
"""


def _overview(
    conn: sqlite3.Connection, session_id: int, lo: int, hi: int, max_points: int
) -> tuple[int, list[dict[str, Any]]]:
    buckets = max(1, max_points // 2)
    summarised = conn.execute(
        "SELECT 1 FROM sample_overview WHERE session_id = ? AND level = 1 LIMIT 1", (session_id,)
    ).fetchone()
    level = 1 if summarised and math.ceil((hi - lo + 1) / buckets) >= OVERVIEW_LEVEL1_SEQS else 0
    origin_row = conn.execute(
        "SELECT MAX(first_seq) FROM sample_overview WHERE session_id = ? AND level = ? AND first_seq <= ?",
        (session_id, level, lo),
    ).fetchone()
    origin = lo if origin_row[0] is None else int(origin_row[0])
    bucket = max(1, math.ceil((hi - origin + 1) / buckets))
    cursor = conn.execute(
        _OVERVIEW_SQL, {"origin": origin, "bucket": bucket, "session": session_id, "hi": hi, "level": level}
    )
    names = [d[0] for d in cursor.description]
    rows = cursor.fetchall()
    if not rows:
        return max(1, bucket // 2), []
    got = dict(zip(names, zip(*rows, strict=True), strict=True))

    def pairs(first: tuple[Any, ...], last: tuple[Any, ...]) -> list[Any]:
        out: list[Any] = [None] * (2 * len(first))
        out[0::2], out[1::2] = first, last
        return out

    def numbers(low: str, high: str, scale: float = 1.0) -> list[float]:
        # NULL (every sample of the bucket NaN on this channel; SQLite stores NaN as NULL) -> NaN.
        values: list[float] = (np.array(pairs(got[low], got[high]), dtype=np.float64) * scale).tolist()
        return values

    columns: dict[str, list[Any]] = {
        "seq": pairs(got["first_seq"], got["last_seq"]),
        "t_s": pairs(got["first_t_s"], got["last_t_s"]),
        **{n: pairs(got[n], got[n]) for n in _TEXT},
    }
    for channel, (low, high) in OVERVIEW_CHANNELS.items():
        if channel.endswith("_rad") and channel.startswith(("knee", "reference")):
            columns[channel.removesuffix("_rad") + "_deg"] = numbers(low, high, 180.0 / math.pi)
        else:
            columns[channel] = numbers(low, high)
    return max(1, bucket // 2), _points(columns)


def chart_samples(conn: sqlite3.Connection, session_id: int, lo: int, hi: int, max_points: int) -> SamplesOut:
    """At most `max_points` chart points of the samples lo..hi (inclusive) of a session."""
    span = max(hi - lo + 1, 0)
    # Points are built as dicts and validated once, in pydantic's core (a model per point in Python
    # cost more than the query).
    if span == 0:
        return SamplesOut(stride=1, min_max=False, samples=[])
    if span <= RAW_SPAN_MAX:
        stride = max(1, math.ceil(span / max_points))
        points = _raw(conn, session_id, lo, hi, stride)
        return SamplesOut.model_validate({"stride": stride, "min_max": False, "samples": points})
    stride, points = _overview(conn, session_id, lo, hi, max_points)
    return SamplesOut.model_validate({"stride": stride, "min_max": True, "samples": points})
