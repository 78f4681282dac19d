// The rehabilitation engineer's screen: the torque loop's design check and the characterization
// tests of the papers run on the connected orthosis (START_TEST on the controller), with their
// progress, the knee fixture each asks for, and the result (frequency response or Kong's a1-a3).
import { useEffect, useState } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf, sentence } from "../api/errors";
import type { CharacterizationResult, CharacterizationStatus, CharacterizationTest, TestIn } from "../api/types";
import { Chart } from "../components/Chart";
import { Field, Notice } from "../components/ui";
import { useLive } from "../live/LiveContext";
import { CONTROLLER_LABELS, fmt } from "../util/format";
import { unwrapDeg } from "../util/phase";
import { coherenceWords, fileName } from "./engineeringWords";
import { usePoll } from "../util/usePoll";

interface TestInfo {
  label: string;
  source: string;
  what: string;
  fields: readonly ParamName[];
}

type ParamName = "amplitude_nm" | "stop_hz" | "sweep_s" | "repetitions" | "gain" | "amplitude_rad";

/** The tests the controller runs (controller/identify/controller_characterization.py). */
export const TESTS: Record<CharacterizationTest, TestInfo> = {
  torque_bandwidth: {
    label: "Torque bandwidth",
    source: "CEP 2015 Fig. 14",
    what: "A torque chirp with the knee clamped; the −3 dB point of measured over desired torque.",
    fields: ["amplitude_nm", "stop_hz", "sweep_s", "repetitions"],
  },
  stiffness: {
    label: "Stiffness control",
    source: "CEP 2015 Table 5",
    what: "The knee is moved along an imposed oscillation while the orthosis renders a stiffness.",
    fields: ["gain", "amplitude_rad", "stop_hz", "sweep_s", "repetitions"],
  },
  damping: {
    label: "Damping control",
    source: "CEP 2015 Fig. 16",
    what: "The knee is moved along an imposed oscillation while the orthosis renders a damping.",
    fields: ["gain", "amplitude_rad", "stop_hz", "sweep_s", "repetitions"],
  },
  motor_impedance: {
    label: "Motor impedance",
    source: "Kong 2009 Table III",
    what: "Zero desired torque while the knee is driven at constant speeds; fits a1 + a2 sgn(v) + a3 v.",
    fields: [],
  },
};

const PARAMS: Record<ParamName, { label: string; unit: (t: CharacterizationTest) => string; hint: string; step: string }> = {
  amplitude_nm: { label: "Torque amplitude", unit: () => "N·m", hint: "The paper: 5 N·m (at most the torque limit).", step: "0.1" },
  stop_hz: { label: "Highest frequency", unit: () => "Hz", hint: "The paper: 20 Hz.", step: "0.5" },
  sweep_s: { label: "Sweep duration", unit: () => "s", hint: "One sweep up and down; the paper: 20 s.", step: "1" },
  repetitions: { label: "Repetitions", unit: () => "", hint: "Sweeps averaged; the paper: 4.", step: "1" },
  gain: { label: "Gain under test", unit: (t) => (t === "damping" ? "N·m·s/rad" : "N·m/rad"), hint: "Required.", step: "0.5" },
  amplitude_rad: { label: "Imposed amplitude", unit: () => "rad", hint: "Knee oscillation amplitude.", step: "0.01" },
};

/** What to do with the knee for each fixture the controller asks for. */
function fixtureStep(status: CharacterizationStatus): { ask: string; confirm: string } {
  if (status.fixture === "held") return { ask: "Clamp the knee so it cannot move.", confirm: "The knee is clamped — continue" };
  if (status.fixture === "free") return { ask: "Free the knee: the leg relaxed, nothing touching the orthosis.", confirm: "The knee is free — continue" };
  const motion = status.fixture_motion ? describeMotion(status.fixture_motion) : "the test's motion";
  return { ask: `Drive the knee with the rig along ${motion}.`, confirm: "The rig drives the knee — continue" };
}

function describeMotion(m: Record<string, unknown>): string {
  const kind = typeof m.kind === "string" ? m.kind.replaceAll("_", " ") : "a motion";
  const amp = typeof m.amplitude_rad === "number" ? ` of ${fmt(m.amplitude_rad, "rad", 2)}` : "";
  return `${kind}${amp}`;
}

const IDLE: CharacterizationStatus = { test: "", state: "idle", progress: 0, message: "", fixture: "", results: [] };

