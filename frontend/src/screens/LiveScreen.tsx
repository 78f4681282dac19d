import { useEffect, useState } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf } from "../api/errors";
import type { ControlMode, DeviceKind, GaitTiming, TorqueController } from "../api/types";
import { useAuth } from "../auth";
import { Field, FormErrors, Notice } from "../components/ui";
import { CONTROLLER_LABELS, fmt, GAIT_TIMING_LABELS, MODE_LABELS } from "../util/format";
import { navigate } from "../util/router";
import { useAsync } from "../util/useAsync";
import { LiveSession } from "./LiveSession";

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
  const openSessions = useAsync(() => call(api.GET("/api/sessions-open")), []);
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

  // Whether the patient's torque limit can hold the chosen schedule (backend/schedule_torque.py).
  const torqueCheck = useAsync(
    () => (versionId === null ? Promise.resolve(null) : call(api.GET("/api/schedule-versions/{version_id}/torque-check", { params: { path: { version_id: versionId } } }))),
    [versionId],
  );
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
      {openSessions.data?.map((o) => (
        <Notice kind="info" key={o.id}>
          Session #{o.id} is {o.state === "paused" ? "paused" : "running"}.{" "}
          <a className="btn btn-primary btn-small" href={`#/sessions/${o.id}/live`}>
            Back to the live session
          </a>
        </Notice>
      ))}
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
          {usesSchedule && torqueCheck.data && !torqueCheck.data.holds ? (
            <Notice kind="warn">
              <span data-testid="schedule-torque-warning">
                This schedule can ask for up to {fmt(torqueCheck.data.expected_peak_nm, "N·m", 0)} (phase {torqueCheck.data.phase_number}: {fmt(torqueCheck.data.stiffness_nm_per_rad, "N·m/rad", 0)} over {fmt(torqueCheck.data.deviation_deg, "°", 0)} of walking), more than this patient&apos;s {fmt(torqueCheck.data.torque_limit_nm, "N·m", 0)} limit: the orthosis would stop during walking. Lower the stiffness or choose another schedule.
              </span>
            </Notice>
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

