"""One reader of the controller's telemetry, feeding the recorder and the live console.

The pump thread calls `link.receive()` and hands each batch to the recorder and to a short ring of
recent samples that the live WebSocket reads (decimated) at its own pace.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence

from backend.device_link import DeviceLink
from backend.recorder import Recorder
from controller.link.messages import TelemetrySample

#: Samples kept for the live view: 2 s at the fastest loop rate (1 kHz).
_RING_SAMPLES = 2000


class TelemetryHub:
    def __init__(
        self, link: DeviceLink, recorder: Recorder | None, *, receive_timeout_s: float = 0.02
    ) -> None:
        self._link = link
        self._recorder = recorder
        self._timeout_s = receive_timeout_s
        self._ring: deque[TelemetrySample] = deque(maxlen=_RING_SAMPLES)
        self._ring_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[Sequence[TelemetrySample]], None]] = []
        self.errors = 0
        self.last_error = ""

    def publish(self, samples: Sequence[TelemetrySample]) -> None:
        if samples:
            with self._ring_lock:
                self._ring.extend(samples)
        if self._recorder is not None:
            self._recorder.ingest(samples)
            self._recorder.poll()
        if samples:
            for listener in self._listeners:
                listener(samples)

    def add_listener(self, listener: Callable[[Sequence[TelemetrySample]], None]) -> None:
        """Also hand every non-empty batch to `listener` (e.g. the 3D scene), on the pump thread."""
        self._listeners.append(listener)

    def pump_once(self) -> int:
        samples = self._link.receive(self._timeout_s)
        self.publish(samples)
        return len(samples)

    def recent(self, after_seq: int | None) -> list[TelemetrySample]:
        """Samples newer than `after_seq` still in the ring (all of them when None)."""
        with self._ring_lock:
            if after_seq is None:
                return list(self._ring)
            return [s for s in self._ring if s.seq > after_seq]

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
