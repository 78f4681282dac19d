import { useEffect, useState } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf } from "../api/errors";
import type { Phase, Schedule, ScheduleTemplate } from "../api/types";
import { ConfirmDialog, Field, Loading, Notice } from "../components/ui";
import { LIMITS, newPhase, paperVariableImpedance, removePhase, samePhases, setEnd, setStart, splitPhase, validatePhases } from "../schedule/model";
import { ScheduleChart } from "../schedule/ScheduleChart";
import { fmtDate } from "../util/format";
import { navigate } from "../util/router";

const NEW_SCHEDULE_NAME = "Variable impedance";

export function ScheduleScreen(props: { patientId?: number; scheduleId?: number }) {
  const [schedule, setSchedule] = useState<Schedule | null>(null);
  const [templates, setTemplates] = useState<ScheduleTemplate[]>([]);
  const [name, setName] = useState(NEW_SCHEDULE_NAME);
  const [phases, setPhases] = useState<Phase[]>(paperVariableImpedance());
  const [viewVersion, setViewVersion] = useState<number | null>(null);
  const [serverErrors, setServerErrors] = useState<Record<string, string>>({});
  const [error, setError] = useState("");
  const [saved, setSaved] = useState("");
  const [busy, setBusy] = useState(false);
  const [loading, setLoading] = useState(props.scheduleId !== undefined);
  // The phases as last loaded or saved: edits beyond them are never dropped without asking.
  const [baseline, setBaseline] = useState<Phase[]>(paperVariableImpedance());
  const [pending, setPending] = useState<(() => void) | null>(null);
  // A new schedule's name is an edit too (a saved one's name is not edited here).
  const dirty = !samePhases(phases, baseline) || (!schedule && name !== NEW_SCHEDULE_NAME && name.trim() !== "");
  /** Runs `action` at once, or after the therapist agrees to discard the unsaved edits. */
  const unlessDirty = (action: () => void) => (dirty ? setPending(() => action) : action());

  // Leaving the screen by a link or closing the tab asks first while edits are unsaved.
  useEffect(() => {
    if (!dirty) return;
    const onClick = (e: MouseEvent) => {
      const link = (e.target as Element | null)?.closest?.("a[href^='#/']");
      if (!link || e.defaultPrevented) return;
      e.preventDefault();
      const to = link.getAttribute("href")!.slice(1);
      setPending(() => () => navigate(to));
    };
    const onUnload = (e: BeforeUnloadEvent) => e.preventDefault();
    document.addEventListener("click", onClick, { capture: true });
    window.addEventListener("beforeunload", onUnload);
    return () => {
      document.removeEventListener("click", onClick, { capture: true });
      window.removeEventListener("beforeunload", onUnload);
    };
  }, [dirty]);

  useEffect(() => {
    call(api.GET("/api/schedule-templates"))
      .then(setTemplates)
      .catch(() => setTemplates([]));
  }, []);

  useEffect(() => {
    if (props.scheduleId === undefined) return;
    call(api.GET("/api/schedules/{schedule_id}", { params: { path: { schedule_id: props.scheduleId } } }))
      .then((s) => {
        setSchedule(s);
        setName(s.name);
        setPhases(s.latest.phases);
        setBaseline(s.latest.phases);
        setViewVersion(s.latest.id);
      })
      .catch((e: unknown) => setError(messageOf(e)))
      .finally(() => setLoading(false));
  }, [props.scheduleId]);

  async function showVersion(versionId: number) {
    setViewVersion(versionId);
    try {
      const v = await call(api.GET("/api/schedule-versions/{version_id}", { params: { path: { version_id: versionId } } }));
      setPhases(v.phases);
      setBaseline(v.phases);
    } catch (e) {
      setError(messageOf(e));
    }
  }

  const local = validatePhases(phases);
  const errors = { ...local, ...serverErrors };
  const edit = (p: Phase[]) => {
    setPhases(p);
    setServerErrors({});
    setSaved("");
  };
  const setField = <K extends keyof Phase>(i: number, k: K, v: Phase[K]) => edit(phases.map((p, j) => (j === i ? { ...p, [k]: v } : p)));

  async function save() {
    setBusy(true);
    setError("");
    setServerErrors({});
    try {
      if (schedule) {
        const v = await call(api.POST("/api/schedules/{schedule_id}/versions", { params: { path: { schedule_id: schedule.id } }, body: { phases } }));
        const s = await call(api.GET("/api/schedules/{schedule_id}", { params: { path: { schedule_id: schedule.id } } }));
        setSchedule(s);
        setViewVersion(v.id);
        setBaseline(phases);
        setSaved(`Saved as version ${v.version}.`);
      } else if (props.patientId !== undefined) {
        const s = await call(api.POST("/api/patients/{patient_id}/schedules", { params: { path: { patient_id: props.patientId } }, body: { name, phases } }));
        setBaseline(phases);
        navigate(`/schedules/${s.id}`);
      }
    } catch (e) {
      if (e instanceof ApiError) setServerErrors(e.fieldErrors);
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  }

  if (loading) return <Loading />;
  const num = (i: number, k: "start_percent" | "end_percent" | "stiffness_nm_per_rad" | "damping_nm_s_per_rad" | "transition_s", label: string, step: string) => {
    const key = `phases.${i}.${k}`;
    const err = errors[key];
    return (
      <td className={err ? "has-error" : ""}>
        <input
          type="number"
          step={step}
          aria-label={`${label}, phase ${i + 1}`}
          aria-invalid={err ? true : undefined}
          value={Number.isFinite(phases[i]![k] ?? Number.NaN) ? String(phases[i]![k]) : ""}
          onChange={(e) => {
            const v = e.target.value === "" ? Number.NaN : Number(e.target.value);
            // A phase's end is the next one's start: both move together.
            if (k === "end_percent") edit(setEnd(phases, i, v));
            else if (k === "start_percent") edit(setStart(phases, i, v));
            else setField(i, k, v);
          }}
        />
        {err ? (
          <div className="field-error" role="alert">
            {err}
          </div>
        ) : null}
      </td>
    );
  };
  const backTo = schedule ? `#/patients/${schedule.patient_id}` : `#/patients/${props.patientId ?? ""}`;
  return (
    <section aria-labelledby="sch-title">
      <div className="page-head">
        <h1 id="sch-title">{schedule ? `Schedule: ${schedule.name}` : "New stiffness schedule"}</h1>
        <a className="btn" href={backTo}>
          Back to patient
        </a>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {saved ? <Notice kind="ok">{saved}</Notice> : null}
      {dirty ? (
        <p className="muted small" data-testid="schedule-unsaved">
          Unsaved changes: {schedule ? "save them as a new version" : "create the schedule"} to keep them.
        </p>
      ) : null}
      <ConfirmDialog
        open={pending !== null}
        title="Discard the unsaved changes?"
        confirmLabel="Discard changes"
        onCancel={() => setPending(null)}
        onConfirm={() => {
          const action = pending;
          setPending(null);
          setBaseline(phases); // agreed: nothing left to protect while the action runs
          action?.();
        }}
      >
        <p>The phases you changed have not been saved. Cancel to keep editing and save them.</p>
      </ConfirmDialog>
      <div className="card">
        <div className="toolbar">
          {!schedule ? (
            <Field label="Name" error={errors.name}>
              {(id) => <input id={id} value={name} onChange={(e) => setName(e.target.value)} />}
            </Field>
          ) : (
            <Field label="Version">
              {(id) => (
                <select id={id} value={viewVersion ?? ""} onChange={(e) => {
                    const to = Number(e.target.value);
                    unlessDirty(() => void showVersion(to));
                  }}>
                  {schedule.versions.map((v) => (
                    <option key={v.id} value={v.id}>
                      Version {v.version} · {fmtDate(v.created_at_unix_s)}
                    </option>
                  ))}
                </select>
              )}
            </Field>
          )}
          <Field label="Start from a template">
            {(id) => (
              <select
                id={id}
                value=""
                onChange={(e) => {
                  const t = templates.find((t) => t.key === e.target.value);
                  if (t) unlessDirty(() => edit(t.phases));
                  else if (e.target.value === "__paper") unlessDirty(() => edit(paperVariableImpedance()));
                }}
              >
                <option value="">Choose…</option>
                {templates.length === 0 ? <option value="__paper">Stance 100 / swing 25 N·m/rad (CEP 2015)</option> : null}
                {templates.map((t) => (
                  <option key={t.key} value={t.key} title={t.description}>
                    {t.name}
                  </option>
                ))}
              </select>
            )}
          </Field>
        </div>
        <p className="muted small">
          Drag the round handles for stiffness, the square ones for damping, the bars between phases to move a phase change. Arrow keys move a focused handle (Shift for
          steps of 10).
        </p>
        <ScheduleChart phases={phases} onChange={edit} />
        {errors.phases ? <Notice>{errors.phases}</Notice> : null}
        <div className="table-wrap">
          <table className="table table-edit" data-testid="phase-table">
            <thead>
              <tr>
                <th scope="col">#</th>
                <th scope="col">Start (%)</th>
                <th scope="col">End (%)</th>
                <th scope="col">Stiffness (N·m/rad)</th>
                <th scope="col">Damping (N·m·s/rad)</th>
                <th scope="col">Reference</th>
                <th scope="col">Equilibrium (°)</th>
                <th scope="col">Transition (s)</th>
                <th scope="col">
                  <span className="sr-only">Actions</span>
                </th>
              </tr>
            </thead>
            <tbody>
              {phases.map((p, i) => {
                const eqKey = `phases.${i}.equilibrium_angle_deg`;
                return (
                  <tr key={i}>
                    <th scope="row">{i + 1}</th>
                    {num(i, "start_percent", "Start", "1")}
                    {num(i, "end_percent", "End", "1")}
                    {num(i, "stiffness_nm_per_rad", "Stiffness", "0.5")}
                    {num(i, "damping_nm_s_per_rad", "Damping", "0.5")}
                    <td>
                      <select aria-label={`Reference, phase ${i + 1}`} value={p.reference ?? "trajectory"} onChange={(e) => setField(i, "reference", e.target.value as Phase["reference"])}>
                        <option value="trajectory">Trajectory</option>
                        <option value="equilibrium">Fixed angle</option>
                      </select>
                    </td>
                    <td className={errors[eqKey] ? "has-error" : ""}>
                      <input
                        type="number"
                        step="1"
                        aria-label={`Equilibrium angle, phase ${i + 1}`}
                        disabled={p.reference !== "equilibrium"}
                        value={p.equilibrium_angle_deg ?? ""}
                        onChange={(e) => setField(i, "equilibrium_angle_deg", e.target.value === "" ? null : Number(e.target.value))}
                      />
                      {errors[eqKey] ? (
                        <div className="field-error" role="alert">
                          {errors[eqKey]}
                        </div>
                      ) : null}
                    </td>
                    {num(i, "transition_s", "Transition", "0.01")}
                    <td className="row-actions">
                      <button type="button" className="btn btn-small" onClick={() => edit(splitPhase(phases, i))} aria-label={`Split phase ${i + 1}`}>
                        Split
                      </button>
                      <button type="button" className="btn btn-small" disabled={phases.length <= 1} onClick={() => edit(removePhase(phases, i))} aria-label={`Remove phase ${i + 1}`}>
                        Remove
                      </button>
                    </td>
                  </tr>
                );
              })}
            </tbody>
          </table>
        </div>
        <p className="muted small">
          Limits: stiffness {LIMITS.stiffness_nm_per_rad.min}–{LIMITS.stiffness_nm_per_rad.max} N·m/rad, damping {LIMITS.damping_nm_s_per_rad.min}–{LIMITS.damping_nm_s_per_rad.max}{" "}
          N·m·s/rad, transition up to {LIMITS.transition_s.max} s. The patient's torque limit still applies.
        </p>
        <div className="actions">
          <button type="button" className="btn" onClick={() => unlessDirty(() => edit([newPhase(0, 100)]))}>
            Reset to one phase
          </button>
          <button type="button" className="btn btn-primary" disabled={busy || Object.keys(local).length > 0} onClick={() => void save()}>
            {busy ? "Saving…" : schedule ? "Save as new version" : "Create schedule"}
          </button>
        </div>
      </div>
    </section>
  );
}
