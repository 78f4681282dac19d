// The patient's progress across sessions on the patient page: by date, the knee's range (measured in
// each session and by the assessments), the stiffness each part of the gait cycle needed at the end
// of each session (adapted by assist as needed, or as scheduled) beside the passive stiffness the
// assessments measured, and the gait cycles walked; a table of the same per session date.
import { useMemo } from "react";
import type uPlot from "uplot";
import type { AssessmentProgress, ProgressOut, SessionProgress } from "../api/types";
import { Chart, type AxisSpec, type SeriesSpec } from "../components/Chart";
import { Notice } from "../components/ui";
import { fmt, fmtDate } from "../util/format";

const RANGE_SERIES: SeriesSpec[] = [
  { label: "Most flexed in the session (°)", stroke: "#0f766e", scale: "deg", markers: true },
  { label: "Most extended in the session (°)", stroke: "#0369a1", scale: "deg", markers: true },
  { label: "Flexion limit, assessment (°)", stroke: "#15803d", scale: "deg", dash: [6, 4], markers: true },
  { label: "Extension limit, assessment (°)", stroke: "#1d4ed8", scale: "deg", dash: [6, 4], markers: true },
  { label: "Catch angle at fast stretch (°)", stroke: "#b91c1c", scale: "deg", dash: [2, 4], markers: true },
];
const RANGE_AXES: AxisSpec[] = [{ scale: "deg", label: "Knee angle (°)", minSpan: 10 }];
const SUPPORT_AXES: AxisSpec[] = [{ scale: "k", label: "Stiffness (N·m/rad)", minSpan: 5 }];
const CYCLE_SERIES: SeriesSpec[] = [{ label: "Gait cycles in the session", stroke: "#7c3aed", scale: "n", markers: true }];
const CYCLE_AXES: AxisSpec[] = [{ scale: "n", label: "Gait cycles", minSpan: 2 }];
const PHASE_COLOURS: readonly string[] = ["#b45309", "#0f766e", "#7c3aed", "#be185d", "#0369a1", "#4d7c0f", "#9f1239", "#334155"];

// Room either side of the first and last date on the charts.
const HALF_DAY_S = 12 * 3600;

const span = (start: number, end: number) => `${start}–${end} %`;

/** The dates of sessions and assessments, in order, and where each one falls among them. */
function timeline(sessions: SessionProgress[], assessments: AssessmentProgress[]) {
  const at = (s: SessionProgress) => s.started_at_unix_s ?? 0;
  const x = [...new Set([...sessions.map(at), ...assessments.map((a) => a.finished_at_unix_s)])].sort((a, b) => a - b);
  const column = <T,>(items: T[], when: (t: T) => number, value: (t: T) => number | null) => {
    const out: (number | null)[] = x.map(() => null);
    for (const item of items) out[x.indexOf(when(item))] = value(item);
    return out;
  };
  return { x, sessionColumn: (v: (s: SessionProgress) => number | null) => column(sessions, at, v), assessmentColumn: (v: (a: AssessmentProgress) => number | null) => column(assessments, (a) => a.finished_at_unix_s, v) };
}

function supportText(s: SessionProgress): string {
  if (s.support.length === 0) return "—";
  return s.support.map((p) => `${span(p.start_percent, p.end_percent)}: ${fmt(p.stiffness_nm_per_rad, "N·m/rad", 0)}`).join(", ");
}

