// Knee assessments on the patient page: run one with the patient seated in the orthosis, follow it,
// read its figures and accept (after review) the schedule proposed from it. The figures across
// assessments are on the page's progress card (ProgressCard.tsx).
import { useEffect, useMemo, useState } from "react";
import { api, call } from "../api/client";
import { messageOf } from "../api/errors";
import type { components } from "../api/schema";
import { Notice } from "../components/ui";
import { fmt, fmtDate } from "../util/format";
import { useAsync } from "../util/useAsync";

type Assessment = components["schemas"]["AssessmentOut"];
type Proposal = components["schemas"]["ProposedSchedule"];
type Kind = Assessment["kind"];

const KINDS: { kind: Kind; label: string }[] = [
  { kind: "range_of_motion", label: "Range of motion" },
  { kind: "passive_stiffness", label: "Range of motion and passive stiffness" },
  { kind: "velocity_resistance", label: "All three, with resistance to fast stretch (Tardieu analogue)" },
];
const KIND_LABEL: Record<string, string> = Object.fromEntries(KINDS.map((k) => [k.kind, k.label]));
const DEG = 180 / Math.PI;

interface Figures {
  extensionDeg: number | null;
  flexionDeg: number | null;
  stiffness: number | null;
  catchDeg: number | null;
  tardieu: number | null;
  ashworth: string | null;
}

function figures(a: Assessment): Figures {
  const r = a.result as Record<string, Record<string, unknown>> | null;
  const rom = r?.range_of_motion as { extension_limit_rad: number; flexion_limit_rad: number } | undefined;
  const segments = (r?.passive_stiffness?.segments ?? []) as { stiffness_nm_per_rad: number }[];
  const vr = r?.velocity_resistance as
    | { catch_angle_rad: number | null; scale: { tardieu_x: number; modified_ashworth_analogue: string } }
    | undefined;
  return {
    extensionDeg: rom ? rom.extension_limit_rad * DEG : null,
    flexionDeg: rom ? rom.flexion_limit_rad * DEG : null,
    stiffness: segments.length ? segments.reduce((s, x) => s + x.stiffness_nm_per_rad, 0) / segments.length : null,
    catchDeg: vr?.catch_angle_rad != null ? vr.catch_angle_rad * DEG : null,
    tardieu: vr ? vr.scale.tardieu_x : null,
    ashworth: vr ? vr.scale.modified_ashworth_analogue : null,
  };
}

