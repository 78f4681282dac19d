// The console's WebSocket to /api/live: telemetry into a ring buffer, status and faults to
// listeners, and a heartbeat every 250 ms (the controller stops a session when it is lost).
import type { ChartSample, DeviceStatus } from "../api/types";
import { phaseIndex } from "./phases";
import { TelemetryRing } from "./ring";

/** A live sample is the same record as a chart sample from GET .../samples. */
export type LiveSample = ChartSample;

export interface FaultMessage {
  code: string;
  reason: string;
}

export type LinkState = "connecting" | "open" | "closed";

export const HEARTBEAT_PERIOD_MS = 250;
/** 20 s of samples at up to 200 Hz. */
export const RING_CAPACITY = 4096;

type Listener<T> = (value: T) => void;

export class LiveConnection {
  readonly ring = new TelemetryRing(RING_CAPACITY);
  latest: LiveSample | null = null;
  status: Partial<DeviceStatus> = {};
  state: LinkState = "closed";
  private ws: WebSocket | null = null;
  private heartbeat: number | undefined;
  private retry: number | undefined;
  private stopped = true;
  private readonly statusListeners = new Set<Listener<Partial<DeviceStatus>>>();
  private readonly faultListeners = new Set<Listener<FaultMessage>>();
  private readonly stateListeners = new Set<Listener<LinkState>>();

  constructor(private readonly url: string = LiveConnection.defaultUrl()) {}

  static defaultUrl(): string {
    const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
    return `${proto}//${window.location.host}/api/live`;
  }

  start(): void {
    this.stopped = false;
    this.open();
  }

  stop(): void {
    this.stopped = true;
    window.clearInterval(this.heartbeat);
    window.clearTimeout(this.retry);
    this.ws?.close();
    this.ws = null;
    this.setState("closed");
  }

  /** Ask the server for an emergency stop over the socket (the HTTP stop is sent as well). */
  sendEstop(): boolean {
    if (this.ws?.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify({ type: "estop" }));
      return true;
    }
    return false;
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

  /** Handle one server message (public so tests can feed messages without a socket). */
  handle(raw: string): void {
    let msg: { type?: string; [k: string]: unknown };
    try {
      msg = JSON.parse(raw) as typeof msg;
    } catch {
      return; // not JSON: ignore rather than break the stream
    }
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

  private open(): void {
    this.setState("connecting");
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => {
      this.setState("open");
      window.clearInterval(this.heartbeat);
      this.heartbeat = window.setInterval(() => {
        if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "heartbeat" }));
      }, HEARTBEAT_PERIOD_MS);
    };
    ws.onmessage = (ev: MessageEvent) => {
      if (typeof ev.data === "string") this.handle(ev.data);
    };
    ws.onclose = () => {
      window.clearInterval(this.heartbeat);
      if (this.ws === ws) this.ws = null;
      this.setState("closed");
      if (!this.stopped) this.retry = window.setTimeout(() => this.open(), 1000);
    };
  }

  private setState(s: LinkState): void {
    this.state = s;
    for (const l of this.stateListeners) l(s);
  }
}
