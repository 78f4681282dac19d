import { describe, expect, it } from "vitest";
import { calibrationView } from "./DeviceScreen";

describe("calibrationView", () => {
  it("reads the controller's calibration status", () => {
    const v = calibrationView({ procedure: "backlash", state: "running", progress: 0.45, message: "turning back", fixture: "" });
    expect(v).toEqual({ procedure: "backlash", state: "running", progress: 0.45, message: "turning back", fixture: "" });
  });

  it("keeps the progress within 0..1 and refuses non-numbers", () => {
    expect(calibrationView({ progress: 1.7 }).progress).toBe(1);
    expect(calibrationView({ progress: -0.2 }).progress).toBe(0);
    expect(calibrationView({ progress: "half" }).progress).toBe(0);
    expect(calibrationView({ progress: Number.NaN }).progress).toBe(0);
  });

  it("is idle when the controller says nothing", () => {
    expect(calibrationView(undefined)).toEqual({ procedure: "", state: "idle", progress: 0, message: "", fixture: "" });
  });
});
