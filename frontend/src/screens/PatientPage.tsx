import { useState } from "react";
import { api, call } from "../api/client";
import { messageOf } from "../api/errors";
import { useAuth } from "../auth";
import { ConfirmDialog, Loading, Notice } from "../components/ui";
import { fmt, fmtDate, fmtDuration, MODE_LABELS, sessionStateWords } from "../util/format";
import { navigate } from "../util/router";
import { useAsync } from "../util/useAsync";
import { Assessments } from "./Assessments";
import { ProgressCard } from "./ProgressCard";

export function PatientPage(props: { patientId: number }) {
  const id = props.patientId;
  const { user } = useAuth();
  const path = { params: { path: { patient_id: id } } };
  const patient = useAsync(() => call(api.GET("/api/patients/{patient_id}", path)), [id]);
  const schedules = useAsync(() => call(api.GET("/api/patients/{patient_id}/schedules", path)), [id]);
  const sessions = useAsync(() => call(api.GET("/api/patients/{patient_id}/sessions", path)), [id]);
  const progress = useAsync(() => call(api.GET("/api/patients/{patient_id}/progress", path)), [id]);
  const [confirmDelete, setConfirmDelete] = useState(false);
  const [error, setError] = useState("");

  async function remove() {
    setConfirmDelete(false);
    try {
      await call(api.DELETE("/api/patients/{patient_id}", path));
      navigate("/patients");
    } catch (e) {
      setError(messageOf(e));
    }
  }

  if (patient.error) return <Notice>{patient.error}</Notice>;
  const p = patient.data;
  if (!p) return <Loading />;
  const canEdit = user?.role !== "trainee";
  return (
    <section aria-labelledby="pp-title">
      <div className="page-head">
        <h1 id="pp-title">
          {p.last_name}, {p.first_name} <span className="muted">#{p.record_number}</span>
        </h1>
        <div className="actions">
          <a className="btn btn-primary" href={`#/live?patient=${p.id}`}>
            Start a session
          </a>
          {canEdit ? (
            <>
              <a className="btn" href={`#/patients/${p.id}/edit`}>
                Edit
              </a>
              <button className="btn btn-danger-outline" type="button" onClick={() => setConfirmDelete(true)}>
                Remove
              </button>
            </>
          ) : null}
        </div>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      <div className="grid-2">
        <div className="card">
          <h2>Details</h2>
          <dl className="facts">
            <dt>Birth date</dt>
            <dd>{p.birth_date}</dd>
            <dt>Sex</dt>
            <dd>{p.sex}</dd>
            <dt>Body mass</dt>
            <dd>{fmt(p.body_mass_kg, "kg")}</dd>
            <dt>Height</dt>
            <dd>{fmt(p.height_m, "m", 2)}</dd>
            <dt>Treated side</dt>
            <dd>{p.treated_side}</dd>
            <dt>Diagnosis</dt>
            <dd>{p.diagnosis || "—"}</dd>
            <dt>Notes</dt>
            <dd className="pre">{p.notes || "—"}</dd>
          </dl>
        </div>
        <div className="card">
          <h2>Limits</h2>
          <dl className="facts">
            <dt>Knee angle</dt>
            <dd>
              {fmt(p.knee_min_deg, "°", 0)} to {fmt(p.knee_max_deg, "°", 0)}
            </dd>
            <dt>Torque</dt>
            <dd>± {fmt(p.torque_limit_nm, "N·m")}</dd>
          </dl>
          <p className="muted small">The controller enforces these limits on every tick, whatever the console asks.</p>
        </div>
      </div>
      <div className="card">
        <div className="card-head">
          <h2>Stiffness schedules</h2>
          {canEdit ? (
            <a className="btn btn-small" href={`#/patients/${p.id}/schedules/new`}>
              New schedule
            </a>
          ) : null}
        </div>
        {schedules.error ? <Notice>{schedules.error}</Notice> : null}
        {schedules.data?.length === 0 ? <p className="muted">No schedule yet.</p> : null}
        <ul className="list">
          {schedules.data?.map((s) => (
            <li key={s.id}>
              <a href={`#/schedules/${s.id}`}>{s.name}</a> <span className="muted">version {s.latest.version} · {s.latest.phases.length} phases</span>
            </li>
          ))}
        </ul>
      </div>
      <Assessments patientId={p.id} canRun={canEdit} onScheduleSaved={schedules.reload} onAssessed={progress.reload} />
      <div className="card">
        <h2>Session history</h2>
        {sessions.error ? <Notice>{sessions.error}</Notice> : null}
        {sessions.data?.length === 0 ? <p className="muted">No session yet.</p> : null}
        {sessions.data && sessions.data.length > 0 ? (
          <table className="table">
            <thead>
              <tr>
                <th scope="col">Date</th>
                <th scope="col">Mode</th>
                <th scope="col">Device</th>
                <th scope="col">State</th>
                <th scope="col" className="num">Duration</th>
              </tr>
            </thead>
            <tbody>
              {sessions.data.map((s) => (
                <tr key={s.id}>
                  <td>
                    <a href={`#/sessions/${s.id}`}>{fmtDate(s.started_at_unix_s ?? s.created_at_unix_s)}</a>
                  </td>
                  <td>{MODE_LABELS[s.mode] ?? s.mode}</td>
                  <td>{s.device}</td>
                  <td>{sessionStateWords(s)}</td>
                  <td className="num">
                    {fmtDuration(s.started_at_unix_s && s.stopped_at_unix_s ? s.stopped_at_unix_s - s.started_at_unix_s : null)}
                  </td>
                </tr>
              ))}
            </tbody>
          </table>
        ) : null}
      </div>
      <ProgressCard progress={progress.data} error={progress.error} />
      <ConfirmDialog open={confirmDelete} title="Remove this patient?" confirmLabel="Remove" onConfirm={() => void remove()} onCancel={() => setConfirmDelete(false)}>
        <p>The record is hidden from the list; sessions and exports stay available to administrators.</p>
      </ConfirmDialog>
    </section>
  );
}
