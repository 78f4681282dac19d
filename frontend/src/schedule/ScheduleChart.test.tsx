import { cleanup, fireEvent, render, screen } from "@testing-library/react";
import { useState } from "react";
import { afterEach, describe, expect, it } from "vitest";
import type { Phase } from "../api/types";
import { LIMITS, paperVariableImpedance } from "./model";
import { ScheduleChart } from "./ScheduleChart";

function Harness(props: { onPhases: (p: Phase[]) => void }) {
  const [phases, setPhases] = useState(paperVariableImpedance());
  return (
    <ScheduleChart
      phases={phases}
      onChange={(p) => {
        setPhases(p);
        props.onPhases(p);
      }}
    />
  );
}

afterEach(cleanup);

describe("ScheduleChart", () => {
  it("moves a stiffness handle with the keyboard and clamps at the limit", () => {
    let last: Phase[] = [];
    render(<Harness onPhases={(p) => (last = p)} />);
    const handle = screen.getByRole("slider", { name: "Stiffness of phase 2" });
    expect(handle.getAttribute("aria-valuetext")).toBe("25 N·m/rad");
    fireEvent.keyDown(handle, { key: "ArrowUp" });
    expect(last[1]!.stiffness_nm_per_rad).toBe(26);
    for (let i = 0; i < 30; i++) fireEvent.keyDown(handle, { key: "ArrowUp", shiftKey: true });
    expect(last[1]!.stiffness_nm_per_rad).toBe(LIMITS.stiffness_nm_per_rad.max);
    expect(last[0]!.stiffness_nm_per_rad).toBe(100); // the other phase is untouched
  });

  it("moves the phase boundary with the arrow keys", () => {
    let last: Phase[] = [];
    render(<Harness onPhases={(p) => (last = p)} />);
    const edge = screen.getByRole("slider", { name: "Boundary between phase 1 and 2" });
    fireEvent.keyDown(edge, { key: "ArrowLeft", shiftKey: true });
    expect(last[0]!.end_percent).toBe(50);
    expect(last[1]!.start_percent).toBe(50);
  });

  it("ignores input when read-only", () => {
    let calls = 0;
    render(<ScheduleChart phases={paperVariableImpedance()} onChange={() => (calls += 1)} readOnly />);
    fireEvent.keyDown(screen.getByRole("slider", { name: "Damping of phase 1" }), { key: "ArrowUp" });
    expect(calls).toBe(0);
  });
});
