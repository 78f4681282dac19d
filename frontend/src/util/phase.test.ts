import { describe, expect, it } from "vitest";
import { unwrapDeg } from "./phase";

describe("unwrapDeg", () => {
  it("carries a lag on past -180 degrees", () => {
    expect(unwrapDeg([-10, -90, -170, 170, 90, 10])).toEqual([-10, -90, -170, -190, -270, -350]);
  });

  it("leaves a phase without jumps as it is", () => {
    expect(unwrapDeg([0, -45, -90, -135])).toEqual([0, -45, -90, -135]);
  });

  it("unwraps upwards too and skips over a missing value", () => {
    expect(unwrapDeg([170, -170, Number.NaN, -160])).toEqual([170, 190, Number.NaN, -160 + 360]);
  });
});