export function ProgressCard(props: { progress: ProgressOut | undefined; error: string }) {
  const sessions = useMemo(() => (props.progress?.sessions ?? []).filter((s) => s.started_at_unix_s !== null), [props.progress]);
  const assessments = useMemo(() => props.progress?.assessments ?? [], [props.progress]);

  const charts = useMemo(() => {
    if (sessions.length === 0 && assessments.length === 0) return null;
    const t = timeline(sessions, assessments);
    const range: uPlot.AlignedData = [
      t.x,
      t.sessionColumn((s) => s.knee_max_deg),
      t.sessionColumn((s) => s.knee_min_deg),
      t.assessmentColumn((a) => a.flexion_limit_deg),
      t.assessmentColumn((a) => a.extension_limit_deg),
      t.assessmentColumn((a) => a.catch_angle_deg),
    ];
    // One series per part of the gait cycle the schedules used, in gait-cycle order.
    const spans = [...new Map(sessions.flatMap((s) => s.support.map((p) => [`${p.start_percent}-${p.end_percent}`, p] as const))).values()].sort(
      (a, b) => a.start_percent - b.start_percent || a.end_percent - b.end_percent,
    );
    const supportSeries: SeriesSpec[] = [
      ...spans.map((p, i) => ({ label: `Gait cycle ${span(p.start_percent, p.end_percent)} at session end (N·m/rad)`, stroke: PHASE_COLOURS[i % PHASE_COLOURS.length] ?? "#334155", scale: "k", markers: true })),
      { label: "Passive stiffness, assessment (N·m/rad)", stroke: "#475569", scale: "k", dash: [6, 4], markers: true },
    ];
    const support: uPlot.AlignedData = [
      t.x,
      ...spans.map((p) => t.sessionColumn((s) => s.support.find((q) => q.start_percent === p.start_percent && q.end_percent === p.end_percent)?.stiffness_nm_per_rad ?? null)),
      t.assessmentColumn((a) => a.passive_stiffness_nm_per_rad),
    ];
    const cycles: uPlot.AlignedData = [t.x, t.sessionColumn((s) => s.gait_cycles)];
    return { range, support, supportSeries, cycles };
  }, [sessions, assessments]);

  return (
    <div className="card" aria-labelledby="progress-title">
      <h2 id="progress-title">Progress</h2>
      {props.error ? <Notice>{props.error}</Notice> : null}
      {charts ? (
        <>
          <Chart title="Knee range by date" data={charts.range} series={RANGE_SERIES} axes={RANGE_AXES} xLabel="Date" timeX xPad={HALF_DAY_S} testId="progress-range-chart" />
          {charts.supportSeries.length > 1 || assessments.some((a) => a.passive_stiffness_nm_per_rad !== null) ? (
            <Chart title="Support each part of the gait cycle needed at the end of each session" data={charts.support} series={charts.supportSeries} axes={SUPPORT_AXES} xLabel="Date" timeX xPad={HALF_DAY_S} testId="progress-support-chart" />
          ) : null}
          {sessions.length > 0 ? <Chart title="Gait cycles per session" data={charts.cycles} series={CYCLE_SERIES} axes={CYCLE_AXES} xLabel="Date" timeX xPad={HALF_DAY_S} height={160} testId="progress-cycles-chart" /> : null}
        </>
      ) : (
        <p className="muted">Progress appears after the first recorded session or assessment.</p>
      )}
      {sessions.length > 0 ? (
        <table className="table" data-testid="progress-table">
          <thead>
            <tr>
              <th scope="col">Date</th>
              <th scope="col">Support</th>
              <th scope="col" className="num">Knee range</th>
              <th scope="col" className="num">Gait cycles</th>
              <th scope="col">Stiffness at the end, per part of the gait cycle</th>
            </tr>
          </thead>
          <tbody>
            {sessions.map((s) => (
              <tr key={s.session_id}>
                <td>
                  <a href={`#/sessions/${s.session_id}`}>{fmtDate(s.started_at_unix_s)}</a>
                </td>
                <td>{s.support.length === 0 ? "No schedule" : s.assist_as_needed ? "Assist as needed" : "As scheduled"}</td>
                <td className="num">
                  {fmt(s.knee_min_deg, "°", 0)} to {fmt(s.knee_max_deg, "°", 0)}
                </td>
                <td className="num">{s.gait_cycles}</td>
                <td>{supportText(s)}</td>
              </tr>
            ))}
          </tbody>
        </table>
      ) : null}
    </div>
  );
}
