// A running session as the therapist sees it: the live numbers and charts, the 3D view, live
// controls that work in the session's mode, and one stop state: a single banner in plain words with
// the cause and the next step, charts held at the stop, and resume in place or a new session.
import { memo, useEffect, useMemo, useRef, useState } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf } from "../api/errors";
import type { Session } from "../api/types";
import { ESTOP_EVENT } from "../components/EmergencyStop";
import { FaultDetail, FaultSentence, ResetFaultButton, useFault } from "../components/FaultPanel";
import { LiveKneeView } from "../components/KneeView";
import { TorqueFeel } from "../components/TorqueFeel";
import { ConfirmDialog, Field, Loading, Notice } from "../components/ui";
import { LiveChart, type LiveAxis, type LiveSeries } from "../live/LiveChart";
import type { LiveConnection, LiveSample } from "../live/LiveConnection";
import { useLive } from "../live/LiveContext";
import { GAIT_PHASES, PHASE_LABELS, phaseLabel } from "../live/phases";
import { LIMITS } from "../schedule/model";
import { CONTROLLER_LABELS, fmt, MODE_LABELS, sessionStateWords } from "../util/format";
import { navigate } from "../util/router";
import { useAsync } from "../util/useAsync";
import { AssistPanel } from "./AssistPanel";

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


/** The session's state in words, as the pill shows it; a running session the orthosis has stopped
 * says so (the backend keeps it running so that it can be resumed in place). */
function stateWords(session: Session, stopped: boolean): string {
  return session.state === "running" && stopped ? "Stopped" : sessionStateWords(session);
}

/** Live controls the session's mode accepts (backend/live_controls.py). */
function LiveControls(props: { session: Session; onError: (msg: string) => void }) {
  const { status } = useLive();
  const pathP = { params: { path: { session_id: props.session.id } } };
  const [percent, setPercent] = useState(100);
  const [k, setK] = useState(25);
  const [b, setB] = useState(0);
  const [fieldErrors, setFieldErrors] = useState<Record<string, string>>({});
  const [msg, setMsg] = useState("");
  const live = props.session.state === "running" || props.session.state === "paused";
  const own = props.session.mode;
  const now = status.mode || own;

  async function run(action: () => Promise<unknown>, done: string) {
    setFieldErrors({});
    setMsg("");
    try {
      await action();
      setMsg(done);
    } catch (e) {
      if (e instanceof ApiError) setFieldErrors(e.fieldErrors);
      setMsg(messageOf(e));
    }
  }
  const switchTo = (mode: "session" | "transparent" | "position_hold", done: string) =>
    run(() => call(api.POST("/api/sessions/{session_id}/live-mode", { ...pathP, body: { mode } })), done);

  return (
    <div className="card" data-testid="live-controls">
      <h2>Live controls</h2>
      {!status.fault ? <TorqueFeel stopped={false} /> : null}
      {own === "variable_impedance" ? (
        <Field label="Stiffness, percent of the schedule" unit="%" error={fieldErrors.percent}>
          {(fid) => (
            <div className="slider-row">
              <input id={fid} type="range" min={10} max={150} step={5} value={percent} onChange={(e) => setPercent(Number(e.target.value))} disabled={!live} />
              <output>{fmt(percent, "%", 0)}</output>
            </div>
          )}
        </Field>
      ) : null}
      {own === "variable_impedance" ? (
        <button type="button" className="btn btn-primary" disabled={!live} onClick={() => void run(() => call(api.POST("/api/sessions/{session_id}/stiffness-scale", { ...pathP, body: { percent } })), `Stiffness now ${percent} % of the schedule.`)}>
          Apply stiffness
        </button>
      ) : null}
      {own === "fixed_impedance" ? (
        <>
          <Field label="Stiffness" unit="N·m/rad" error={fieldErrors.stiffness_nm_per_rad}>
            {(fid) => (
              <div className="slider-row">
                <input id={fid} type="range" min={LIMITS.stiffness_nm_per_rad.min} max={LIMITS.stiffness_nm_per_rad.max} step={1} value={k} onChange={(e) => setK(Number(e.target.value))} />
                <output>{fmt(k, "N·m/rad", 0)}</output>
              </div>
            )}
          </Field>
          <Field label="Damping" unit="N·m·s/rad" error={fieldErrors.damping_nm_s_per_rad}>
            {(fid) => (
              <div className="slider-row">
                <input id={fid} type="range" min={LIMITS.damping_nm_s_per_rad.min} max={LIMITS.damping_nm_s_per_rad.max} step={0.5} value={b} onChange={(e) => setB(Number(e.target.value))} />
                <output>{fmt(b, "N·m·s/rad", 1)}</output>
              </div>
            )}
          </Field>
          <button type="button" className="btn btn-primary" disabled={!live} onClick={() => void run(() => call(api.POST("/api/sessions/{session_id}/impedance", { ...pathP, body: { stiffness_nm_per_rad: k, damping_nm_s_per_rad: b } })), `Applied: ${fmt(k, "N·m/rad")}, ${fmt(b, "N·m·s/rad")}.`)}>
            Apply impedance
          </button>
        </>
      ) : null}
      {own !== "torque_tracking" && live ? (
        <div className="actions mode-switch" role="group" aria-label="Switch the mode">
          {now !== "transparent" ? (
            <button type="button" className="btn" disabled={!live} onClick={() => void switchTo("transparent", "Now transparent: the orthosis follows the leg.")}>
              Switch to transparent
            </button>
          ) : null}
          {now !== "position_hold" ? (
            <button type="button" className="btn" disabled={!live} onClick={() => void switchTo("position_hold", "The knee is held where it is.")}>
              Hold the knee
            </button>
          ) : null}
          {now !== own ? (
            <button type="button" className="btn" disabled={!live} onClick={() => void switchTo("session", `Back to ${MODE_LABELS[own] ?? own}.`)}>
              Back to {MODE_LABELS[own] ?? own}
            </button>
          ) : null}
        </div>
      ) : null}
      {msg ? (
        <p className="small" role="status" data-testid="live-controls-message">
          {msg}
        </p>
      ) : null}
    </div>
  );
}

