// The live socket and the console's heartbeat, run in a Web Worker (liveSocket.worker.ts) so that
// a main thread busy drawing charts and the 3D view never delays the heartbeat the controller
// watches (it stops the session after 1 s without one). The main thread must still answer the
// worker's pings: a page that has not run for MAIN_SILENCE_LIMIT_MS cannot take a click on STOP,
// so the heartbeat then stops and the controller stops the session, as it should.
// Pure logic with injected socket factory and timers, so tests can drive it without a browser.

export const HEARTBEAT_PERIOD_MS = 250;
/** Without an answer from the page for this long, no heartbeat is sent (postMessage is not
 * throttled in a hidden tab, so this is a page that does not run at all). */
export const MAIN_SILENCE_LIMIT_MS = 5000;
export const RECONNECT_MS = 1000;

export type LinkState = "connecting" | "open" | "closed";

/** Page -> worker. */
export type ToWorker =
  | { type: "start"; url: string }
  | { type: "stop" }
  | { type: "estop" }
  | { type: "pong"; n: number };

/** Worker -> page: parsed server messages in batches, the link state, and pings. */
export type FromWorker =
  | { type: "messages"; messages: ServerMessage[] }
  | { type: "state"; state: LinkState }
  | { type: "ping"; n: number }
  | { type: "estop_sent"; sent: boolean };

export interface ServerMessage {
  type?: string;
  [k: string]: unknown;
}

export interface SocketLike {
  readonly readyState: number;
  send(data: string): void;
  close(): void;
  onopen: (() => void) | null;
  onmessage: ((ev: { data: unknown }) => void) | null;
  onclose: (() => void) | null;
}

export interface Env {
  open(url: string): SocketLike;
  now(): number;
  setInterval(fn: () => void, ms: number): number;
  clearInterval(id: number | undefined): void;
  setTimeout(fn: () => void, ms: number): number;
  clearTimeout(id: number | undefined): void;
  post(msg: FromWorker): void;
}

const OPEN = 1;

export class LiveSocketCore {
  private ws: SocketLike | null = null;
  private url = "";
  private stopped = true;
  private timer: number | undefined;
  private retry: number | undefined;
  private pending: ServerMessage[] = [];
  private flushScheduled = false;
  private pingN = 0;
  private lastPongAt: number;
  /** Heartbeats sent, and ones withheld because the page did not answer (for tests and the bench). */
  heartbeats = 0;
  withheld = 0;

  constructor(private readonly env: Env) {
    this.lastPongAt = env.now();
  }

  receive(msg: ToWorker): void {
    if (msg.type === "start") {
      this.url = msg.url;
      this.stopped = false;
      this.lastPongAt = this.env.now();
      this.open();
    } else if (msg.type === "stop") {
      this.stopped = true;
      this.env.clearInterval(this.timer);
      this.env.clearTimeout(this.retry);
      this.ws?.close();
      this.ws = null;
      this.env.post({ type: "state", state: "closed" });
    } else if (msg.type === "estop") {
      const ok = this.ws?.readyState === OPEN;
      if (ok) this.ws!.send(JSON.stringify({ type: "estop" }));
      this.env.post({ type: "estop_sent", sent: ok });
    } else if (msg.type === "pong") {
      this.lastPongAt = this.env.now();
    }
  }

  /** One heartbeat period: ping the page, and send the heartbeat if the page answered lately. */
  beat(): void {
    const ws = this.ws;
    this.env.post({ type: "ping", n: ++this.pingN });
    if (!ws || ws.readyState !== OPEN) return;
    if (this.env.now() - this.lastPongAt > MAIN_SILENCE_LIMIT_MS) {
      this.withheld += 1;
      return;
    }
    ws.send(JSON.stringify({ type: "heartbeat" }));
    this.heartbeats += 1;
  }

  private open(): void {
    this.env.post({ type: "state", state: "connecting" });
    const ws = this.env.open(this.url);
    this.ws = ws;
    ws.onopen = () => {
      this.env.post({ type: "state", state: "open" });
      this.env.clearInterval(this.timer);
      this.beat();
      this.timer = this.env.setInterval(() => this.beat(), HEARTBEAT_PERIOD_MS);
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data !== "string") return;
      try {
        this.pending.push(JSON.parse(ev.data) as ServerMessage);
      } catch {
        return; // not JSON: ignore rather than break the stream
      }
      // Messages that arrive together go to the page in one post.
      if (!this.flushScheduled) {
        this.flushScheduled = true;
        this.env.setTimeout(() => this.flush(), 0);
      }
    };
    ws.onclose = () => {
      this.env.clearInterval(this.timer);
      if (this.ws === ws) this.ws = null;
      this.env.post({ type: "state", state: "closed" });
      if (!this.stopped) this.retry = this.env.setTimeout(() => this.open(), RECONNECT_MS);
    };
  }

  flush(): void {
    this.flushScheduled = false;
    if (this.pending.length === 0) return;
    const messages = this.pending;
    this.pending = [];
    this.env.post({ type: "messages", messages });
  }
}
