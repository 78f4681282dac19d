// @vitest-environment node
import { describe, expect, it } from "vitest";
import { LIMITS, moveBoundary, paperVariableImpedance, removePhase, samePhases, setEnd, setGain, setStart, splitPhase, validatePhases } from "./model";

describe("schedule model", () => {
  it("accepts the paper's variable impedance schedule", () => {
    expect(validatePhases(paperVariableImpedance())).toEqual({});
  });

  it("names the field and the limit when a value is out of range", () => {
    const p = paperVariableImpedance();
    p[1] = { ...p[1]!, stiffness_nm_per_rad: 500 };
    expect(validatePhases(p)).toEqual({ "phases.1.stiffness_nm_per_rad": `Must be between 0 and ${LIMITS.stiffness_nm_per_rad.max}.` });
  });

  it("refuses gaps, a cycle that does not reach 100 % and non-finite numbers", () => {
    const p = paperVariableImpedance();
    p[1] = { ...p[1]!, start_percent: 65, end_percent: 90, damping_nm_s_per_rad: Number.NaN };
    const errs = validatePhases(p);
    expect(Object.keys(errs).sort()).toEqual(["phases.1.damping_nm_s_per_rad", "phases.1.end_percent", "phases.1.start_percent"]);
  });

  it("needs an equilibrium angle when the reference is fixed", () => {
    const p = paperVariableImpedance();
    p[0] = { ...p[0]!, reference: "equilibrium", equilibrium_angle_deg: null };
    expect(validatePhases(p)["phases.0.equilibrium_angle_deg"]).toMatch(/Needed/);
  });

  it("clamps dragged gains to the limits", () => {
    const p = setGain(paperVariableImpedance(), 0, "stiffness_nm_per_rad", 999);
    expect(p[0]!.stiffness_nm_per_rad).toBe(LIMITS.stiffness_nm_per_rad.max);
    expect(setGain(p, 1, "damping_nm_s_per_rad", -3)[1]!.damping_nm_s_per_rad).toBe(0);
  });

  it("moves a boundary but keeps every phase at least 1 % long and contiguous", () => {
    const p = moveBoundary(paperVariableImpedance(), 0, 150);
    expect(p[0]!.end_percent).toBe(99);
    expect(p[1]!.start_percent).toBe(99);
    expect(validatePhases(p)).toEqual({});
  });

  it("splits and removes phases without leaving gaps", () => {
    const split = splitPhase(paperVariableImpedance(), 0);
    expect(split.map((p) => [p.start_percent, p.end_percent])).toEqual([[0, 30], [30, 60], [60, 100]]);
    const removed = removePhase(split, 1);
    expect(removed.map((p) => [p.start_percent, p.end_percent])).toEqual([[0, 60], [60, 100]]);
    expect(validatePhases(removed)).toEqual({});
  });

  it("moves the next phase's start with a phase's end, and the previous end with a start", () => {
    const three = splitPhase(paperVariableImpedance(), 0); // 0-30, 30-60, 60-100
    const ended = setEnd(three, 0, 40);
    expect(ended.map((p) => [p.start_percent, p.end_percent])).toEqual([[0, 40], [40, 60], [60, 100]]);
    expect(validatePhases(ended)).toEqual({});
    const started = setStart(three, 2, 70);
    expect(started.map((p) => [p.start_percent, p.end_percent])).toEqual([[0, 30], [30, 70], [70, 100]]);
    // While the field is empty only the field changes; the neighbour keeps its start.
    const typing = setEnd(three, 1, Number.NaN);
    expect(typing[2]!.start_percent).toBe(60);
  });

  it("tells edited phases from the saved ones", () => {
    const saved = paperVariableImpedance();
    expect(samePhases(saved, paperVariableImpedance())).toBe(true);
    expect(samePhases(saved, setGain(saved, 1, "stiffness_nm_per_rad", 30))).toBe(false);
  });
});
