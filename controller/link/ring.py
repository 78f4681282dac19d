"""Ring buffer of the last telemetry samples, for replay to a recorder that missed some.

Preallocated: one slot per sample, holding the sample's packed msgpack row (about 150 bytes, not
tracked by the garbage collector) and its sequence number. Appending is O(1) and never allocates
a slot; the default 65 536 slots hold 65 s at 1 kHz (CEP 2015 runs at 200 Hz: 5.5 min).
"""

from __future__ import annotations

from array import array

#: ≥ 60 s at the highest loop rate (1 kHz).
DEFAULT_CAPACITY = 65_536


class TelemetryRing:
    """Packed rows indexed by sequence number; not thread-safe (the loop thread owns it)."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity={capacity} must be at least 1 sample")
        self.capacity = capacity
        self._rows: list[bytes] = [b""] * capacity
        self._seqs = array("q", [-1]) * capacity
        self._first_seq = -1
        self._newest_seq = -1

    @property
    def newest_seq(self) -> int:
        """Sequence number of the last sample appended; -1 when empty."""
        return self._newest_seq

    @property
    def oldest_seq(self) -> int:
        """Oldest sequence number still held; -1 when empty."""
        if self._newest_seq < 0:
            return -1
        return max(self._first_seq, self._newest_seq - self.capacity + 1)

    def append(self, seq: int, packed_row: bytes) -> None:
        if seq <= self._newest_seq:
            raise ValueError(f"seq={seq} must be greater than the last one, {self._newest_seq}")
        if seq < 0:
            raise ValueError(f"seq={seq} must not be negative")
        slot = seq % self.capacity
        self._rows[slot] = packed_row
        self._seqs[slot] = seq
        if self._first_seq < 0:
            self._first_seq = seq
        self._newest_seq = seq

    def rows(self, from_seq: int, to_seq: int, max_rows: int) -> tuple[list[bytes], int]:
        """Packed rows with from_seq ≤ seq ≤ to_seq still held, scanning at most `max_rows` numbers.

        Returns the rows and the next sequence number to ask for (> to_seq when the range is done).
        """
        if max_rows < 1:
            raise ValueError(f"max_rows={max_rows} must be at least 1")
        oldest = self.oldest_seq
        if oldest < 0:
            return [], to_seq + 1
        start = max(from_seq, oldest)
        stop = min(to_seq, self._newest_seq, start + max_rows - 1)
        found: list[bytes] = []
        capacity = self.capacity
        seqs = self._seqs
        for seq in range(start, stop + 1):
            slot = seq % capacity
            if seqs[slot] == seq:
                found.append(self._rows[slot])
        next_seq = stop + 1 if stop < min(to_seq, self._newest_seq) else to_seq + 1
        return found, next_seq
