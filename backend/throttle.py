"""Login throttling by growing delays, never a lock-out.

Failures are counted per (account, client address) and per client address. After `free_failures`
for a pair (or `free_failures * ADDRESS_FACTOR` for an address, whatever the account), each further
attempt must wait a delay that doubles with every failure, up to `max_delay_s`. A guesser is slowed
to one try per `max_delay_s`; the real user at another address is never delayed by someone else's
guesses, and at the same address waits at most `max_delay_s`. A success clears its pair only: one
valid account must not reset the address's count. Counts are forgotten `forget_s` after the last
failure. The client address is the socket's peer; a proxy's X-Forwarded-For counts only from the
addresses of GENU_TRUSTED_PROXIES (uvicorn's proxy headers, set in backend/serve.py).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

#: An address (every account) gets this many times the free failures of one account at it.
ADDRESS_FACTOR = 4
#: The first delay after the free failures.
BASE_DELAY_S = 1.0


@dataclass(frozen=True)
class Failures:
    count: int
    last_unix_s: float


class LoginThrottle:
    def __init__(
        self, free_failures: int, max_delay_s: float, clock: Callable[[], float], forget_s: float = 900.0
    ) -> None:
        self._free = free_failures
        self._max_delay_s = max_delay_s
        self._forget_s = max(forget_s, max_delay_s)
        self._clock = clock
        self._failures: dict[str, Failures] = {}
        self._lock = threading.Lock()

    @staticmethod
    def keys(username: str, address: str) -> tuple[str, str]:
        """The pair's key and the address's key of one login attempt."""
        return f"pair:{username.lower()}|{address}", f"addr:{address}"

    def delay_s(self, key: str, count: int) -> float:
        free = self._free * ADDRESS_FACTOR if key.startswith("addr:") else self._free
        if count < free:
            return 0.0
        return float(min(self._max_delay_s, BASE_DELAY_S * 2.0 ** min(count - free, 62)))

    def retry_after_s(self, *keys: str) -> float:
        """Seconds until a login for these keys is allowed again; 0 when allowed now."""
        now = self._clock()
        with self._lock:
            waits = [0.0]
            for key in keys:
                seen = self._failures.get(key)
                if seen is None:
                    continue
                if now - seen.last_unix_s > self._forget_s:
                    del self._failures[key]
                    continue
                waits.append(seen.last_unix_s + self.delay_s(key, seen.count) - now)
        return max(waits)

    def failed(self, *keys: str) -> None:
        now = self._clock()
        with self._lock:
            for key in keys:
                seen = self._failures.get(key)
                fresh = seen is None or now - seen.last_unix_s > self._forget_s
                self._failures[key] = Failures(1 if fresh or seen is None else seen.count + 1, now)

    def succeeded(self, pair_key: str) -> None:
        with self._lock:
            self._failures.pop(pair_key, None)
