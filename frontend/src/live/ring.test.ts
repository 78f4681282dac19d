// @vitest-environment node
import { describe, expect, it } from "vitest";
import { LiveConnection } from "./LiveConnection";
import { CHANNELS, TelemetryRing, type Channel } from "./ring";

function values(v: number): Record<Channel, number> {
  return Object.fromEntries(CHANNELS.map((c) => [c, v])) as Record<Channel, number>;
}

describe("TelemetryRing", () => {
  it("keeps the newest samples in time order and drops the oldest", () => {
    const r = new TelemetryRing(4);
    for (let i = 0; i < 10; i++) r.push(i, values(i));
    expect(r.length).toBe(4);
    expect(r.toArray("t_s")).toEqual([6, 7, 8, 9]);
    expect(r.latest("knee_angle_deg")).toBe(9);
  });

  it("finds the visible window and copies only its newest samples", () => {
    const r = new TelemetryRing(8);
    for (let i = 0; i < 12; i++) r.push(i, { ...values(i), t_s: i * 0.5 });
    // stored t: 2.0 … 5.5; samples with t ≥ 4.0 are 4.0, 4.5, 5.0, 5.5
    expect(r.countSince(4.0)).toBe(4);
    expect(r.countSince(-1)).toBe(8);
    expect(r.countSince(99)).toBe(0);
    const out = new Float64Array(8);
    expect(r.copyInto("t_s", out, 3)).toBe(3);
    expect(Array.from(out.subarray(0, 3))).toEqual([4.5, 5.0, 5.5]);
  });

  it("ignores duplicates and counts gaps in the sequence", () => {
    const r = new TelemetryRing(8);
    r.push(1, values(1));
    r.push(1, values(1));
    r.push(5, values(5));
    expect(r.length).toBe(2);
    expect(r.gaps).toBe(1);
  });

  it("stores non-finite values as NaN so charts leave a gap", () => {
    const r = new TelemetryRing(2);
    r.push(0, { ...values(0), measured_torque_nm: Number.POSITIVE_INFINITY });
    expect(Number.isNaN(r.latest("measured_torque_nm"))).toBe(true);
  });

  it("refuses a capacity below 2", () => {
    expect(() => new TelemetryRing(1)).toThrow(/capacity/);
  });
});

describe("LiveConnection.handle", () => {
  it("fills the ring from telemetry messages and passes status and faults on", () => {
    const c = new LiveConnection("ws://127.0.0.1:1/api/live");
    const statuses: unknown[] = [];
    const faults: unknown[] = [];
    c.onStatus((s) => statuses.push(s));
    c.onFault((f) => faults.push(f));
    const sample = (seq: number) => ({
      seq,
      t_s: seq * 0.01,
      knee_angle_deg: 10,
      reference_angle_deg: 12,
      desired_torque_nm: 1,
      measured_torque_nm: 0.9,
      gait_phase: "mid_swing",
      gait_progress: 0.8,
      stiffness_nm_per_rad: 25,
      damping_nm_s_per_rad: 0,
      drive_state: "OPERATION_ENABLED",
      fault: "",
    });
    c.handle(JSON.stringify({ type: "telemetry", samples: [sample(1), sample(2)] }));
    c.handle(JSON.stringify({ type: "status", connected: true, enabled: false }));
    c.handle(JSON.stringify({ type: "fault", code: "TORQUE_LIMIT", reason: "torque above 15 N·m" }));
    c.handle("not json");
    expect(c.ring.length).toBe(2);
    expect(c.ring.latest("gait_phase_index")).toBe(5);
    expect(statuses).toEqual([{ connected: true, enabled: false }]);
    expect(faults).toEqual([{ code: "TORQUE_LIMIT", reason: "torque above 15 N·m" }]);
  });
});