export function LiveSession(props: { sessionId: number }) {
  const id = props.sessionId;
  const { conn, status, refreshStatus } = useLive();
  const fault = useFault();
  const pathP = { params: { path: { session_id: id } } };
  const sessionQ = useAsync(() => call(api.GET("/api/sessions/{session_id}", pathP)), [id]);
  const [session, setSession] = useState<Session | null>(null);
  const [error, setError] = useState("");
  const [note, setNote] = useState("");
  // A stop seen on this screen: after its reset the running session waits to be resumed in place.
  const [sawStop, setSawStop] = useState(false);

  useEffect(() => {
    if (sessionQ.data) setSession(sessionQ.data);
  }, [sessionQ.data]);
  useEffect(() => {
    if (fault.code) setSawStop(true);
  }, [fault.code]);
  useEffect(() => {
    if (status.enabled) setSawStop(false);
  }, [status.enabled]);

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

  async function control(action: "start" | "pause" | "stop" | "resume_in_place") {
    setError("");
    try {
      if (action === "resume_in_place") {
        // The session is still running for the backend; pause and resume enables the orthosis
        // again through its ramp, and both are recorded.
        await call(api.POST("/api/sessions/{session_id}/pause", pathP));
        setSession(await call(api.POST("/api/sessions/{session_id}/start", pathP)));
        return;
      }
      const p = action === "start" ? "/api/sessions/{session_id}/start" : action === "pause" ? "/api/sessions/{session_id}/pause" : "/api/sessions/{session_id}/stop";
      setSession(await call(api.POST(p, pathP)));
      if (action === "pause") void refreshStatus(); // how far the orthosis has come to rest
    } catch (e) {
      setError(messageOf(e));
    }
  }

  /** The therapy goes on in a new session with the same settings, started at once. */
  async function continueInNewSession() {
    if (!session) return;
    setError("");
    try {
      const s = await call(
        api.POST("/api/sessions", {
          body: {
            patient_id: session.patient_id,
            schedule_version_id: session.schedule_version_id,
            mode: session.mode,
            gait_timing: session.gait_timing,
            torque_controller: session.torque_controller,
            device: session.device,
            device_serial: session.device_serial,
            ...(session.signal ? { signal: session.signal } : {}),
          },
        }),
      );
      await call(api.POST("/api/sessions/{session_id}/start", { params: { path: { session_id: s.id } } }));
      navigate(`/sessions/${s.id}/live`);
    } catch (e) {
      setError(messageOf(e));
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

  const running = session?.state === "running";
  const ended = session?.state === "stopped" || session?.state === "aborted";
  // After Pause the orthosis ramps its torque down before it is at rest; the controller refuses an
  // enable until then, so Resume waits for the device to report it stopped (a stale "enabled"
  // from before the pause counts as moving: it is only trusted once a newer status says so).
  const comingToRest = session?.state === "paused" && Boolean(status.enabled);
  const waitingResume = running && sawStop && !fault.code && !status.enabled;
  // The charts hold what they showed when a running session stopped; before Start they stay live
  // (the knee is watched while the session is prepared), whatever fault waits for its reset.
  const stopped = (Boolean(fault.code) && open) || ended || waitingResume;
  // Session time: the controller time of the session's first sample, from its sequence number.
  const latestSeq = conn.latest?.seq;
  const origin = useMemo(() => {
    const first = session?.first_seq;
    const rate = status.loop_rate_hz;
    const latest = conn.latest;
    if (first === null || first === undefined || !rate || !latest) return null;
    return latest.t_s - (latest.seq - first) / rate;
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [session?.first_seq, status.loop_rate_hz, latestSeq === undefined]);

  const ring = conn.ring;
  const charts = useMemo(
    () => (
      <>
        <LiveChart ring={ring} title="Knee angle and reference" series={ANGLE_SERIES} axes={ANGLE_AXES} testId="chart-angle" frozen={stopped} originS={origin} />
        <LiveChart ring={ring} title="Desired and measured torque" series={TORQUE_SERIES} axes={TORQUE_AXES} testId="chart-torque" frozen={stopped} originS={origin} />
        <LiveChart ring={ring} title="Gait phase and stiffness" series={PHASE_SERIES} axes={PHASE_AXES} testId="chart-phase" frozen={stopped} originS={origin} />
      </>
    ),
    [ring, stopped, origin],
  );

  if (sessionQ.error) return <Notice>{sessionQ.error}</Notice>;
  if (!session) return <Loading />;

  // One banner at most: the latched fault first, then how the session ended or waits.
  let banner: React.ReactNode = null;
  if (fault.code) {
    banner = (
      <div className="notice notice-error stop-banner" role="alert" data-testid="stop-banner">
        <div>
          The orthosis has stopped. <FaultSentence code={fault.code} />
        </div>
        {error ? <div>{error}</div> : null}
        <TorqueFeel stopped />
        <div className="actions">
          <ResetFaultButton code={fault.code} reason={fault.reason} onError={setError} />
        </div>
        <FaultDetail code={fault.code} reason={fault.reason} />
      </div>
    );
  } else if (session.state === "aborted") {
    banner = (
      <div className="notice notice-warn stop-banner" role="status" data-testid="stop-banner">
        <div data-testid="session-ended">STOP ended this session; its recording is kept for the review.</div>
        {error ? <div>{error}</div> : null}
        <div className="actions">
          <button type="button" className="btn btn-primary" onClick={() => void continueInNewSession()}>
            Continue in a new session
          </button>
          <a className="btn" href={`#/sessions/${session.id}`}>
            Review this session
          </a>
        </div>
      </div>
    );
  } else if (waitingResume) {
    banner = (
      <div className="notice notice-warn stop-banner" role="status" data-testid="stop-banner">
        <div>The fault is reset; the orthosis is off. Resume when the patient is ready.</div>
        {error ? <div>{error}</div> : null}
        <div className="actions">
          <button type="button" className="btn btn-primary" onClick={() => void control("resume_in_place")}>
            Resume in place
          </button>
        </div>
      </div>
    );
  } else if (session.state === "stopped") {
    banner = (
      <div className="notice notice-ok stop-banner" role="status" data-testid="stop-banner">
        <span data-testid="session-ended">This session is finished; open the review for its charts, metrics and exports.</span>
        {error ? <div>{error}</div> : null}
      </div>
    );
  } else if (error) {
    banner = <Notice>{error}</Notice>;
  }

  return (
    <section aria-labelledby="live-title" className="live">
      <div className="page-head">
        <h1 id="live-title">
          Live session <span className="muted">#{session.id} · {MODE_LABELS[session.mode] ?? session.mode} · {CONTROLLER_LABELS[session.torque_controller] ?? session.torque_controller}</span>
        </h1>
        <div className="actions">
          <span className={`state-pill state-${stopped && running ? "aborted" : session.state}`} data-testid="session-state" data-state={session.state}>
            {stateWords(session, stopped)}
          </span>
          {comingToRest ? (
            <span className="muted small" role="status" id="coming-to-rest" data-testid="coming-to-rest">
              Coming to rest…
            </span>
          ) : null}
          <button type="button" className="btn btn-primary" disabled={running || ended || comingToRest} aria-describedby={comingToRest ? "coming-to-rest" : undefined} onClick={() => void control("start")}>
            {session.state === "paused" ? "Resume" : "Start"}
          </button>
          <button type="button" className="btn" disabled={!running || stopped} onClick={() => void control("pause")}>
            Pause
          </button>
          <FinishButton disabled={ended} onFinish={() => void control("stop")} />
          <a className="btn" href={`#/sessions/${session.id}`}>
            Review
          </a>
        </div>
      </div>
      {banner}
      <LiveReadouts conn={conn} />
      <div className="live-grid">
        <div className="live-charts">{charts}</div>
        <aside className="live-side">
          <div className="card">
            <h2>3D view</h2>
            <LiveKneeView />
          </div>
          {session.state !== "stopped" && session.state !== "aborted" ? <LiveControls session={session} onError={setError} /> : null}
          {session.state !== "stopped" && session.state !== "aborted" ? <AssistPanel session={session} /> : null}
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

/** Finish asks first: it ends the session for good. */
function FinishButton(props: { disabled: boolean; onFinish: () => void }) {
  const [open, setOpen] = useState(false);
  return (
    <>
      <button type="button" className="btn" disabled={props.disabled} onClick={() => setOpen(true)}>
        Finish
      </button>
      <ConfirmDialog open={open} title="Finish the session?" confirmLabel="Finish session" onCancel={() => setOpen(false)} onConfirm={() => { setOpen(false); props.onFinish(); }}>
        <p>The orthosis is switched off and the recording closed; the session can then only be reviewed.</p>
      </ConfirmDialog>
    </>
  );
}
