import { useMemo, useState, type ReactNode } from "react";
import type uPlot from "uplot";
import { api, call, callAs } from "../api/client";
import type { Metrics, SamplesOut } from "../api/types";
import { messageOf } from "../api/errors";
import { Chart, type AxisSpec, type SeriesSpec } from "../components/Chart";
import { ReplayKneeView } from "../components/KneeView";
import { Loading, Notice } from "../components/ui";
import { faultWords } from "../live/faultWords";
import { phaseIndex } from "../live/phases";
import { CONTROLLER_LABELS, fmt, fmtDate, fmtDuration, GAIT_TIMING_LABELS, MODE_LABELS, sessionStateWords } from "../util/format";
import { useAsync } from "../util/useAsync";

const FORMATS = [
  { fmt: "csv", label: "CSV" },
  { fmt: "parquet", label: "Parquet" },
  { fmt: "c3d", label: "C3D" },
  { fmt: "json", label: "JSON" },
  { fmt: "pdf", label: "PDF report" },
  { fmt: "zip", label: "All (ZIP)" },
] as const;

const EVENT_LABELS: Record<string, string> = {
  start: "Started",
  pause: "Paused",
  resume: "Resumed",
  stop: "Finished",
  estop: "Emergency stop",
  fault: "Fault",
  schedule_change: "Impedance changed",
  mode_change: "Mode changed",
  note: "Note",
  command: "Controller command",
};

const ANGLE: SeriesSpec[] = [
  { label: "Knee angle (°)", stroke: "#0f766e" },
  { label: "Reference (°)", stroke: "#64748b", dash: [6, 4] },
];
const TORQUE: SeriesSpec[] = [
  { label: "Desired torque (N·m)", stroke: "#64748b", dash: [6, 4] },
  { label: "Measured torque (N·m)", stroke: "#1d4ed8" },
];
const PHASE: SeriesSpec[] = [
  { label: "Stiffness (N·m/rad)", stroke: "#7c3aed", scale: "k" },
  { label: "Gait phase (1–7)", stroke: "#b45309", scale: "phase" },
];
const AX_ANGLE: AxisSpec[] = [{ scale: "y", label: "Knee angle (°)" }];
// At least 2 N·m tall: a resting knee's torque is a flat line, not noise at full height.
const AX_TORQUE: AxisSpec[] = [{ scale: "y", label: "Torque (N·m)", minSpan: 2 }];
const AX_PHASE: AxisSpec[] = [
  { scale: "k", label: "Stiffness (N·m/rad)" },
  { scale: "phase", label: "Gait phase", side: 1 },
];

