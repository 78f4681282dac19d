"""PDF report a therapist hands on: session facts, labelled results with units, the schedule, named
events at session time and the charts (reportlab + matplotlib)."""

from __future__ import annotations

import datetime as dt
import io
import math
import os
import tempfile
from collections.abc import Iterator
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import cm
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Table, TableStyle

from backend.export.pdf_progress import story as progress_story
from backend.export.report_words import (
    CONTROLLERS,
    EVENTS,
    METRICS,
    MODES,
    REFERENCES,
    event_text,
    number,
    session_time,
)
from backend.export.source import ExportSource
from backend.progress_store import ProgressOut, patient_progress
from controller.contract.messages import channels

#: Points per plot line; a long session is decimated for the figure only.
_PLOT_POINTS = 4000
_READ_BYTES = 1 << 20


def _plot_data(source: ExportSource) -> dict[str, np.ndarray]:
    names = channels(
        "t_s",
        "knee_angle_rad",
        "reference_angle_rad",
        "desired_torque_nm",
        "measured_torque_nm",
        "stiffness_nm_per_rad",
    )
    total = int(source.session["sample_count"] or 0)
    stride = max(1, math.ceil(total / _PLOT_POINTS))
    parts: dict[str, list[np.ndarray]] = {n: [] for n in names}
    seen = 0
    for batch in source.batches():
        first = (-seen) % stride  # keep every stride-th sample of the whole session
        for n in names:
            parts[n].append(batch.column(n).to_numpy(zero_copy_only=False)[first::stride].astype(np.float64))
        seen += batch.num_rows
    return {n: np.concatenate(p) if p else np.zeros(0) for n, p in parts.items()}


def _figure(data: dict[str, np.ndarray], origin_s: float) -> io.BytesIO:
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True)
    t = data["t_s"] - origin_s
    axes[0].plot(t, np.degrees(data["knee_angle_rad"]), label="knee angle")
    axes[0].plot(t, np.degrees(data["reference_angle_rad"]), "--", label="reference")
    axes[0].set_ylabel("knee angle (°)")
    axes[1].plot(t, data["measured_torque_nm"], label="measured")
    axes[1].plot(t, data["desired_torque_nm"], "--", label="desired")
    axes[1].set_ylabel("knee torque (N·m)")
    axes[2].plot(t, data["stiffness_nm_per_rad"])
    axes[2].set_ylabel("stiffness (N·m/rad)")
    axes[2].set_xlabel("session time (min:s)")
    axes[2].xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: session_time(x)))
    for ax in axes[:2]:
        ax.legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=110)
    plt.close(fig)
    out.seek(0)
    return out


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _table(rows: list[list[str]], widths: list[float] | None = None, header: bool = False) -> Table:
    table = Table(rows, colWidths=widths, hAlign="LEFT")
    style = [
        ("GRID", (0, 0), (-1, -1), 0.25, colors.grey),
        ("FONTSIZE", (0, 0), (-1, -1), 9),
        ("VALIGN", (0, 0), (-1, -1), "TOP"),
    ]
    if header:
        style.append(("BACKGROUND", (0, 0), (-1, 0), colors.lightgrey))
    else:
        style.append(("BACKGROUND", (0, 0), (0, -1), colors.whitesmoke))
    table.setStyle(TableStyle(style))
    return table


def _schedule_rows(schedule: dict[str, Any]) -> list[list[str]]:
    rows = [["Gait cycle", "Stiffness", "Damping", "Reference", "Blend"]]
    for phase in schedule["phases"]:
        reference = REFERENCES.get(phase["reference"], phase["reference"])
        if phase.get("equilibrium_angle_deg") is not None:
            reference += f" at {number(phase['equilibrium_angle_deg'], '°')}"
        rows.append(
            [
                f"{phase['start_percent']:g}-{phase['end_percent']:g} %",
                number(phase["stiffness_nm_per_rad"], "N·m/rad", 0),
                number(phase["damping_nm_s_per_rad"], "N·m·s/rad"),
                reference,
                number(phase["transition_s"], "s", 2),
            ]
        )
    return rows


