import { useEffect, useState } from "react";
import { api, call, callAs } from "../api/client";
import { messageOf, sentence } from "../api/errors";
import type { CalibrationOut, DeviceKind, DeviceStatus } from "../api/types";
import { useAuth } from "../auth";
import { ConfirmDialog, Notice } from "../components/ui";
import { useLive } from "../live/LiveContext";
import { fmt } from "../util/format";

export function DeviceScreen() {
  const { user } = useAuth();
  const { status, setStatus, refreshStatus, lastFault, link } = useLive();
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);
  const [confirmReset, setConfirmReset] = useState(false);
  const [calibration, setCalibration] = useState<CalibrationOut | null>(null);
  const [calibrating, setCalibrating] = useState<"" | "backlash" | "spring">("");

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

  useEffect(() => {
    let alive = true;
    const poll = async () => {
      try {
        const { data, response } = await api.GET("/api/device/calibration");
        if (alive && response.ok && data) setCalibration(data as CalibrationOut);
      } catch {
        /* shown through the status instead */
      }
    };
    void poll();
    // Poll faster while a procedure runs so its progress moves smoothly.
    const t = window.setInterval(() => void poll(), calibrating ? 400 : 3000);
    return () => {
      alive = false;
      window.clearInterval(t);
    };
  }, [calibrating]);

  async function calibrate(procedure: "backlash" | "spring") {
    setCalibrating(procedure);
    await act(() => call(api.POST("/api/device/calibrate", { body: { procedure } })));
    setCalibrating("");
  }

  const trainee = user?.role === "trainee";
  const fault = status.fault || lastFault?.code || "";
  const reason = sentence(status.fault_reason || lastFault?.reason || "");
  return (
    <section aria-labelledby="dev-title">
      <div className="page-head">
        <h1 id="dev-title">Device</h1>
      </div>
      {error ? <Notice>{error}</Notice> : null}
      {fault ? (
        <div className="card card-fault" role="alert" data-testid="fault-card">
          <h2>Fault: {fault}</h2>
          <p>{reason || "No reason was reported."}</p>
          <p className="small">Check the patient and the orthosis before resetting. The reset is recorded with your name.</p>
          <button type="button" className="btn btn-primary" onClick={() => setConfirmReset(true)} disabled={busy}>
            Reset fault…
          </button>
        </div>
      ) : null}
      <div className="grid-2">
        <div className="card">
          <h2>Connection</h2>
          <dl className="facts">
            <dt>Device</dt>
            <dd>{status.connected ? (status.device_kind === "real" ? "Orthosis (EPOS drive)" : "Simulated orthosis") : "Not connected"}</dd>
            <dt>Drive state</dt>
            <dd data-testid="drive-state">{status.drive_state || "—"}</dd>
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
            {Object.entries(calibration?.calibration ?? {})
              .filter(([k]) => k !== "progress")
              .map(([k, v]) => (
                <FactRow key={k} name={k} value={v} />
              ))}
          </dl>
          {calibrating ? (
            <div className="progress-block" data-testid="calibration-progress">
              <span className="small">{calibrating === "backlash" ? "Centring the backlash…" : "Measuring the spring…"}</span>
              {typeof calibration?.calibration?.progress === "number" ? (
                <>
                  <progress max={1} value={Math.max(0, Math.min(1, calibration.calibration.progress))} aria-label="Calibration progress" />
                  <span className="small">{fmt(100 * calibration.calibration.progress, "%", 0)}</span>
                </>
              ) : (
                <progress aria-label="Calibration in progress" />
              )}
            </div>
          ) : null}
          <div className="actions">
            <button type="button" className="btn" disabled={busy || !status.connected || calibrating !== ""} onClick={() => void calibrate("backlash")}>
              Centre backlash
            </button>
            <button type="button" className="btn" disabled={busy || !status.connected || calibrating !== ""} onClick={() => void calibrate("spring")}>
              Measure spring
            </button>
          </div>
          <p className="muted small">
            Backlash centring moves the motor slowly each way until the output encoder moves one pulse (CEP 2015 sec. 3); the leg must be free.
          </p>
        </div>
      </div>
      <ConfirmDialog
        open={confirmReset}
        title="Reset the fault?"
        confirmLabel="Reset fault"
        onCancel={() => setConfirmReset(false)}
        onConfirm={() => {
          setConfirmReset(false);
          void act(() => call(api.POST("/api/device/reset-fault")));
        }}
      >
        <p>
          Fault <strong>{fault}</strong>: {reason || "No reason reported."}
        </p>
        <p>Only reset when the patient is safe and the cause is understood. The drive stays disabled until you enable it again.</p>
      </ConfirmDialog>
    </section>
  );
}

/** A calibration result: the unit comes from the key's suffix (project naming convention). */
function FactRow(props: { name: string; value: unknown }) {
  const units: [string, string][] = [
    ["_nm_per_rad", "N·m/rad"],
    ["_rad", "rad"],
    ["_deg", "°"],
    ["_counts", "counts"],
    ["_s", "s"],
  ];
  const unit = units.find(([suffix]) => props.name.endsWith(suffix));
  const label = (unit ? props.name.slice(0, -unit[0].length) : props.name).replace(/_/g, " ");
  const v = props.value;
  const text = typeof v === "number" ? fmt(v, unit?.[1] ?? "", unit?.[1] === "rad" ? 4 : 2) : typeof v === "boolean" ? (v ? "yes" : "no") : String(v ?? "—");
  return (
    <>
      <dt>{label}</dt>
      <dd>{text}</dd>
    </>
  );
}
