// Poll a procedure's state: at once, then every `intervalMs` (callers poll faster while something
// runs so its progress moves smoothly). A poll that fails is skipped: the device badge and the
// live link show a lost controller.
import { useEffect, useRef } from "react";

export function usePoll<T>(fetch: () => Promise<T | undefined>, onData: (data: T) => void, intervalMs: number, enabled = true): void {
  // The newest callbacks, without restarting the timer when only they change.
  const latest = useRef({ fetch, onData });
  latest.current = { fetch, onData };
  useEffect(() => {
    if (!enabled) return;
    let alive = true;
    const poll = async () => {
      try {
        const data = await latest.current.fetch();
        if (alive && data !== undefined) latest.current.onData(data);
      } catch {
        /* shown through the device status instead */
      }
    };
    void poll();
    const t = window.setInterval(() => void poll(), intervalMs);
    return () => {
      alive = false;
      window.clearInterval(t);
    };
  }, [intervalMs, enabled]);
}
