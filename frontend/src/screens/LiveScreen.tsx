import { memo, useEffect, useMemo, useRef, useState } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf, sentence } from "../api/errors";
import type { ControlMode, DeviceKind, GaitTiming, Session, TorqueController } from "../api/types";
import { useAuth } from "../auth";
import { ESTOP_EVENT } from "../components/EmergencyStop";
import { LiveKneeView } from "../components/KneeView";
import { Field, FormErrors, Loading, Notice } from "../components/ui";
import { LiveChart, type LiveAxis, type LiveSeries } from "../live/LiveChart";
import type { LiveConnection, LiveSample } from "../live/LiveConnection";
import { useLive } from "../live/LiveContext";
import { GAIT_PHASES, PHASE_LABELS, phaseLabel } from "../live/phases";
import { LIMITS } from "../schedule/model";
import { CONTROLLER_LABELS, fmt, GAIT_TIMING_LABELS, MODE_LABELS } from "../util/format";
import { navigate } from "../util/router";
import { useAsync } from "../util/useAsync";

const ANGLE_SERIES: LiveSeries[] = [
  { channel: "knee_angle_deg", label: "Knee angle (°)", stroke: "#0f766e" },
  { channel: "reference_angle_deg", label: "Reference (°)", stroke: "#64748b", dash: [6, 4] },
];
const ANGLE_AXES: LiveAxis[] = [{ scale: "y", label: "Knee angle (°)" }];
const TORQUE_SERIES: LiveSeries[] = [
  { channel: "desired_torque_nm", label: "Desired torque (N·m)", stroke: "#64748b", dash: [6, 4] },
  { channel: "measured_torque_nm", label: "Measured torque (N·m)", stroke: "#1d4ed8" },
];
const TORQUE_AXES: LiveAxis[] = [{ scale: "y", label: "Torque (N·m)" }];
const PHASE_SERIES: LiveSeries[] = [
  { channel: "stiffness_nm_per_rad", label: "Stiffness (N·m/rad)", stroke: "#7c3aed", scale: "k", paths: "stepped" },
  { channel: "gait_phase_index", label: "Gait phase", stroke: "#b45309", scale: "phase", paths: "stepped" },
];
const PHASE_AXES: LiveAxis[] = [
  { scale: "k", label: "Stiffness (N·m/rad)" },
  { scale: "phase", label: "Gait phase", side: 1, range: [-1, 6.5], values: (v) => (Number.isInteger(v) && v >= 0 && v < 7 ? String(v + 1) : "") },
];

export { isolatedViewUrl } from "../components/KneeView";

function query(name: string): string | null {
  const q = window.location.hash.split("?")[1] ?? "";
  return new URLSearchParams(q).get(name);
}

export function LiveScreen(props: { sessionId?: number }) {
  return props.sessionId === undefined ? <SessionSetup /> : <LiveSession sessionId={props.sessionId} />;
}

