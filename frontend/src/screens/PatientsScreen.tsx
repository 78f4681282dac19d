import { useState } from "react";
import { api, call } from "../api/client";
import { useAuth } from "../auth";
import { Loading, Notice } from "../components/ui";
import { fmt } from "../util/format";
import { useAsync } from "../util/useAsync";

export function PatientsScreen() {
  const { user } = useAuth();
  const [q, setQ] = useState("");
  const [includeDeleted, setIncludeDeleted] = useState(false);
  const { data, error, loading } = useAsync(
    () => call(api.GET("/api/patients", { params: { query: { q: q || undefined, include_deleted: includeDeleted || undefined } } })),
    [q, includeDeleted],
  );
  const trainee = user?.role === "trainee";
  return (
    <section aria-labelledby="patients-title">
      <div className="page-head">
        <h1 id="patients-title">Patients</h1>
        {!trainee ? (
          <a className="btn btn-primary" href="#/patients/new">
            New patient
          </a>
        ) : null}
      </div>
      {trainee ? <Notice kind="info">Trainee accounts see demonstration patients only.</Notice> : null}
      <div className="toolbar">
        <label className="search">
          <span className="sr-only">Search patients</span>
          <input type="search" placeholder="Search by name, record number or diagnosis" value={q} onChange={(e) => setQ(e.target.value)} />
        </label>
        {user?.role === "clinician" ? (
          <label className="check">
            <input type="checkbox" checked={includeDeleted} onChange={(e) => setIncludeDeleted(e.target.checked)} /> Show removed
          </label>
        ) : null}
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {loading && !data ? <Loading /> : null}
      {data ? (
        data.length === 0 ? (
          <p className="muted">No patient matches.</p>
        ) : (
          <table className="table" data-testid="patients-table">
            <thead>
              <tr>
                <th scope="col">Record</th>
                <th scope="col">Name</th>
                <th scope="col">Side</th>
                <th scope="col">Diagnosis</th>
                <th scope="col" className="num">Knee range</th>
                <th scope="col" className="num">Torque limit</th>
              </tr>
            </thead>
            <tbody>
              {data.map((p) => (
                <tr key={p.id} className={p.deleted ? "deleted" : ""}>
                  <td>{p.record_number}</td>
                  <td>
                    <a href={`#/patients/${p.id}`}>
                      {p.last_name}, {p.first_name}
                    </a>
                    {p.is_demo ? <span className="tag">demo</span> : null}
                    {p.deleted ? <span className="tag">removed</span> : null}
                  </td>
                  <td>{p.treated_side}</td>
                  <td>{p.diagnosis}</td>
                  <td className="num">
                    {fmt(p.knee_min_deg, "°", 0)} – {fmt(p.knee_max_deg, "°", 0)}
                  </td>
                  <td className="num">{fmt(p.torque_limit_nm, "N·m")}</td>
                </tr>
              ))}
            </tbody>
          </table>
        )
      ) : null}
    </section>
  );
}
