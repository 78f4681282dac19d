import { useEffect, useState } from "react";
import { api, call, callAs } from "../api/client";
import { messageOf } from "../api/errors";
import type { PatientBehaviour, SimFault } from "../api/types";
import { Notice } from "../components/ui";
import { useLive } from "../live/LiveContext";
import { useAsync } from "../util/useAsync";

/** What each simulated patient does (controller/modes.py PatientBehaviour). */
const BEHAVIOURS: Record<PatientBehaviour, string> = {
  held: "The leg is held still: torque tests with a fixed load.",
  compliant: "A relaxed leg that follows the orthosis.",
  resisting: "The patient pushes against the orthosis.",
  walker: "Walking on a treadmill with a normal gait cycle.",
  spastic: "Velocity-dependent spastic resistance (catch) in flexion.",
  fatiguing: "Walking that weakens over the session.",
};

/** Faults a trainee can inject into the simulated drive, with what to expect (SimFault in the schema). */
const FAULTS: Record<SimFault, { label: string; hint: string }> = {
  drop_frames: { label: "Lost CAN frames", hint: "Some PDOs go missing: stale-feedback watchdog." },
  delay_frames: { label: "Delayed CAN frames", hint: "Feedback arrives late: the loop sees old data." },
  bus_silence: { label: "CAN bus silent", hint: "Nothing arrives: the controller must quick-stop." },
  motor_encoder_frozen: { label: "Motor encoder frozen", hint: "Motor position stops changing." },
  motor_encoder_jumping: { label: "Motor encoder jumping", hint: "Implausible jumps in motor position." },
  output_encoder_frozen: { label: "Output encoder frozen", hint: "Knee angle stops changing: torque estimate wrong." },
  output_encoder_jumping: { label: "Output encoder jumping", hint: "Implausible jumps in the knee angle." },
  over_current: { label: "Motor over-current", hint: "The drive reports an EMCY error and faults." },
  following_error: { label: "Following error", hint: "The drive cannot follow its velocity set-point." },
  spring_break: { label: "Spring broken", hint: "Deflection beyond the spring's range." },
  can_overrun: { label: "CAN controller overrun", hint: "The drive reports a CAN overrun EMCY." },
};

export function TraineeScreen() {
  const { status, simPatient, setSimPatient } = useLive();
  const behaviours = useAsync(() => call(api.GET("/api/sim/behaviours")), []);
  const [behaviour, setBehaviour] = useState<PatientBehaviour>(simPatient ?? "walker");
  // The active simulated patient is the one selected, once the simulator has said which it is.
  const [synced, setSynced] = useState(simPatient !== null);
  useEffect(() => {
    if (!synced && simPatient !== null) {
      setBehaviour(simPatient);
      setSynced(true);
    }
  }, [simPatient, synced]);
  const [active, setActive] = useState<Set<string>>(new Set());

  // What the simulator has injected already (another console may have done it).
  useEffect(() => {
    callAs<{ faults_injected?: string[] }>(api.GET("/api/sim/status"))
      .then((st) => setActive(new Set(st.faults_injected ?? [])))
      .catch(() => {});
  }, []);
  const [msg, setMsg] = useState("");
  const [error, setError] = useState("");
  const real = status.connected === true && status.device_kind === "real";

  async function applyBehaviour() {
    setError("");
    setMsg("");
    try {
      await call(api.POST("/api/sim/behaviour", { body: { behaviour, params: {} } }));
      setSimPatient(behaviour);
      setMsg(`The simulated patient is now “${behaviour}”.`);
    } catch (e) {
      setError(messageOf(e));
    }
  }

  async function toggleFault(fault: SimFault) {
    const on = !active.has(fault);
    setError("");
    setMsg("");
    try {
      const r = await callAs<{ faults_injected?: string[] }>(api.POST("/api/sim/faults", { body: { fault, active: on } }));
      setActive(new Set(r.faults_injected ?? []));
      setMsg(on ? "Fault injected. React as you would with a patient: stop, check, reset." : "Fault cleared in the simulator; the drive still needs a reset.");
    } catch (e) {
      setError(messageOf(e));
    }
  }

  const names = (behaviours.data ?? []).filter((b): b is PatientBehaviour => b in BEHAVIOURS);
  return (
    <section aria-labelledby="tr-title">
      <div className="page-head">
        <h1 id="tr-title">Trainee practice</h1>
      </div>
      <Notice kind="info">Practice runs against the simulated orthosis only; it is ready without connecting. Choose a simulated patient here, then start a session with a demonstration patient.</Notice>
      {!status.connected ? (
        <Notice kind="warn">
          <span data-testid="trainee-waiting">The simulated orthosis is not connected yet: the header shows “Simulated” once it is. </span>
          <a className="btn btn-small" href="#/device">
            Open the Device screen
          </a>
        </Notice>
      ) : null}
      {real ? <Notice kind="warn">The console is connected to a real orthosis: practice controls are disabled.</Notice> : null}
      {error ? <Notice>{error}</Notice> : null}
      {msg ? <Notice kind="ok">{msg}</Notice> : null}
      {behaviours.error ? <Notice>{behaviours.error}</Notice> : null}
      <div className="grid-2">
        <div className="card">
          <h2>Simulated patient</h2>
          <div className="choice-list" role="radiogroup" aria-label="Patient behaviour">
            {names.map((b) => (
              <label key={b} className={`choice${b === behaviour ? " selected" : ""}`}>
                <input type="radio" name="behaviour" value={b} checked={b === behaviour} onChange={() => setBehaviour(b)} />
                <span>
                  <strong>{b}</strong>
                  <span className="muted small"> — {BEHAVIOURS[b]}</span>
                </span>
              </label>
            ))}
          </div>
          <button type="button" className="btn btn-primary" disabled={real} onClick={() => void applyBehaviour()}>
            Apply behaviour
          </button>
        </div>
        <div className="card">
          <h2>Inject a fault</h2>
          <ul className="fault-list">
            {(Object.entries(FAULTS) as [SimFault, { label: string; hint: string }][]).map(([fault, f]) => (
              <li key={fault}>
                <button type="button" className={`btn ${active.has(fault) ? "btn-danger" : ""}`} aria-pressed={active.has(fault)} disabled={real} onClick={() => void toggleFault(fault)}>
                  {active.has(fault) ? "Clear: " : ""}
                  {f.label}
                </button>
                <span className="muted small">{f.hint}</span>
              </li>
            ))}
          </ul>
        </div>
      </div>
    </section>
  );
}
