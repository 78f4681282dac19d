// The console's live link to /api/live: telemetry into a ring buffer, status and faults to
// listeners. A Web Worker owns the WebSocket and the heartbeat every 250 ms (the controller stops a
// session when it is lost), so that a busy main thread delays neither (liveSocketCore.ts).
import type { ChartSample, DeviceStatus } from "../api/types";
import type { FromWorker, LinkState, ServerMessage, ToWorker } from "./liveSocketCore";
import { phaseIndex } from "./phases";
import { TelemetryRing } from "./ring";

export { HEARTBEAT_PERIOD_MS } from "./liveSocketCore";
export type { LinkState } from "./liveSocketCore";

/** A live sample is the same record as a chart sample from GET .../samples. */
export type LiveSample = ChartSample;

export interface FaultMessage {
  code: string;
  reason: string;
}

/** 20 s of samples at up to 200 Hz. */
export const RING_CAPACITY = 4096;

type Listener<T> = (value: T) => void;

export class LiveConnection {
  readonly ring = new TelemetryRing(RING_CAPACITY);
  latest: LiveSample | null = null;
  status: Partial<DeviceStatus> = {};
  state: LinkState = "closed";
  private worker: Worker | null = null;
  private readonly statusListeners = new Set<Listener<Partial<DeviceStatus>>>();
  private readonly faultListeners = new Set<Listener<FaultMessage>>();
  private readonly stateListeners = new Set<Listener<LinkState>>();

  constructor(private readonly url: string = LiveConnection.defaultUrl()) {}

  static defaultUrl(): string {
    const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
    return `${proto}//${window.location.host}/api/live`;
  }

  start(): void {
    if (this.worker) return;
    const worker = new Worker(new URL("./liveSocket.worker.ts", import.meta.url), { type: "module" });
    worker.onmessage = (ev: MessageEvent<FromWorker>) => this.fromWorker(ev.data);
    this.worker = worker;
    this.post({ type: "start", url: this.url });
  }

  stop(): void {
    this.post({ type: "stop" });
    this.worker?.terminate();
    this.worker = null;
    this.setState("closed");
  }

  /** Ask the server for an emergency stop over the socket (the HTTP stop is sent as well). */
  sendEstop(): boolean {
    if (this.state !== "open") return false;
    this.post({ type: "estop" });
    return true;
  }

  onStatus(l: Listener<Partial<DeviceStatus>>): () => void {
    this.statusListeners.add(l);
    return () => this.statusListeners.delete(l);
  }
  onFault(l: Listener<FaultMessage>): () => void {
    this.faultListeners.add(l);
    return () => this.faultListeners.delete(l);
  }
  onState(l: Listener<LinkState>): () => void {
    this.stateListeners.add(l);
    return () => this.stateListeners.delete(l);
  }

  private post(msg: ToWorker): void {
    this.worker?.postMessage(msg);
  }

  private fromWorker(msg: FromWorker): void {
    if (msg.type === "ping") this.post({ type: "pong", n: msg.n });
    else if (msg.type === "state") this.setState(msg.state);
    else if (msg.type === "messages") for (const m of msg.messages) this.handle(m);
  }

  /** Handle one server message, parsed (by the worker) or as text (public so tests can feed it). */
  handle(raw: string | ServerMessage): void {
    let msg: ServerMessage;
    if (typeof raw === "string") {
      try {
        msg = JSON.parse(raw) as ServerMessage;
      } catch {
        return; // not JSON: ignore rather than break the stream
      }
    } else msg = raw;
    if (msg.type === "telemetry" && Array.isArray(msg.samples)) {
      for (const s of msg.samples as LiveSample[]) this.pushSample(s);
    } else if (msg.type === "status") {
      const { type: _type, ...rest } = msg;
      this.status = { ...this.status, ...(rest as Partial<DeviceStatus>) };
      for (const l of this.statusListeners) l(this.status);
    } else if (msg.type === "fault") {
      const f = { code: String(msg.code ?? ""), reason: String(msg.reason ?? "") };
      for (const l of this.faultListeners) l(f);
    }
  }

  pushSample(s: LiveSample): void {
    this.ring.push(s.seq, {
      t_s: s.t_s,
      knee_angle_deg: s.knee_angle_deg,
      reference_angle_deg: s.reference_angle_deg,
      desired_torque_nm: s.desired_torque_nm,
      measured_torque_nm: s.measured_torque_nm,
      gait_phase_index: phaseIndex(s.gait_phase),
      gait_progress: s.gait_progress,
      stiffness_nm_per_rad: s.stiffness_nm_per_rad,
      damping_nm_s_per_rad: s.damping_nm_s_per_rad,
    });
    this.latest = s;
  }

  private setState(s: LinkState): void {
    this.state = s;
    for (const l of this.stateListeners) l(s);
  }
}
