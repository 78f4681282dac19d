"""Login throttling: after too many failures for a username or a client address, refuse for a while."""

from __future__ import annotations

import threading
from collections import defaultdict
from collections.abc import Callable

#: Failures allowed per client address, as a multiple of the per-username limit.
ADDRESS_FACTOR = 4


class LoginThrottle:
    """Keys are "user:NAME" (limit `max_failures`) and "addr:HOST" (limit `max_failures * ADDRESS_FACTOR`)."""

    def __init__(self, max_failures: int, lockout_s: float, clock: Callable[[], float]) -> None:
        self._max = max_failures
        self._lockout_s = lockout_s
        self._clock = clock
        self._failures: dict[str, list[float]] = defaultdict(list)
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> list[float]:
        kept = [t for t in self._failures.get(key, []) if now - t < self._lockout_s]
        if kept:
            self._failures[key] = kept
        else:
            self._failures.pop(key, None)
        return kept

    def _limit(self, key: str) -> int:
        # Every console on this machine logs in from the same loopback address: the per-address
        # limit is higher, so that one user's typos do not lock everybody out.
        return self._max * ADDRESS_FACTOR if key.startswith("addr:") else self._max

    def retry_after_s(self, *keys: str) -> float:
        """Seconds until a login for these keys is allowed again; 0 when allowed now."""
        now = self._clock()
        with self._lock:
            waits = [
                self._lockout_s - (now - recent[-self._limit(key)])
                for key in keys
                if len(recent := self._recent(key, now)) >= self._limit(key)
            ]
        return max(waits, default=0.0)

    def failed(self, *keys: str) -> None:
        now = self._clock()
        with self._lock:
            for key in keys:
                self._failures[key].append(now)

    def succeeded(self, *keys: str) -> None:
        with self._lock:
            for key in keys:
                self._failures.pop(key, None)
