// Fixed-size ring buffers for live telemetry: pushing never allocates, the oldest data is dropped,
// and a chart reads the newest window in time order without ever falling behind a queue.

export const CHANNELS = [
  "t_s",
  "knee_angle_deg",
  "reference_angle_deg",
  "desired_torque_nm",
  "measured_torque_nm",
  "gait_phase_index",
  "gait_progress",
  "stiffness_nm_per_rad",
  "damping_nm_s_per_rad",
] as const;
export type Channel = (typeof CHANNELS)[number];

export class TelemetryRing {
  readonly capacity: number;
  private readonly data: Record<Channel, Float64Array>;
  private head = 0; // next write index
  private count = 0;
  private lastSeq = -1;
  /** Samples received since creation, and gaps seen in the sequence numbers. */
  received = 0;
  gaps = 0;
  /** Bumped on every push so a render loop can tell whether anything changed. */
  version = 0;

  constructor(capacity: number) {
    if (!Number.isInteger(capacity) || capacity < 2) throw new RangeError(`capacity must be an integer ≥ 2, got ${capacity}`);
    this.capacity = capacity;
    this.data = Object.fromEntries(CHANNELS.map((c) => [c, new Float64Array(capacity)])) as Record<Channel, Float64Array>;
  }

  get length(): number {
    return this.count;
  }

  push(seq: number, values: Record<Channel, number>): void {
    if (seq <= this.lastSeq) {
      // A far jump back means the controller restarted its numbering: start afresh.
      if (this.lastSeq - seq > this.capacity) this.clear();
      else return; // duplicates and replays of old data are ignored
    }
    if (this.lastSeq >= 0 && seq > this.lastSeq + 1) this.gaps += 1;
    this.lastSeq = seq;
    for (const c of CHANNELS) {
      const v = values[c];
      this.data[c][this.head] = Number.isFinite(v) ? v : Number.NaN;
    }
    this.head = (this.head + 1) % this.capacity;
    if (this.count < this.capacity) this.count += 1;
    this.received += 1;
    this.version += 1;
  }

  /** The newest value of a channel (NaN when empty). */
  latest(channel: Channel): number {
    if (this.count === 0) return Number.NaN;
    return this.data[channel][(this.head - 1 + this.capacity) % this.capacity] ?? Number.NaN;
  }

  /** How many of the newest samples have t_s ≥ tMin (binary search; t_s rises with seq). */
  countSince(tMin: number): number {
    const t = this.data.t_s;
    const oldest = this.head - this.count + this.capacity;
    let lo = 0;
    let hi = this.count; // first logical index with t ≥ tMin lies in [lo, hi]
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if ((t[(oldest + mid) % this.capacity] ?? Number.NaN) >= tMin) hi = mid;
      else lo = mid + 1;
    }
    return this.count - lo;
  }

  /** Copy the newest `n` (default: all) samples of `channel`, oldest first, into `out`. */
  copyInto(channel: Channel, out: Float64Array, n: number = this.count): number {
    const count = Math.max(0, Math.min(n, this.count));
    const src = this.data[channel];
    const start = (this.head - count + this.capacity) % this.capacity;
    const firstPart = Math.min(count, this.capacity - start);
    out.set(src.subarray(start, start + firstPart), 0);
    if (firstPart < count) out.set(src.subarray(0, count - firstPart), firstPart);
    return count;
  }

  /** The stored samples of `channel`, oldest first (a new array; for tests and small reads). */
  toArray(channel: Channel): number[] {
    const out = new Float64Array(this.count);
    this.copyInto(channel, out);
    return Array.from(out);
  }

  clear(): void {
    this.head = 0;
    this.count = 0;
    this.lastSeq = -1;
    this.version += 1;
  }
}
