// @vitest-environment node
import { describe, expect, it } from "vitest";
import { HEARTBEAT_PERIOD_MS, LiveSocketCore, MAIN_SILENCE_LIMIT_MS, type Env, type FromWorker, type SocketLike } from "./liveSocketCore";

/** A stepped clock and timer queue, and sockets that record what was sent. */
function harness() {
  let now = 0;
  let nextId = 1;
  const timers = new Map<number, { at: number; every: number; fn: () => void }>();
  const posted: FromWorker[] = [];
  const sockets: (SocketLike & { sent: string[]; readyState: number })[] = [];
  const env: Env = {
    open: () => {
      const s = { readyState: 0, sent: [] as string[], send(d: string) { this.sent.push(d); }, close() { this.readyState = 3; this.onclose?.(); }, onopen: null, onmessage: null, onclose: null } as SocketLike & { sent: string[]; readyState: number };
      sockets.push(s);
      return s;
    },
    now: () => now,
    setInterval: (fn, ms) => (timers.set(nextId, { at: now + ms, every: ms, fn }), nextId++),
    clearInterval: (id) => void (id !== undefined && timers.delete(id)),
    setTimeout: (fn, ms) => (timers.set(nextId, { at: now + ms, every: 0, fn }), nextId++),
    clearTimeout: (id) => void (id !== undefined && timers.delete(id)),
    post: (m) => posted.push(m),
  };
  const advance = (ms: number) => {
    const end = now + ms;
    for (;;) {
      const due = [...timers.entries()].filter(([, t]) => t.at <= end).sort((a, b) => a[1].at - b[1].at)[0];
      if (!due) break;
      const [id, t] = due;
      now = t.at;
      if (t.every > 0) t.at += t.every;
      else timers.delete(id);
      t.fn();
    }
    now = end;
  };
  return { env, posted, sockets, advance };
}

function openSocket(h: ReturnType<typeof harness>, core: LiveSocketCore) {
  core.receive({ type: "start", url: "ws://127.0.0.1:1/api/live" });
  const ws = h.sockets[0]!;
  ws.readyState = 1;
  ws.onopen?.();
  return ws;
}

const heartbeats = (ws: { sent: string[] }) => ws.sent.filter((d) => d.includes("heartbeat")).length;

describe("LiveSocketCore", () => {
  it("sends the heartbeat every period while the page answers its pings", () => {
    const h = harness();
    const core = new LiveSocketCore(h.env);
    const ws = openSocket(h, core);
    for (let i = 0; i < 20; i++) {
      h.advance(HEARTBEAT_PERIOD_MS);
      for (const m of h.posted.splice(0)) if (m.type === "ping") core.receive({ type: "pong", n: m.n });
    }
    expect(heartbeats(ws)).toBe(21); // one at open, one per period
    expect(core.withheld).toBe(0);
  });

  it("withholds the heartbeat once the page has not answered for the silence limit", () => {
    const h = harness();
    const core = new LiveSocketCore(h.env);
    const ws = openSocket(h, core);
    h.advance(MAIN_SILENCE_LIMIT_MS + 2 * HEARTBEAT_PERIOD_MS); // no pong at all
    const sent = heartbeats(ws);
    expect(sent).toBeLessThanOrEqual(MAIN_SILENCE_LIMIT_MS / HEARTBEAT_PERIOD_MS + 1);
    expect(core.withheld).toBeGreaterThan(0);
    core.receive({ type: "pong", n: 1 }); // the page runs again
    h.advance(HEARTBEAT_PERIOD_MS);
    expect(heartbeats(ws)).toBe(sent + 1);
  });

  it("batches server messages, ignores non-JSON, reconnects after a close and forwards the stop", () => {
    const h = harness();
    const core = new LiveSocketCore(h.env);
    const ws = openSocket(h, core);
    ws.onmessage?.({ data: JSON.stringify({ type: "status", enabled: true }) });
    ws.onmessage?.({ data: "not json" });
    ws.onmessage?.({ data: JSON.stringify({ type: "fault", code: "torque_limit" }) });
    h.advance(0);
    const batches = h.posted.filter((m) => m.type === "messages");
    expect(batches).toEqual([{ type: "messages", messages: [{ type: "status", enabled: true }, { type: "fault", code: "torque_limit" }] }]);
    core.receive({ type: "estop" });
    expect(ws.sent).toContain(JSON.stringify({ type: "estop" }));
    ws.close();
    h.advance(1000);
    expect(h.sockets).toHaveLength(2);
    core.receive({ type: "stop" });
    h.advance(5000);
    expect(h.sockets).toHaveLength(2);
  });
});