export function EngineeringScreen() {
  const { status: device } = useLive();
  const [test, setTest] = useState<CharacterizationTest>("torque_bandwidth");
  const [values, setValues] = useState<Partial<Record<ParamName, string>>>({ gain: "30" });
  const [errors, setErrors] = useState<Record<string, string>>({});
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);
  const [status, setStatus] = useState<CharacterizationStatus>(IDLE);
  const [result, setResult] = useState<CharacterizationResult | null>(null);
  const running = status.state === "running";
  const connected = device.connected === true;

  // The test state, polled fast while a test runs so its progress moves smoothly.
  usePoll(
    async () => {
      const { data, response } = await api.GET("/api/characterization/status");
      return response.ok ? data : undefined;
    },
    setStatus,
    running ? 400 : 3000,
    connected,
  );

  // The newest result of the selected test, fetched again when a run of it finishes.
  const finished = status.state === "succeeded" && status.test === test;
  const hasResult = status.results.includes(test);
  useEffect(() => {
    if (!hasResult) {
      setResult(null);
      return;
    }
    let alive = true;
    call(api.GET("/api/characterization/results/{test}", { params: { path: { test } } }))
      .then((r) => alive && setResult(r))
      .catch((e: unknown) => alive && setError(messageOf(e)));
    return () => {
      alive = false;
    };
  }, [test, hasResult, finished, status.message]);

  async function act(fn: () => Promise<void>) {
    setBusy(true);
    setError("");
    try {
      await fn();
    } catch (e) {
      if (e instanceof ApiError && Object.keys(e.fieldErrors).length) setErrors(e.fieldErrors);
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  }

  const start = () =>
    act(async () => {
      setErrors({});
      // Empty fields are left out: the controller then uses the paper's protocol.
      const given = TESTS[test].fields.flatMap((name) => {
        const text = values[name]?.trim();
        return text ? [[name, Number(text)] as const] : [];
      });
      const body: TestIn = { test, ...Object.fromEntries(given) };
      const r = await call(api.POST("/api/characterization/tests", { body }));
      setStatus(r.characterization);
    });
  const confirm = () =>
    act(async () => {
      const r = await call(api.POST("/api/characterization/confirm"));
      setStatus(r.characterization);
    });
  const stop = () => act(async () => void (await call(api.POST("/api/device/disable"))));

  const info = TESTS[test];
  const check = device.design_check;
  return (
    <section aria-labelledby="eng-title">
      <div className="page-head">
        <h1 id="eng-title">Tests and controller design</h1>
      </div>
      {!connected ? <Notice kind="info">Connect the orthosis or the simulated one on the Device screen first.</Notice> : null}
      {error ? <Notice>{error}</Notice> : null}
      <div className="grid-2">
        <div className="card" data-testid="design-check">
          <h2>Torque loop design check</h2>
          {check ? (
            <dl className="facts">
              <dt>Controller</dt>
              <dd>{CONTROLLER_LABELS[check.controller] ?? check.controller}</dd>
              <dt>Verdict</dt>
              <dd data-testid="design-verdict">{check.state === "running" ? "Being computed…" : check.state === "passed" ? "Passed: enabling allowed" : "Failed: enabling refused"}</dd>
              <dt>Loop rate</dt>
              <dd>{fmt(check.loop_rate_hz, "Hz", 0)}, {check.delay_samples ?? "—"} sample(s) of delay</dd>
              <dt>Gain margin</dt>
              <dd>{fmt(check.gain_margin_db, "dB", 1)} (at least {fmt(check.min_gain_margin_db, "dB", 0)})</dd>
              <dt>Phase margin</dt>
              <dd>
                {fmt(check.phase_margin_deg, "°", 1)} at {fmt(check.crossover_hz, "Hz", 1)}
              </dd>
              <dt>Closed-loop bandwidth</dt>
              <dd>{fmt(check.bandwidth_hz, "Hz", 1)}</dd>
            </dl>
          ) : (
            <p className="muted">No controller connected.</p>
          )}
          <p className="muted small">Computed by the controller on the sampled loop with its delay; ENABLE is refused unless it passes.</p>
        </div>
        <div className="card">
          <h2>Characterization test</h2>
          <div className="field">
            <label htmlFor="eng-test">Test</label>
            <select id="eng-test" value={test} disabled={running} onChange={(e) => setTest(e.target.value as CharacterizationTest)}>
              {(Object.keys(TESTS) as CharacterizationTest[]).map((t) => (
                <option key={t} value={t}>
                  {TESTS[t].label} ({TESTS[t].source})
                </option>
              ))}
            </select>
            <div className="hint">{info.what}</div>
          </div>
          {info.fields.map((name) => (
            <Field key={name} label={PARAMS[name].label} unit={PARAMS[name].unit(test)} hint={PARAMS[name].hint} error={errors[name]}>
              {(id, describedBy) => (
                <input
                  id={id}
                  type="number"
                  step={PARAMS[name].step}
                  inputMode="decimal"
                  aria-describedby={describedBy}
                  disabled={running}
                  value={values[name] ?? ""}
                  placeholder="paper's value"
                  onChange={(e) => setValues((v) => ({ ...v, [name]: e.target.value }))}
                />
              )}
            </Field>
          ))}
          {running ? (
            <div className="progress-block" data-testid="test-progress">
              <progress max={1} value={status.progress} aria-label="Test progress" />
              <span className="small" data-testid="test-percent">
                {fmt(100 * status.progress, "%", 0)}
              </span>
              {status.message ? <span className="small">{sentence(status.message)}</span> : null}
            </div>
          ) : null}
          {running && status.fixture ? (
            <div className="fixture-step" data-testid="test-fixture">
              <p>{fixtureStep(status).ask}</p>
              <button type="button" className="btn btn-primary" disabled={busy} onClick={() => void confirm()}>
                {fixtureStep(status).confirm}
              </button>
            </div>
          ) : null}
          {!running && status.state === "failed" ? <Notice>Test failed: {sentence(status.message || "no reason reported")}</Notice> : null}
          <div className="actions">
            {running ? (
              <button type="button" className="btn" disabled={busy} onClick={() => void stop()}>
                Stop the test
              </button>
            ) : (
              <button type="button" className="btn btn-primary" disabled={busy || !connected} onClick={() => void start()}>
                Start {info.label.toLowerCase()}
              </button>
            )}
          </div>
          <p className="muted small">The orthosis moves during a test. The STOP button (or Esc) works here as on every screen.</p>
        </div>
      </div>
      {result ? <ResultCard result={result} /> : null}
    </section>
  );
}