function SessionSetup() {
  const { user } = useAuth();
  const trainee = user?.role === "trainee";
  const patients = useAsync(() => call(api.GET("/api/patients")), []);
  const [patientId, setPatientId] = useState<number | null>(query("patient") ? Number(query("patient")) : null);
  const schedules = useAsync(
    () => (patientId === null ? Promise.resolve([]) : call(api.GET("/api/patients/{patient_id}/schedules", { params: { path: { patient_id: patientId } } }))),
    [patientId],
  );
  const [versionId, setVersionId] = useState<number | null>(null);
  const [mode, setMode] = useState<ControlMode>("transparent");
  const [gaitTiming, setGaitTiming] = useState<GaitTiming>("trajectory");
  const [controller, setController] = useState<TorqueController>("hinf");
  const [device, setDevice] = useState<DeviceKind>("simulated");
  const [serial, setSerial] = useState("SIM-0001");
  const [errors, setErrors] = useState<Record<string, string>>({});
  const [error, setError] = useState("");

  useEffect(() => {
    if (patientId === null && patients.data && patients.data.length > 0) setPatientId(patients.data[0]!.id);
  }, [patients.data, patientId]);
  useEffect(() => {
    setVersionId(schedules.data?.[0]?.latest.id ?? null);
  }, [schedules.data]);

  // Impedance modes take their stiffness and damping from a schedule version.
  const usesSchedule = mode === "variable_impedance" || mode === "fixed_impedance";
  // Only variable impedance follows the gait phase by schedule; the others keep the paper's timing.
  const choosesPace = mode === "variable_impedance";

  async function create() {
    if (patientId === null) return;
    setErrors({});
    setError("");
    try {
      const s = await call(
        api.POST("/api/sessions", {
          body: { patient_id: patientId, schedule_version_id: usesSchedule ? versionId : null, mode, gait_timing: choosesPace ? gaitTiming : "trajectory", torque_controller: controller, device, device_serial: serial },
        }),
      );
      navigate(`/sessions/${s.id}/live`);
    } catch (e) {
      if (e instanceof ApiError) setErrors(e.fieldErrors);
      setError(messageOf(e));
    }
  }

  return (
    <section aria-labelledby="setup-title">
      <div className="page-head">
        <h1 id="setup-title">New session</h1>
      </div>
      {patients.error ? <Notice>{patients.error}</Notice> : null}
      <FormErrors message={error} errors={errors} shown={["patient_id", "mode", ...(usesSchedule ? ["schedule_version_id"] : []), ...(choosesPace ? ["gait_timing"] : []), "torque_controller", "device", "device_serial"]} />
      <div className="card form-grid">
        <fieldset>
          <legend>Patient and schedule</legend>
          <Field label="Patient" error={errors.patient_id}>
            {(id) => (
              <select id={id} value={patientId ?? ""} onChange={(e) => setPatientId(Number(e.target.value))}>
                {patients.data?.map((p) => (
                  <option key={p.id} value={p.id}>
                    {p.last_name}, {p.first_name} (#{p.record_number})
                  </option>
                ))}
              </select>
            )}
          </Field>
          <Field label="Mode" error={errors.mode}>
            {(id) => (
              <select id={id} value={mode} onChange={(e) => setMode(e.target.value as ControlMode)}>
                {Object.entries(MODE_LABELS).map(([v, l]) => (
                  <option key={v} value={v}>
                    {l}
                  </option>
                ))}
              </select>
            )}
          </Field>
          {usesSchedule ? (
            <Field label="Stiffness schedule" error={errors.schedule_version_id}>
              {(id) => (
                <select id={id} value={versionId ?? ""} onChange={(e) => setVersionId(Number(e.target.value))}>
                  {schedules.data?.length === 0 ? <option value="">No schedule for this patient</option> : null}
                  {schedules.data?.map((s) => (
                    <option key={s.id} value={s.latest.id}>
                      {s.name} (version {s.latest.version})
                    </option>
                  ))}
                </select>
              )}
            </Field>
          ) : null}
          {choosesPace ? (
            <div className={`field${errors.gait_timing ? " has-error" : ""}`}>
              <span className="field-label" id="pace-label">
                Pace
              </span>
              <div className="choice-list" role="radiogroup" aria-labelledby="pace-label" aria-describedby={errors.gait_timing ? "pace-err" : undefined}>
                {(["trajectory", "online"] as const).map((t) => (
                  <label key={t} className={`choice${t === gaitTiming ? " selected" : ""}`}>
                    <input type="radio" name="gait_timing" value={t} checked={t === gaitTiming} onChange={() => setGaitTiming(t)} />
                    <span>
                      <strong>{GAIT_TIMING_LABELS[t]!.short}</strong>
                      <span className="muted small"> ({GAIT_TIMING_LABELS[t]!.detail})</span>
                    </span>
                  </label>
                ))}
              </div>
              {errors.gait_timing ? (
                <div className="field-error" id="pace-err" role="alert">
                  {errors.gait_timing}
                </div>
              ) : null}
            </div>
          ) : null}
        </fieldset>
        <fieldset>
          <legend>Device</legend>
          <Field label="Torque controller" error={errors.torque_controller}>
            {(id) => (
              <select id={id} value={controller} onChange={(e) => setController(e.target.value as TorqueController)}>
                {Object.entries(CONTROLLER_LABELS).map(([v, l]) => (
                  <option key={v} value={v}>
                    {l}
                  </option>
                ))}
              </select>
            )}
          </Field>
          <Field label="Device" error={errors.device}>
            {(id) => (
              <select id={id} value={device} onChange={(e) => setDevice(e.target.value as DeviceKind)} disabled={trainee}>
                <option value="simulated">Simulated orthosis</option>
                {!trainee ? <option value="real">Orthosis (EPOS drive)</option> : null}
              </select>
            )}
          </Field>
          <Field label="Device serial number" error={errors.device_serial}>
            {(id) => <input id={id} value={serial} onChange={(e) => setSerial(e.target.value)} />}
          </Field>
        </fieldset>
        <div className="actions">
          <button type="button" className="btn btn-primary" disabled={patientId === null} onClick={() => void create()}>
            Prepare session
          </button>
        </div>
      </div>
    </section>
  );
}

/** The live numbers: what each read-out shows of the newest sample. */
const READOUTS: { label: string; show: (s: LiveSample) => string }[] = [
  { label: "Knee angle", show: (s) => fmt(s.knee_angle_deg, "°") },
  { label: "Reference", show: (s) => fmt(s.reference_angle_deg, "°") },
  { label: "Desired torque", show: (s) => fmt(s.desired_torque_nm, "N·m", 2) },
  { label: "Measured torque", show: (s) => fmt(s.measured_torque_nm, "N·m", 2) },
  { label: "Gait phase", show: (s) => phaseLabel(s.gait_phase) },
  { label: "Stiffness", show: (s) => fmt(s.stiffness_nm_per_rad, "N·m/rad", 0) },
];

/**
 * The live numbers, 10 times a second (readable; the charts run at the display rate on their own).
 * They are written straight into their text nodes: a React state here would re-render the whole
 * live screen ten times a second on the main thread that also draws the charts and takes the stop.
 */
const LiveReadouts = memo(function LiveReadouts(props: { conn: LiveConnection }) {
  const values = useRef<(HTMLDivElement | null)[]>([]);
  useEffect(() => {
    let shown: LiveSample | null = null;
    const t = window.setInterval(() => {
      const s = props.conn.latest;
      if (!s || s === shown) return;
      shown = s;
      READOUTS.forEach((r, i) => {
        const el = values.current[i];
        const text = r.show(s);
        if (el && el.textContent !== text) el.textContent = text;
      });
    }, 100);
    return () => window.clearInterval(t);
  }, [props.conn]);
  return (
    <div className="readouts" aria-live="off">
      {READOUTS.map((r, i) => (
        <div className="stat" key={r.label}>
          <div className="stat-label">{r.label}</div>
          <div
            className="stat-value"
            ref={(el) => {
              values.current[i] = el;
            }}
          >
            —
          </div>
        </div>
      ))}
    </div>
  );
});

function LiveSession(props: { sessionId: number }) {
  const id = props.sessionId;
  const { conn, status, lastFault } = useLive();
  const pathP = { params: { path: { session_id: id } } };
  const sessionQ = useAsync(() => call(api.GET("/api/sessions/{session_id}", pathP)), [id]);
  const [session, setSession] = useState<Session | null>(null);
  const [error, setError] = useState("");
  const [k, setK] = useState(25);
  const [b, setB] = useState(0);
  const [impErrors, setImpErrors] = useState<Record<string, string>>({});
  const [impMsg, setImpMsg] = useState("");
  const [note, setNote] = useState("");

  useEffect(() => {
    if (sessionQ.data) setSession(sessionQ.data);
  }, [sessionQ.data]);

  // The session can change without this screen asking: a stop, a fault, a lost heartbeat, another
  // console. Reload it after a stop and every 2 s while it is open.
  const open = session?.state === "running" || session?.state === "paused";
  useEffect(() => {
    const reload = () => {
      call(api.GET("/api/sessions/{session_id}", { params: { path: { session_id: id } } }))
        .then(setSession)
        .catch(() => {});
    };
    window.addEventListener(ESTOP_EVENT, reload);
    const t = open ? window.setInterval(reload, 2000) : undefined;
    return () => {
      window.removeEventListener(ESTOP_EVENT, reload);
      window.clearInterval(t);
    };
  }, [id, open]);

  async function control(action: "start" | "pause" | "stop") {
    setError("");
    try {
      const p = action === "start" ? "/api/sessions/{session_id}/start" : action === "pause" ? "/api/sessions/{session_id}/pause" : "/api/sessions/{session_id}/stop";
      setSession(await call(api.POST(p, pathP)));
    } catch (e) {
      setError(messageOf(e));
    }
  }

  async function applyImpedance() {
    setImpErrors({});
    setImpMsg("");
    try {
      await call(api.POST("/api/sessions/{session_id}/impedance", { ...pathP, body: { stiffness_nm_per_rad: k, damping_nm_s_per_rad: b } }));
      setImpMsg(`Applied: ${fmt(k, "N·m/rad")}, ${fmt(b, "N·m·s/rad")}.`);
    } catch (e) {
      if (e instanceof ApiError) setImpErrors(e.fieldErrors);
      setImpMsg(messageOf(e));
    }
  }

  async function addNote() {
    if (!note.trim()) return;
    try {
      await call(api.POST("/api/sessions/{session_id}/events", { ...pathP, body: { text: note.trim() } }));
      setNote("");
    } catch (e) {
      setError(messageOf(e));
    }
  }

  const ring = conn.ring;
  const charts = useMemo(
    () => (
      <>
        <LiveChart ring={ring} title="Knee angle and reference" series={ANGLE_SERIES} axes={ANGLE_AXES} testId="chart-angle" />
        <LiveChart ring={ring} title="Desired and measured torque" series={TORQUE_SERIES} axes={TORQUE_AXES} testId="chart-torque" />
        <LiveChart ring={ring} title="Gait phase and stiffness" series={PHASE_SERIES} axes={PHASE_AXES} testId="chart-phase" />
      </>
    ),
    [ring],
  );

  if (sessionQ.error) return <Notice>{sessionQ.error}</Notice>;
  if (!session) return <Loading />;
  const running = session.state === "running";
  // A finished or emergency-stopped session is over: nothing to start, pause or finish.
  const ended = session.state === "stopped" || session.state === "aborted";
  const fault = status.fault || lastFault?.code;
  return (
    <section aria-labelledby="live-title" className="live">
      <div className="page-head">
        <h1 id="live-title">
          Live session <span className="muted">#{session.id} · {MODE_LABELS[session.mode] ?? session.mode} · {CONTROLLER_LABELS[session.torque_controller] ?? session.torque_controller}</span>
        </h1>
        <div className="actions">
          <span className={`state-pill state-${session.state}`} data-testid="session-state">
            {session.state}
          </span>
          <button type="button" className="btn btn-primary" disabled={running || ended} onClick={() => void control("start")}>
            {session.state === "paused" ? "Resume" : "Start"}
          </button>
          <button type="button" className="btn" disabled={!running} onClick={() => void control("pause")}>
            Pause
          </button>
          <button type="button" className="btn" disabled={ended} onClick={() => void control("stop")}>
            Finish
          </button>
          <a className="btn" href={`#/sessions/${session.id}`}>
            Review
          </a>
        </div>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {session.state === "aborted" ? (
        <Notice kind="warn">
          <span data-testid="session-ended">This session was ended by the emergency stop; its recording is kept for the review. Prepare a new session to continue.</span>
        </Notice>
      ) : null}
      {session.state === "stopped" ? (
        <Notice kind="ok">
          <span data-testid="session-ended">This session is finished; open the review for its charts, metrics and exports.</span>
        </Notice>
      ) : null}
      {fault ? (
        <Notice>
          Fault {fault}: {sentence(status.fault_reason || lastFault?.reason || "no reason reported")} The drive is stopped; see the{" "}
          <a href="#/device">device panel</a>.
        </Notice>
      ) : null}
      <LiveReadouts conn={conn} />
      <div className="live-grid">
        <div className="live-charts">{charts}</div>
        <aside className="live-side">
          <div className="card">
            <h2>3D view</h2>
            <LiveKneeView />
          </div>
          <div className="card">
            <h2>Adjust impedance</h2>
            <Field label="Stiffness" unit="N·m/rad" error={impErrors.stiffness_nm_per_rad}>
              {(fid) => (
                <div className="slider-row">
                  <input id={fid} type="range" min={LIMITS.stiffness_nm_per_rad.min} max={LIMITS.stiffness_nm_per_rad.max} step={1} value={k} onChange={(e) => setK(Number(e.target.value))} />
                  <output>{fmt(k, "N·m/rad", 0)}</output>
                </div>
              )}
            </Field>
            <Field label="Damping" unit="N·m·s/rad" error={impErrors.damping_nm_s_per_rad}>
              {(fid) => (
                <div className="slider-row">
                  <input id={fid} type="range" min={LIMITS.damping_nm_s_per_rad.min} max={LIMITS.damping_nm_s_per_rad.max} step={0.5} value={b} onChange={(e) => setB(Number(e.target.value))} />
                  <output>{fmt(b, "N·m·s/rad", 1)}</output>
                </div>
              )}
            </Field>
            <button type="button" className="btn btn-primary" onClick={() => void applyImpedance()}>
              Apply
            </button>
            {impMsg ? <p className="small">{impMsg}</p> : null}
          </div>
          <div className="card">
            <h2>Note</h2>
            <textarea rows={2} aria-label="Session note" value={note} onChange={(e) => setNote(e.target.value)} />
            <button type="button" className="btn btn-small" onClick={() => void addNote()}>
              Add note
            </button>
          </div>
          <div className="card small">
            <h2>Phases</h2>
            <ol className="phase-legend">
              {GAIT_PHASES.map((p) => (
                <li key={p}>{PHASE_LABELS[p]}</li>
              ))}
            </ol>
          </div>
        </aside>
      </div>
    </section>
  );
}
