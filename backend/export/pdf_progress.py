"""The PDF report's progress section: the patient's sessions up to the reported one (range of
motion, gait cycles, the support each phase needed at the end) and the assessments done by then,
as tables and a chart across dates (backend/progress_store.py)."""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import FuncFormatter
from reportlab.lib.styles import StyleSheet1
from reportlab.lib.units import cm
from reportlab.platypus import Image, Paragraph

from backend.export.report_words import ASSESSMENTS, number, percent_span, report_date
from backend.progress_store import AssessmentProgress, ProgressOut, SessionProgress
from controller.contract.enums import AssessmentKind


def _support(s: SessionProgress) -> str:
    if not s.support:
        return "no schedule"
    parts = [
        f"{percent_span(p.start_percent, p.end_percent)}: {number(p.stiffness_nm_per_rad, 'N·m/rad', 0)}"
        for p in s.support
    ]
    how = "adapted (assist as needed)" if s.assist_as_needed else "as scheduled"
    return f"{', '.join(parts)} ({how})"


def session_rows(progress: ProgressOut) -> list[list[str]]:
    rows = [["Date", "Knee range", "Gait cycles", "Stiffness at the end, per part of the gait cycle"]]
    for s in progress.sessions:
        rows.append(
            [
                report_date(s.started_at_unix_s),
                f"{number(s.knee_rom_deg, '°')} ({number(s.knee_min_deg, '°', 0)} to "
                f"{number(s.knee_max_deg, '°', 0)})",
                str(s.gait_cycles),
                _support(s),
            ]
        )
    return rows


def _catch(a: AssessmentProgress) -> str:
    if a.kind is not AssessmentKind.VELOCITY_RESISTANCE:
        return "not assessed"
    if a.catch_angle_deg is None:
        return "no catch"
    speed = f" above {number(a.catch_speed_deg_per_s, '°/s', 0)}" if a.catch_speed_deg_per_s else ""
    return f"{number(a.catch_angle_deg, '°', 0)}{speed}"


def assessment_rows(progress: ProgressOut) -> list[list[str]]:
    rows = [["Date", "Assessment", "Range", "Passive stiffness", "Catch", "Resistance growth", "Grades"]]
    for a in progress.assessments:
        grades = (
            "-"
            if a.tardieu_x is None
            else f"Tardieu X {a.tardieu_x}, Ashworth {a.modified_ashworth_analogue} (analogues)"
        )
        rows.append(
            [
                report_date(a.finished_at_unix_s),
                ASSESSMENTS.get(a.kind.value, a.kind.value),
                f"{number(a.extension_limit_deg, '°', 0)} to {number(a.flexion_limit_deg, '°', 0)}",
                number(a.passive_stiffness_nm_per_rad, "N·m/rad"),
                _catch(a),
                number(a.resistance_growth_nm_s_per_rad, "N·m per rad/s", 2),
                grades,
            ]
        )
    return rows


def figure(progress: ProgressOut) -> io.BytesIO:
    """Knee range (sessions' and assessments') and the support per phase at each session's end."""
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    started = [s for s in progress.sessions if s.started_at_unix_s is not None]
    days = [s.started_at_unix_s or 0.0 for s in started]
    axes[0].plot(days, [s.knee_max_deg for s in started], "o-", label="session: most flexed")
    axes[0].plot(days, [s.knee_min_deg for s in started], "o--", label="session: most extended")
    assessed = [a for a in progress.assessments if a.flexion_limit_deg is not None]
    a_days = [a.finished_at_unix_s for a in assessed]
    axes[0].plot(a_days, [a.flexion_limit_deg for a in assessed], "s", label="assessment: flexion limit")
    axes[0].plot(a_days, [a.extension_limit_deg for a in assessed], "D", label="assessment: extension limit")
    axes[0].set_ylabel("knee angle (°)")
    spans: dict[tuple[float, float], list[tuple[float, float]]] = {}
    for s, day in zip(started, days, strict=True):
        for p in s.support:
            if p.stiffness_nm_per_rad is not None:
                spans.setdefault((p.start_percent, p.end_percent), []).append((day, p.stiffness_nm_per_rad))
    for (lo, hi), points in spans.items():
        axes[1].plot(
            [d for d, _ in points], [k for _, k in points], "o-", label=f"gait cycle {percent_span(lo, hi)}"
        )
    axes[1].set_ylabel("stiffness at session end (N·m/rad)")
    axes[1].set_xlabel("date")
    axes[1].set_xticks(sorted(set(days) | set(a_days)))
    axes[1].xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: report_date(x)))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    fig.autofmt_xdate()
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=110)
    plt.close(fig)
    out.seek(0)
    return out


def story(progress: ProgressOut, styles: StyleSheet1, table: Any) -> list[Any]:
    """The section's flowables; `table(rows, widths, header)` draws a table as the report does."""
    if not progress.sessions and not progress.assessments:
        return []
    out: list[Any] = [Paragraph("Progress up to this session", styles["Heading2"])]
    body = styles["BodyText"]
    if progress.sessions:
        rows = [[Paragraph(c, body) for c in r] for r in session_rows(progress)]
        out.append(table(rows, [2.4 * cm, 3.7 * cm, 1.8 * cm, 8.6 * cm], True))
    if progress.assessments:
        out.append(Paragraph("Assessments", styles["Heading3"]))
        rows = [[Paragraph(c, body) for c in r] for r in assessment_rows(progress)]
        widths = [2.4 * cm, 2.8 * cm, 1.9 * cm, 2.0 * cm, 2.3 * cm, 2.2 * cm, 2.9 * cm]
        out.append(table(rows, widths, True))
    out.append(Image(figure(progress), width=16 * cm, height=11.4 * cm))
    return out