def _progress(source: ExportSource) -> ProgressOut:
    """The patient's sessions and assessments up to the end of this one."""
    s = source.session
    until = s["stopped_at_unix_s"] or s["started_at_unix_s"] or s["created_at_unix_s"]
    conn = source.reader()
    try:
        return patient_progress(
            conn, int(source.patient["id"]), simulated_only=source.simulated_only, until_unix_s=until
        )
    finally:
        conn.close()


def build_pdf(source: ExportSource, path: str) -> None:
    meta = source.metadata()
    styles = getSampleStyleSheet()
    session, patient = meta["session"], meta["patient"]
    who = (
        f"{patient['pseudonym']} (pseudonymised)"
        if source.pseudonymised
        else f"{patient['last_name']}, {patient['first_name']} (record {patient['record_number']})"
    )
    started = session["started_at_unix_s"]
    when = (
        dt.datetime.fromtimestamp(started, dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
        if started
        else "not started"
    )
    mode = MODES.get(session["mode"], session["mode"])
    serial = session["device_serial"]
    facts = [
        ["Patient", who],
        ["Started", when],
        ["Mode", mode],
        ["Torque controller", CONTROLLERS.get(session["torque_controller"], session["torque_controller"])],
        ["Device", f"{session['device_kind']} orthosis" + (f", serial {serial}" if serial else "")],
    ]
    story: list[Any] = [
        Paragraph(f"Genu therapy session {session['id']}", styles["Title"]),
        _table(facts, [4.5 * cm, 12 * cm]),
    ]
    if session["recording_complete"] is False:
        reason = session["incomplete_reason"] or "reason not recorded"
        story.append(Paragraph(_escape(f"The recording is incomplete: {reason}."), styles["Normal"]))
    story += [
        Paragraph("Results", styles["Heading2"]),
        _table([[line.label, line.show(meta["metrics"])] for line in METRICS], [4.5 * cm, 12 * cm]),
    ]
    schedule = meta["schedule_version"]
    if schedule:
        story += [
            Paragraph(
                _escape(f"Schedule: {schedule['name']} (version {schedule['version']})"), styles["Heading2"]
            ),
            _table(_schedule_rows(schedule), header=True),
        ]
    origin = float(started) if started else float(session["created_at_unix_s"])
    events = [e for e in meta["events"] if e["kind"] != "command"]
    if events:
        story.append(Paragraph("Events (session time, min:s)", styles["Heading2"]))
        rows = [["Time", "Event", "What happened"]]
        for event in events:
            rows.append(
                [
                    session_time(float(event["at_unix_s"]) - origin),
                    EVENTS.get(event["kind"], event["kind"]),
                    Paragraph(_escape(event_text(event["kind"], event["detail"])), styles["BodyText"]),
                ]
            )
        story.append(_table(rows, [1.6 * cm, 3.4 * cm, 11.5 * cm], header=True))
    data = _plot_data(source)
    if len(data["t_s"]):
        # Samples carry the controller's clock; the first sample is the session's start.
        story += [
            Paragraph("Whole session", styles["Heading2"]),
            Image(_figure(data, float(data["t_s"][0])), width=16 * cm, height=17 * cm),
        ]
    story += progress_story(_progress(source), styles, _table)
    SimpleDocTemplate(path, pagesize=A4, title=f"Genu therapy session {session['id']}").build(story)


def stream_pdf(source: ExportSource) -> Iterator[bytes]:
    handle, path = tempfile.mkstemp(suffix=".pdf", prefix="genu-report-")
    os.close(handle)
    try:
        build_pdf(source, path)
        with open(path, "rb") as f:
            while block := f.read(_READ_BYTES):
                yield block
    finally:
        os.unlink(path)
