import { useState } from "react";
import { api, call, callAs } from "../api/client";
import { messageOf, sentence } from "../api/errors";
import type { CalibrationOut, DeviceKind, DeviceStatus } from "../api/types";
import { useAuth } from "../auth";
import { FaultDetail, FaultSentence, ResetFaultButton } from "../components/FaultPanel";
import { Notice } from "../components/ui";
import { useLive } from "../live/LiveContext";
import { DRIVE_STATE_WORDS, fmt } from "../util/format";
import { usePoll } from "../util/usePoll";

export function DeviceScreen() {
  const { user } = useAuth();
  const { status, setStatus, refreshStatus, lastFault, link } = useLive();
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);
  const [calibration, setCalibration] = useState<CalibrationOut | null>(null);
  // Set from the click until the controller reports the procedure (the POST returns at once).
  const [starting, setStarting] = useState(false);

  async function act(fn: () => Promise<unknown>) {
    setBusy(true);
    setError("");
    try {
      const r = await fn();
      if (r && typeof r === "object" && "connected" in r) setStatus(r as typeof status);
      else void refreshStatus();
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  }

  const connect = (device: DeviceKind) => act(() => callAs<DeviceStatus>(api.POST("/api/device/connect", { body: { device } })));

  const procedure = calibrationView(calibration?.calibration);
  const running = starting || procedure.state === "running";

  // Polled faster while a procedure runs so its progress moves smoothly.
  usePoll(
    async () => {
      const { data, response } = await api.GET("/api/device/calibration");
      return response.ok ? (data as CalibrationOut | undefined) : undefined;
    },
    setCalibration,
    running ? 400 : 3000,
  );

  async function calibrate(which: "backlash" | "spring") {
    setStarting(true);
    await act(async () => {
      const r = await callAs<{ data?: { calibration?: Record<string, unknown> } }>(api.POST("/api/device/calibrate", { body: { procedure: which } }));
      setCalibration((c) => ({ ...c, calibration: r.data?.calibration ?? {} }));
    });
    setStarting(false);
  }

  async function confirmFixture() {
    await act(async () => {
      const r = await callAs<{ calibration?: Record<string, unknown> }>(api.POST("/api/device/calibration/confirm"));
      setCalibration((c) => ({ ...c, calibration: r.calibration ?? {} }));
    });
  }

  const trainee = user?.role === "trainee";
  const fault = status.fault || lastFault?.code || "";
  const reason = status.fault_reason || lastFault?.reason || "";
  return (
    <section aria-labelledby="dev-title">
      <div className="page-head">
        <h1 id="dev-title">Device</h1>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {fault ? (
        <div className="card card-fault stop-banner" role="alert" data-testid="fault-card">
          <h2>The orthosis has stopped</h2>
          <p>
            <FaultSentence code={fault} />
          </p>
          <p className="small">Check the patient and the orthosis before resetting. The reset is recorded with your name.</p>
          <ResetFaultButton code={fault} reason={reason} onError={setError} />
          <FaultDetail code={fault} reason={reason} />
        </div>
      ) : null}
      <div className="grid-2">
        <div className="card">
          <h2>Connection</h2>
          <dl className="facts">
            <dt>Device</dt>
            <dd>{status.connected ? (status.device_kind === "real" ? "Orthosis (EPOS drive)" : "Simulated orthosis") : "Not connected"}</dd>
            <dt>Drive state</dt>
            <dd data-testid="drive-state">
              {status.drive_state ? (
                <>
                  {sentence(DRIVE_STATE_WORDS[status.drive_state] ?? "state unknown").replace(/\.$/, "")}
                  <span className="detail"> (drive state for the engineer: {status.drive_state})</span>
                </>
              ) : (
                "—"
              )}
            </dd>
            <dt>Power stage</dt>
            <dd>{status.enabled ? "Enabled" : "Disabled"}</dd>
            <dt>Controller</dt>
            <dd>{status.controller_alive ? `Running at ${fmt(status.loop_rate_hz, "Hz", 0)}` : "Not running"}</dd>
            <dt>Live link</dt>
            <dd>{link}</dd>
          </dl>
          <div className="actions">
            <button type="button" className="btn" disabled={busy} onClick={() => void connect("simulated")}>
              Connect simulated
            </button>
            {!trainee ? (
              <button type="button" className="btn" disabled={busy} onClick={() => void connect("real")}>
                Connect orthosis
              </button>
            ) : null}
            {status.enabled ? (
              <button type="button" className="btn" disabled={busy} onClick={() => void act(() => call(api.POST("/api/device/disable")))}>
                Disable
              </button>
            ) : (
              <button type="button" className="btn btn-primary" disabled={busy || !status.connected || Boolean(fault)} onClick={() => void act(() => call(api.POST("/api/device/enable")))}>
                Enable
              </button>
            )}
          </div>
          <p className="muted small">Nothing moves until the power stage is enabled. The STOP button (or Esc) works on every screen.</p>
        </div>
        <div className="card">
          <h2>Calibration</h2>
          <dl className="facts" data-testid="calibration">
            <dt>Calibrated</dt>
            <dd>{(calibration?.calibrated ?? status.calibrated) ? "Yes" : "No"}</dd>
          </dl>
          {running ? (
            <div className="progress-block" data-testid="calibration-progress">
              <span className="small">{procedure.procedure === "spring" ? "Measuring the spring…" : "Centring the backlash…"}</span>
              <progress max={1} value={procedure.progress} aria-label="Calibration progress" />
              <span className="small" data-testid="calibration-percent">
                {fmt(100 * procedure.progress, "%", 0)}
              </span>
              {procedure.message ? <span className="small">{sentence(procedure.message)}</span> : null}
            </div>
          ) : null}
          {running && procedure.fixture ? (
            <div className="fixture-step" data-testid="calibration-fixture">
              <p>{FIXTURE_STEPS[procedure.fixture]?.ask ?? `Set the knee fixture “${procedure.fixture}”, then continue.`}</p>
              <button type="button" className="btn btn-primary" disabled={busy} onClick={() => void confirmFixture()}>
                {FIXTURE_STEPS[procedure.fixture]?.confirm ?? "The fixture is set"}
              </button>
            </div>
          ) : null}
          {!running && procedure.state === "succeeded" ? (
            <Notice kind="ok">
              <span data-testid="calibration-result">{sentence(procedure.message || `${procedure.procedure} calibration finished`)}</span>
            </Notice>
          ) : null}
          {!running && procedure.state === "failed" ? <Notice>Calibration failed: {sentence(procedure.message || "no reason reported")}</Notice> : null}
          <div className="actions">
            <button type="button" className="btn" disabled={busy || !status.connected || running} onClick={() => void calibrate("backlash")}>
              Centre backlash
            </button>
            <button type="button" className="btn" disabled={busy || !status.connected || running} onClick={() => void calibrate("spring")}>
              Measure spring
            </button>
          </div>
          <p className="muted small">
            Backlash centring moves the motor slowly each way until the output encoder moves one pulse (CEP 2015 sec. 3); the leg must be free.
          </p>
        </div>
      </div>
    </section>
  );
}

/** What the knee must be for each fixture a procedure asks for (controller/identify/controller_dut.py). */
const FIXTURE_STEPS: Record<string, { ask: string; confirm: string }> = {
  free: { ask: "Free the knee: the leg relaxed, the shank hanging, nothing touching the orthosis.", confirm: "The knee is free — continue" },
  held: { ask: "Clamp the knee so it cannot move.", confirm: "The knee is clamped — continue" },
};

interface CalibrationView {
  procedure: string;
  state: "idle" | "running" | "succeeded" | "failed" | string;
  progress: number;
  message: string;
  fixture: string;
}

/** The controller's calibration status (procedure, state, progress 0..1, message, fixture asked for). */
export function calibrationView(c: Record<string, unknown> | undefined): CalibrationView {
  const str = (k: string) => (typeof c?.[k] === "string" ? (c[k] as string) : "");
  const p = typeof c?.progress === "number" && Number.isFinite(c.progress) ? Math.max(0, Math.min(1, c.progress)) : 0;
  return { procedure: str("procedure"), state: str("state") || "idle", progress: p, message: str("message"), fixture: str("fixture") };
}
