// @vitest-environment node
import { describe, expect, it } from "vitest";
import { fmt } from "./format";

describe("fmt", () => {
  it("shows a value that rounds to zero as 0, never -0", () => {
    expect(fmt(-0.001, "N·m", 2)).toBe("0.00 N·m");
    expect(fmt(-0.04, "°")).toBe("0.0°");
    expect(fmt(-0.06, "°")).toBe("-0.1°");
    expect(fmt(-12.5, "N·m")).toBe("-12.5 N·m");
  });
});