function ResultCard({ result }: { result: CharacterizationResult }) {
  const info = TESTS[result.test];
  const when = new Date(result.finished_unix_s * 1000).toLocaleString();
  // Up to the top of the sweep only: above it nothing was excited and the estimate is noise. A log
  // frequency axis needs f > 0, and the phase reads on past -180 degrees (unwrapped).
  const top = result.sweep_stop_hz ?? Infinity;
  const keep = result.frequency_hz.flatMap((f, i) => (f > 0 && f <= top ? [i] : []));
  const frf: [number[], number[], number[]] = [
    keep.map((i) => result.frequency_hz[i]!),
    keep.map((i) => result.magnitude_db[i]!),
    unwrapDeg(keep.map((i) => result.phase_deg[i]!)),
  ];
  return (
    <div className="card" data-testid="test-result">
      <h2>
        {info.label}: newest result <span className="muted small">({when})</span>
      </h2>
      {result.test === "motor_impedance" ? (
        <dl className="facts">
          <dt>a1, bias</dt>
          <dd data-testid="result-a1">{fmt(result.bias_nm, "N·m", 3)}</dd>
          <dt>a2, friction</dt>
          <dd>{fmt(result.friction_nm, "N·m", 3)}</dd>
          <dt>a3, damping</dt>
          <dd>{fmt(result.damping_nm_s_per_rad, "N·m·s/rad", 3)}</dd>
          <dt>Fit residual</dt>
          <dd>{fmt(result.residual_rms_nm, "N·m rms", 3)} over {result.points ?? "—"} points</dd>
        </dl>
      ) : (
        <>
          <dl className="facts">
            <dt>−3 dB bandwidth</dt>
            <dd data-testid="result-bandwidth">
              {result.bandwidth_hz == null ? "not reached within the sweep" : `${fmt(result.bandwidth_hz, "Hz", 2)} ± ${fmt(result.uncertainty_hz ?? 0, "Hz", 2)}`}
            </dd>
            {result.gain != null ? (
              <>
                <dt>Gain under test</dt>
                <dd>{fmt(result.gain, result.test === "damping" ? "N·m·s/rad" : "N·m/rad", 1)}</dd>
              </>
            ) : null}
            <dt>Coherence</dt>
            <dd data-testid="result-coherence">{coherenceWords(result)}</dd>
          </dl>
          {result.warnings.length ? (
            <Notice kind="warn">
              {result.warnings.map((w) => (
                <span key={w}>{sentence(w)} </span>
              ))}
            </Notice>
          ) : null}
          {frf[0].length ? (
            <Chart
              title="Frequency response"
              testId="result-frf"
              data={frf}
              series={[
                { label: "Magnitude (dB)", stroke: "#1d4ed8", scale: "db" },
                { label: "Phase (°)", stroke: "#b45309", scale: "deg", dash: [6, 4] },
              ]}
              xLabel="Frequency (Hz, log scale)"
              logX
              axes={[
                { scale: "db", label: "Magnitude (dB)" },
                { scale: "deg", label: "Phase (°)", side: 1 },
              ]}
            />
          ) : null}
        </>
      )}
      <p className="muted small">
        {CONTROLLER_LABELS[result.torque_controller] ?? result.torque_controller}, spring {result.spring}, {fmt(result.loop_rate_hz, "Hz", 0)}. Stored on the controller.
        {" "}<span className="detail">File: {fileName(result.stored_in)}</span>
      </p>
    </div>
  );
}

