"""PDF report: session facts, summary metrics, events and plots (reportlab + matplotlib)."""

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
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import cm
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from backend.export.source import ExportSource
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


def _figure(data: dict[str, np.ndarray]) -> io.BytesIO:
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True)
    t = data["t_s"] - (data["t_s"][0] if len(data["t_s"]) else 0.0)
    axes[0].plot(t, np.degrees(data["knee_angle_rad"]), label="knee angle")
    axes[0].plot(t, np.degrees(data["reference_angle_rad"]), "--", label="reference")
    axes[0].set_ylabel("angle [deg]")
    axes[1].plot(t, data["measured_torque_nm"], label="measured")
    axes[1].plot(t, data["desired_torque_nm"], "--", label="desired")
    axes[1].set_ylabel("torque [N m]")
    axes[2].plot(t, data["stiffness_nm_per_rad"])
    axes[2].set_ylabel("stiffness [N m/rad]")
    axes[2].set_xlabel("time [s]")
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


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return "-" if value is None else str(value)


def build_pdf(source: ExportSource, path: str) -> None:
    meta = source.metadata()
    styles = getSampleStyleSheet()
    session, patient = meta["session"], meta["patient"]
    who = (
        patient["pseudonym"]
        if source.pseudonymised
        else f"{patient['last_name']}, {patient['first_name']} ({patient['record_number']})"
    )
    started = session["started_at_unix_s"]
    when = (
        dt.datetime.fromtimestamp(started, dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
        if started
        else "not started"
    )
    story: list[Any] = [
        Paragraph(f"Genu session {session['id']}", styles["Title"]),
        Paragraph(
            f"Patient: {who}. Started: {when}. Mode: {session['mode']}, torque controller "
            f"{session['torque_controller']}, device {session['device_kind']} {session['device_serial']}.",
            styles["Normal"],
        ),
    ]
    if session["recording_complete"] is False:
        story.append(Paragraph(f"Recording incomplete: {session['incomplete_reason']}", styles["Normal"]))
    story.append(Spacer(1, 0.4 * cm))
    table = Table([["metric", "value"]] + [[k, _fmt(v)] for k, v in meta["metrics"].items()])
    table.setStyle(
        TableStyle(
            [
                ("GRID", (0, 0), (-1, -1), 0.25, colors.grey),
                ("BACKGROUND", (0, 0), (-1, 0), colors.lightgrey),
                ("FONTSIZE", (0, 0), (-1, -1), 8),
            ]
        )
    )
    story += [table, Spacer(1, 0.4 * cm)]
    data = _plot_data(source)
    if len(data["t_s"]):
        story.append(Image(_figure(data), width=16 * cm, height=17 * cm))
    if meta["events"]:
        story.append(Paragraph("Events", styles["Heading2"]))
        for event in meta["events"]:
            detail = event["detail"]
            text = detail.get("text", "") if isinstance(detail, dict) else ""
            story.append(
                Paragraph(
                    f"{_fmt(event['at_unix_s'])} s: {event['kind']} {text}".replace("&", "&amp;").replace(
                        "<", "&lt;"
                    ),
                    styles["Normal"],
                )
            )
    SimpleDocTemplate(path, pagesize=A4, title=f"Genu session {session['id']}").build(story)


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