export function Assessments(props: { patientId: number; canRun: boolean; onScheduleSaved: () => void; onAssessed: () => void }) {
  const path = { params: { path: { patient_id: props.patientId } } };
  const list = useAsync(() => call(api.GET("/api/patients/{patient_id}/assessments", path)), [props.patientId]);
  const [kind, setKind] = useState<Kind>("passive_stiffness");
  const [running, setRunning] = useState<Assessment | null>(null);
  const [proposal, setProposal] = useState<Proposal | null>(null);
  const [edited, setEdited] = useState<{ stiffness: number; damping: number }[]>([]);
  const [name, setName] = useState("From assessment");
  const [error, setError] = useState("");
  const [saved, setSaved] = useState("");
  const onAssessed = props.onAssessed;

  // Follow the running assessment until it ends, then show it among the others.
  useEffect(() => {
    if (!running || running.state !== "running") return;
    const timer = window.setTimeout(async () => {
      try {
        const next = await call(api.GET("/api/assessments/{assessment_id}", { params: { path: { assessment_id: running.id } } }));
        setRunning(next);
        if (next.state !== "running") {
          list.reload();
          onAssessed();
        }
      } catch (e) {
        setError(messageOf(e));
      }
    }, 500);
    return () => window.clearTimeout(timer);
  }, [running, list, onAssessed]);

  async function start() {
    setError("");
    setSaved("");
    try {
      setRunning(await call(api.POST("/api/patients/{patient_id}/assessments", { ...path, body: { kind } })));
    } catch (e) {
      setError(messageOf(e));
    }
  }

  async function stop() {
    try {
      await call(api.POST("/api/device/disable"));
    } catch (e) {
      setError(messageOf(e));
    }
  }

  async function propose(id: number) {
    setError("");
    setSaved("");
    try {
      const p = await call(api.GET("/api/assessments/{assessment_id}/proposed-schedule", { params: { path: { assessment_id: id } } }));
      setProposal(p);
      setEdited(p.phases.map((ph) => ({ stiffness: ph.stiffness.value, damping: ph.damping.value })));
    } catch (e) {
      setError(messageOf(e));
    }
  }

  async function save() {
    if (!proposal) return;
    setError("");
    try {
      const phases = proposal.schedule.map((ph, i) => ({
        ...ph,
        stiffness_nm_per_rad: edited[i]?.stiffness ?? ph.stiffness_nm_per_rad,
        damping_nm_s_per_rad: edited[i]?.damping ?? ph.damping_nm_s_per_rad,
      }));
      const s = await call(api.POST("/api/patients/{patient_id}/schedules", { ...path, body: { name, phases } }));
      setSaved(`Saved as "${s.name}", version ${s.latest.version}.`);
      setProposal(null);
      props.onScheduleSaved();
    } catch (e) {
      setError(messageOf(e));
    }
  }

  const done = useMemo(() => (list.data ?? []).filter((a) => a.state === "succeeded"), [list.data]);
  const busy = running?.state === "running";
  return (
    <div className="card" aria-labelledby="assess-title">
      <h2 id="assess-title">Assessments</h2>
      <p className="muted small">
        With the patient seated and the orthosis fitted, the knee is moved slowly until it resists, then faster to feel for a catch. The
        controller keeps to the patient's limits; the stop button ends an assessment at once.
      </p>
      {props.canRun ? (
        <div className="actions">
          <label>
            Assessment{" "}
            <select aria-label="Assessment" value={kind} onChange={(e) => setKind(e.target.value as Kind)} disabled={busy}>
              {KINDS.map((k) => (
                <option key={k.kind} value={k.kind}>
                  {k.label}
                </option>
              ))}
            </select>
          </label>
          <button className="btn btn-primary" type="button" onClick={() => void start()} disabled={busy}>
            Run assessment
          </button>
          {busy ? (
            <button className="btn btn-danger-outline" type="button" onClick={() => void stop()}>
              Stop assessment
            </button>
          ) : null}
        </div>
      ) : null}
      {running ? (
        <div role="status" aria-live="polite" data-testid="assessment-progress">
          <progress max={1} value={running.progress} aria-label="Assessment progress" /> {running.state === "running" ? running.message : `${KIND_LABEL[running.kind]}: ${running.state}. ${running.state === "failed" ? running.message : ""}`}
        </div>
      ) : null}
      {error ? <Notice>{error}</Notice> : null}
      {saved ? <Notice kind="ok">{saved}</Notice> : null}
      {list.error ? <Notice>{list.error}</Notice> : null}
      {done.length === 0 ? <p className="muted">No assessment yet.</p> : null}
      {done.length > 0 ? (
        <table className="table" data-testid="assessment-table">
          <thead>
            <tr>
              <th scope="col">Date</th>
              <th scope="col">Assessment</th>
              <th scope="col" className="num">Range</th>
              <th scope="col" className="num">Passive stiffness</th>
              <th scope="col" className="num">Catch angle</th>
              <th scope="col">Tardieu X / Ashworth (analogue)</th>
              <th scope="col" />
            </tr>
          </thead>
          <tbody>
            {done.map((a) => {
              const f = figures(a);
              return (
                <tr key={a.id}>
                  <td>{fmtDate(a.finished_at_unix_s ?? a.started_at_unix_s)}</td>
                  <td>{KIND_LABEL[a.kind]}</td>
                  <td className="num">
                    {fmt(f.extensionDeg, "°", 0)} to {fmt(f.flexionDeg, "°", 0)}
                  </td>
                  <td className="num">{fmt(f.stiffness, "N·m/rad")}</td>
                  <td className="num">{fmt(f.catchDeg, "°", 0)}</td>
                  <td>{f.tardieu === null ? "—" : `${f.tardieu} / ${f.ashworth}`}</td>
                  <td>
                    {props.canRun && a.kind !== "range_of_motion" ? (
                      <button className="btn btn-small" type="button" onClick={() => void propose(a.id)}>
                        Propose a schedule
                      </button>
                    ) : null}
                  </td>
                </tr>
              );
            })}
          </tbody>
        </table>
      ) : null}
      {proposal ? (
        <section aria-labelledby="proposal-title" data-testid="proposal">
          <h3 id="proposal-title">Proposed schedule</h3>
          <p className="muted small">Each value comes with the rule that produced it. Review and change any of them before saving.</p>
          <table className="table">
            <thead>
              <tr>
                <th scope="col">Gait cycle</th>
                <th scope="col">Stiffness (N·m/rad)</th>
                <th scope="col">Damping (N·m·s/rad)</th>
              </tr>
            </thead>
            <tbody>
              {proposal.phases.map((ph, i) => (
                <tr key={ph.start_percent}>
                  <td>
                    {ph.start_percent}–{ph.end_percent} %
                  </td>
                  <td>
                    <input
                      type="number"
                      min={0}
                      max={150}
                      step={0.1}
                      aria-label={`Stiffness ${ph.start_percent}–${ph.end_percent} %`}
                      value={edited[i]?.stiffness ?? ph.stiffness.value}
                      onChange={(e) => setEdited(edited.map((x, j) => (j === i ? { ...x, stiffness: Number(e.target.value) } : x)))}
                    />
                    <div className="muted small">{ph.stiffness.rule}</div>
                  </td>
                  <td>
                    <input
                      type="number"
                      min={0}
                      max={15}
                      step={0.01}
                      aria-label={`Damping ${ph.start_percent}–${ph.end_percent} %`}
                      value={edited[i]?.damping ?? ph.damping.value}
                      onChange={(e) => setEdited(edited.map((x, j) => (j === i ? { ...x, damping: Number(e.target.value) } : x)))}
                    />
                    <div className="muted small">{ph.damping.rule}</div>
                  </td>
                </tr>
              ))}
            </tbody>
          </table>
          <div className="actions">
            <label>
              Name <input aria-label="Name" value={name} onChange={(e) => setName(e.target.value)} maxLength={80} />
            </label>
            <button className="btn btn-primary" type="button" onClick={() => void save()}>
              Save as a new schedule
            </button>
            <button className="btn" type="button" onClick={() => setProposal(null)}>
              Discard
            </button>
          </div>
        </section>
      ) : null}
      <p className="muted small">
        The Tardieu and Ashworth grades are robotic analogues: the orthosis imposes the speeds, clonus is not detected, and the measured figures are
        what to follow over time.
      </p>
    </div>
  );
}