export function SessionReview(props: { sessionId: number }) {
  const id = props.sessionId;
  const p = { params: { path: { session_id: id } } };
  const session = useAsync(() => call(api.GET("/api/sessions/{session_id}", p)), [id]);
  const metrics = useAsync(() => callAs<Metrics>(api.GET("/api/sessions/{session_id}/metrics", p)), [id]);
  const events = useAsync(() => call(api.GET("/api/sessions/{session_id}/events", p)), [id]);
  const samples = useAsync(() => callAs<SamplesOut>(api.GET("/api/sessions/{session_id}/samples", { params: { path: { session_id: id }, query: { max_points: 2000 } } })), [id]);
  const [pseudonymised, setPseudonymised] = useState(true);
  const [note, setNote] = useState("");
  const [error, setError] = useState("");

  const data = useMemo(() => {
    const s = samples.data?.samples ?? [];
    if (s.length === 0) return null;
    // Session time: seconds from the recording's first sample, not the controller's clock.
    const t0 = s[0]!.t_s;
    const t = s.map((x) => x.t_s - t0);
    return {
      angle: [t, s.map((x) => x.knee_angle_deg), s.map((x) => x.reference_angle_deg)] as uPlot.AlignedData,
      torque: [t, s.map((x) => x.desired_torque_nm), s.map((x) => x.measured_torque_nm)] as uPlot.AlignedData,
      phase: [t, s.map((x) => x.stiffness_nm_per_rad), s.map((x) => { const i = phaseIndex(x.gait_phase); return i < 0 ? null : i + 1; })] as uPlot.AlignedData,
    };
  }, [samples.data]);

  async function addNote() {
    if (!note.trim()) return;
    try {
      await call(api.POST("/api/sessions/{session_id}/events", { ...p, body: { text: note.trim() } }));
      setNote("");
      events.reload();
    } catch (e) {
      setError(messageOf(e));
    }
  }

  if (session.error) return <Notice>{session.error}</Notice>;
  const s = session.data;
  if (!s) return <Loading />;
  const m = metrics.data;
  return (
    <section aria-labelledby="rev-title">
      <div className="page-head">
        <h1 id="rev-title">
          Session review <span className="muted">#{s.id} · {fmtDate(s.started_at_unix_s ?? s.created_at_unix_s)}</span>
        </h1>
        <div className="actions">
          {s.state === "running" || s.state === "paused" || s.state === "created" ? (
            <a className="btn btn-primary" href={`#/sessions/${s.id}/live`}>
              Back to the live session
            </a>
          ) : null}
          <a className="btn" href={`#/patients/${s.patient_id}`}>
            Back to patient
          </a>
        </div>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {s.recording_complete === false ? <Notice kind="warn">The recording is incomplete: {s.incomplete_reason || "reason not recorded"}.</Notice> : null}
      <div className="grid-2">
        <div className="card">
          <h2>Session</h2>
          <dl className="facts">
            <dt>Mode</dt>
            <dd>{MODE_LABELS[s.mode] ?? s.mode}</dd>
            {s.mode === "variable_impedance" ? (
              <>
                <dt>Pace</dt>
                <dd>{paceLabel(s.gait_timing)}</dd>
              </>
            ) : null}
            <dt>Torque controller</dt>
            <dd>{CONTROLLER_LABELS[s.torque_controller] ?? s.torque_controller}</dd>
            <dt>Device</dt>
            <dd>
              {s.device} · {s.device_serial}
            </dd>
            <dt>State</dt>
            <dd>{sessionStateWords(s)}</dd>
            <dt>Samples</dt>
            <dd>{s.sample_count}</dd>
          </dl>
        </div>
        <div className="card">
          <h2>Metrics</h2>
          {metrics.error ? <Notice>{metrics.error}</Notice> : null}
          {m ? (
            <dl className="facts" data-testid="metrics">
              <dt>Duration</dt>
              <dd>{fmtDuration(m.duration_s)}</dd>
              <dt>Gait cycles</dt>
              <dd>{m.gait_cycles ?? "—"}</dd>
              <dt>Knee range of motion</dt>
              <dd>
                {fmt(m.knee_rom_deg, "°")} ({fmt(m.knee_min_deg, "°")} to {fmt(m.knee_max_deg, "°")})
              </dd>
              <dt>Cadence</dt>
              <dd>{fmt(m.cadence_steps_per_min, "steps/min", 0)}</dd>
              <dt>Torque rms error</dt>
              <dd>{fmt(m.rms_torque_error_nm, "N·m", 2)}</dd>
              <dt>Mean stiffness</dt>
              <dd>{fmt(m.mean_stiffness_nm_per_rad, "N·m/rad", 0)}</dd>
              <dt>Work by the orthosis</dt>
              <dd>
                {fmt(m.assistance_work_positive_j, "J", 1)} positive, {fmt(m.assistance_work_net_j, "J", 1)} net
              </dd>
              <dt>Control loop</dt>
              <dd>
                {fmt(m.loop_period_mean_us, "µs", 0)} mean period, {fmt(m.loop_jitter_us, "µs", 0)} jitter, {m.overruns ?? "—"} overruns
              </dd>
            </dl>
          ) : null}
        </div>
      </div>
      <div className="card">
        <h2>Whole session</h2>
        {samples.error ? <Notice>{samples.error}</Notice> : null}
        {data ? (
          <>
            <Chart title="Knee angle and reference" data={data.angle} series={ANGLE} axes={AX_ANGLE} xLabel="Session time (s)" testId="review-angle" />
            <Chart title="Desired and measured torque" data={data.torque} series={TORQUE} axes={AX_TORQUE} xLabel="Session time (s)" />
            <Chart title="Stiffness and gait phase" data={data.phase} series={PHASE} axes={AX_PHASE} xLabel="Session time (s)" />
          </>
        ) : (
          <p className="muted">No samples recorded.</p>
        )}
      </div>
      {data ? (
        <div className="card">
          <h2>3D replay</h2>
          <ReplayKneeView sessionId={s.id} />
        </div>
      ) : null}
      <div className="grid-2">
        <div className="card">
          <h2>Events and notes</h2>
          <ul className="events">
            {events.data?.map((e) => (
              <li key={e.id}>
                <span className="muted small">{fmtDate(e.at_unix_s)}</span> <strong>{EVENT_LABELS[e.kind] ?? e.kind}</strong> {describe(e.kind, e.detail)}
              </li>
            ))}
          </ul>
          <textarea rows={2} aria-label="New note" value={note} onChange={(e) => setNote(e.target.value)} />
          <button type="button" className="btn btn-small" onClick={() => void addNote()}>
            Add note
          </button>
        </div>
        <div className="card">
          <h2>Export</h2>
          <label className="check">
            <input type="checkbox" checked={pseudonymised} onChange={(e) => setPseudonymised(e.target.checked)} /> Pseudonymised (no name, no birth date)
          </label>
          <div className="export-buttons">
            {FORMATS.map((f) => (
              <a key={f.fmt} className="btn" href={`/api/sessions/${s.id}/export/${f.fmt}?pseudonymised=${pseudonymised}`} download>
                {f.label}
              </a>
            ))}
          </div>
        </div>
      </div>
    </section>
  );
}

/** An event's detail in words; a fault's code stays for the engineer in a detail line. */
function describe(kind: string, detail: Record<string, unknown>): ReactNode {
  if (typeof detail.text === "string") return detail.text;
  if (kind === "fault" && typeof detail.code === "string") {
    return (
      <>
        {faultWords(detail.code).cause}.<span className="detail">Detail for the engineer: {detail.code}</span>
      </>
    );
  }
  if (kind === "mode_change" && typeof detail.mode === "string") return MODE_LABELS[detail.mode] ?? detail.mode;
  if (typeof detail.stiffness_scale_percent === "number") return `Stiffness ${detail.stiffness_scale_percent} % of the schedule`;
  if (typeof detail.stiffness_nm_per_rad === "number") {
    return `Stiffness ${fmt(detail.stiffness_nm_per_rad, "N·m/rad", 0)}, damping ${fmt(Number(detail.damping_nm_s_per_rad ?? 0), "N·m·s/rad", 1)}`;
  }
  if (typeof detail.reason === "string") return detail.reason;
  return "";
}

function paceLabel(timing: string): string {
  const label = GAIT_TIMING_LABELS[timing];
  return label ? `${label.short} (${label.detail})` : timing;
}
