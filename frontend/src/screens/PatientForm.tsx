import { useEffect, useState, type FormEvent } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf } from "../api/errors";
import type { PatientIn } from "../api/types";
import { useAuth } from "../auth";
import { Field, FormErrors, Loading, Notice } from "../components/ui";
import { navigate } from "../util/router";

const EMPTY: PatientIn = {
  record_number: "",
  first_name: "",
  last_name: "",
  birth_date: "",
  sex: "female",
  body_mass_kg: 70,
  height_m: 1.7,
  treated_side: "right",
  diagnosis: "",
  notes: "",
  knee_min_deg: 0,
  knee_max_deg: 70,
  torque_limit_nm: 10,
  is_demo: false,
};

type NumKey = "body_mass_kg" | "height_m" | "knee_min_deg" | "knee_max_deg" | "torque_limit_nm";
type Limits = { torque_limit_max_nm: number; knee_min_deg: number; knee_max_deg: number };

export function PatientForm(props: { patientId?: number }) {
  const { user } = useAuth();
  const [form, setForm] = useState<PatientIn>(EMPTY);
  const [loaded, setLoaded] = useState(props.patientId === undefined);
  const [errors, setErrors] = useState<Record<string, string>>({});
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);
  // The orthosis's configured limits (GET /api/limits): the form's maxima, and a new patient's
  // defaults, so that a patient saved with the defaults can start a session.
  const [limits, setLimits] = useState<Limits | null>(null);
  useEffect(() => {
    call(api.GET("/api/limits"))
      .then((l) => {
        setLimits(l);
        if (props.patientId === undefined)
          setForm((f) => ({ ...f, torque_limit_nm: l.torque_limit_max_nm, knee_min_deg: Math.max(f.knee_min_deg ?? 0, l.knee_min_deg), knee_max_deg: Math.min(f.knee_max_deg ?? 70, l.knee_max_deg) }));
      })
      .catch(() => setLimits(null));
  }, [props.patientId]);

  useEffect(() => {
    if (props.patientId === undefined) return;
    call(api.GET("/api/patients/{patient_id}", { params: { path: { patient_id: props.patientId } } }))
      .then((p) => {
        const { id: _id, deleted: _d, created_at_unix_s: _c, updated_at_unix_s: _u, ...rest } = p;
        setForm({ ...EMPTY, ...rest });
        setLoaded(true);
      })
      .catch((e: unknown) => setError(messageOf(e)));
  }, [props.patientId]);

  const set = <K extends keyof PatientIn>(k: K, v: PatientIn[K]) => setForm((f) => ({ ...f, [k]: v }));
  const num = (k: NumKey, label: string, unit: string, step: string, range?: { min?: number; max?: number; hint?: string }) => (
    <Field label={label} unit={unit} error={errors[k]} {...(range?.hint ? { hint: range.hint } : {})}>
      {(id, d) => (
        <input
          id={id}
          name={k}
          type="number"
          inputMode="decimal"
          step={step}
          min={range?.min}
          max={range?.max}
          aria-describedby={d}
          aria-invalid={errors[k] ? true : undefined}
          value={Number.isFinite(form[k]) ? String(form[k]) : ""}
          onChange={(e) => set(k, e.target.value === "" ? Number.NaN : Number(e.target.value))}
          required
        />
      )}
    </Field>
  );
  const text = (k: "record_number" | "first_name" | "last_name" | "diagnosis", label: string, required = true) => (
    <Field label={label} error={errors[k]}>
      {(id, d) => (
        <input id={id} name={k} aria-describedby={d} aria-invalid={errors[k] ? true : undefined} value={form[k] ?? ""} onChange={(e) => set(k, e.target.value)} required={required} />
      )}
    </Field>
  );

  async function submit(e: FormEvent) {
    e.preventDefault();
    setBusy(true);
    setErrors({});
    setError("");
    try {
      const saved =
        props.patientId === undefined
          ? await call(api.POST("/api/patients", { body: form }))
          : await call(api.PATCH("/api/patients/{patient_id}", { params: { path: { patient_id: props.patientId } }, body: form }));
      navigate(`/patients/${saved.id}`);
    } catch (err) {
      if (err instanceof ApiError) setErrors(err.fieldErrors);
      setError(messageOf(err));
    } finally {
      setBusy(false);
    }
  }

  if (!loaded) return error ? <Notice>{error}</Notice> : <Loading />;
  return (
    <section aria-labelledby="pf-title">
      <div className="page-head">
        <h1 id="pf-title">{props.patientId === undefined ? "New patient" : "Edit patient"}</h1>
      </div>
      <form className="card form-grid" onSubmit={(e) => void submit(e)} noValidate>
        <FormErrors message={error} errors={errors} shown={Object.keys(EMPTY)} />
        <fieldset>
          <legend>Identity</legend>
          {text("record_number", "Record number")}
          {text("first_name", "First name")}
          {text("last_name", "Last name")}
          <Field label="Birth date" error={errors.birth_date}>
            {(id, d) => <input id={id} name="birth_date" type="date" aria-describedby={d} value={form.birth_date} onChange={(e) => set("birth_date", e.target.value)} required />}
          </Field>
          <Field label="Sex" error={errors.sex}>
            {(id) => (
              <select id={id} name="sex" value={form.sex} onChange={(e) => set("sex", e.target.value as PatientIn["sex"])}>
                <option value="female">Female</option>
                <option value="male">Male</option>
                <option value="other">Other</option>
              </select>
            )}
          </Field>
        </fieldset>
        <fieldset>
          <legend>Body and diagnosis</legend>
          {num("body_mass_kg", "Body mass", "kg", "0.1")}
          {num("height_m", "Height", "m", "0.01")}
          <Field label="Treated side" error={errors.treated_side}>
            {(id) => (
              <select id={id} name="treated_side" value={form.treated_side} onChange={(e) => set("treated_side", e.target.value as PatientIn["treated_side"])}>
                <option value="right">Right</option>
                <option value="left">Left</option>
              </select>
            )}
          </Field>
          {text("diagnosis", "Diagnosis", false)}
          <Field label="Notes" error={errors.notes}>
            {(id) => <textarea id={id} name="notes" rows={3} value={form.notes ?? ""} onChange={(e) => set("notes", e.target.value)} />}
          </Field>
        </fieldset>
        <fieldset>
          <legend>Safety limits</legend>
          {num("knee_min_deg", "Knee angle minimum", "°", "1", limits ? { min: limits.knee_min_deg, hint: `At least ${limits.knee_min_deg}°.` } : undefined)}
          {num("knee_max_deg", "Knee angle maximum", "°", "1", limits ? { max: limits.knee_max_deg, hint: `At most ${limits.knee_max_deg}°.` } : undefined)}
          {num("torque_limit_nm", "Torque limit", "N·m", "0.5", limits ? { min: 0.5, max: limits.torque_limit_max_nm, hint: `At most ${limits.torque_limit_max_nm} N·m, the orthosis's configured limit.` } : undefined)}
          {user?.role === "admin" ? (
            <label className="check">
              <input type="checkbox" checked={form.is_demo ?? false} onChange={(e) => set("is_demo", e.target.checked)} /> Demonstration patient (visible to trainees)
            </label>
          ) : null}
        </fieldset>
        <div className="actions">
          <a className="btn" href={props.patientId === undefined ? "#/patients" : `#/patients/${props.patientId}`}>
            Cancel
          </a>
          <button className="btn btn-primary" type="submit" disabled={busy}>
            {busy ? "Saving…" : "Save patient"}
          </button>
        </div>
      </form>
    </section>
  );
}
