// The Web Worker that owns the console's live socket and heartbeat (see liveSocketCore.ts).
import { LiveSocketCore, type FromWorker, type SocketLike, type ToWorker } from "./liveSocketCore";

const scope = self as unknown as {
  postMessage(msg: FromWorker): void;
  onmessage: ((ev: MessageEvent<ToWorker>) => void) | null;
};

const core = new LiveSocketCore({
  open: (url) => new WebSocket(url) as unknown as SocketLike,
  now: () => performance.now(),
  setInterval: (fn, ms) => setInterval(fn, ms) as unknown as number,
  clearInterval: (id) => clearInterval(id),
  setTimeout: (fn, ms) => setTimeout(fn, ms) as unknown as number,
  clearTimeout: (id) => clearTimeout(id),
  post: (msg) => scope.postMessage(msg),
});

scope.onmessage = (ev) => core.receive(ev.data);
