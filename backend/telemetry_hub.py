"""One reader of the controller's telemetry, feeding the live console, the 3D view and the recorder.

The pump thread calls `link.receive()` and hands each batch first to a short ring of recent samples,
waking the live WebSockets at once (`on_fresh`), then to the listeners (the 3D view keeps only the
newest sample), and last to the recorder, whose database writes must not delay the console: the
path from a control tick to the console's chart has a budget of 50 ms at the 95th percentile
(issue 8), the recorder none.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

from backend.device_link import DeviceLink
from backend.recorder import Recorder
from controller.contract.messages import TelemetrySample

#: Samples kept for the live view: 2 s at the fastest loop rate (1 kHz).
_RING_SAMPLES = 2000


class TelemetryHub:
    def __init__(
        self,
        link: DeviceLink,
        recorder: Recorder | None,
        *,
        receive_timeout_s: float = 0.02,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self._link = link
        self._recorder = recorder
        self._timeout_s = receive_timeout_s
        self._wall = wall_clock
        self._ring: deque[TelemetrySample] = deque(maxlen=_RING_SAMPLES)
        #: Host wall-clock time each sample in the ring reached the backend (for latency figures).
        self._arrivals: deque[float] = deque(maxlen=_RING_SAMPLES)
        self._ring_lock = threading.Lock()
        #: Samples ever put in the ring: the position a reader continues from (sequence numbers
        #: start again when the controller restarts, this count does not).
        self._total = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[Sequence[TelemetrySample]], None]] = []
        self._wakers: dict[int, Callable[[], None]] = {}
        self._next_waker = 0
        self.errors = 0
        self.last_error = ""
        #: Host wall-clock time the newest sample arrived (0 before the first): the controller watch
        #: (backend/controller_watch.py) tells a silent controller from a busy one by it.
        self.last_arrival_unix_s = 0.0

    def publish(self, samples: Sequence[TelemetrySample]) -> None:
        if samples:
            received = self._wall()
            self.last_arrival_unix_s = received
            with self._ring_lock:
                self._ring.extend(samples)
                self._arrivals.extend([received] * len(samples))
                self._total += len(samples)
                wakers = list(self._wakers.values())
            for wake in wakers:
                wake()
            for listener in self._listeners:
                listener(samples)
        if self._recorder is not None:
            self._recorder.ingest(samples)
            self._recorder.poll()

    def wake_all(self) -> None:
        """Wake every live socket without new samples (e.g. the controller was lost)."""
        with self._ring_lock:
            wakers = list(self._wakers.values())
        for wake in wakers:
            wake()

    def add_listener(self, listener: Callable[[Sequence[TelemetrySample]], None]) -> None:
        """Also hand every non-empty batch to `listener` (e.g. the 3D scene), on the pump thread."""
        self._listeners.append(listener)

    def on_fresh(self, wake: Callable[[], None]) -> Callable[[], None]:
        """Call `wake()` on the pump thread as soon as new samples are in the ring; it must be quick
        and thread-safe (e.g. `loop.call_soon_threadsafe(event.set)`). Returns the unsubscriber."""
        with self._ring_lock:
            key = self._next_waker
            self._next_waker += 1
            self._wakers[key] = wake

        def remove() -> None:
            with self._ring_lock:
                self._wakers.pop(key, None)

        return remove

    def pump_once(self) -> int:
        samples = self._link.receive(self._timeout_s)
        self.publish(samples)
        return len(samples)

    def since(self, position: int | None) -> tuple[list[TelemetrySample], list[float], int]:
        """(samples put in the ring after `position`, the wall-clock time each reached the backend,
        the new position); everything in the ring when `position` is None or fell out of it. A
        reader passes the position back on its next call: the cost is that of the new samples."""
        with self._ring_lock:
            total = self._total
            count = len(self._ring) if position is None else min(len(self._ring), max(0, total - position))
            fresh = list(itertools.islice(reversed(self._ring), count))
            arrivals = list(itertools.islice(reversed(self._arrivals), count))
        fresh.reverse()
        arrivals.reverse()
        return fresh, arrivals, total

    def latest(self) -> TelemetrySample | None:
        with self._ring_lock:
            return self._ring[-1] if self._ring else None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.pump_once()
            except Exception as exc:  # keep pumping: one bad batch must not stop the recording
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self._stop.wait(0.05)

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="genu-telemetry", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
