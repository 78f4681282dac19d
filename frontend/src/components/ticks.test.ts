import { describe, expect, it } from "vitest";
import { atLeastSpan, tickDecimals, tickLabels } from "./ticks";

describe("tick labels", () => {
  it("never repeats a label on a narrow range", () => {
    const splits = [0.0005, 0.001, 0.0015, 0.002, 0.0025];
    const labels = tickLabels(splits, 0.0005);
    expect(new Set(labels).size).toBe(splits.length);
    expect(labels).toEqual(["0.0005", "0.0010", "0.0015", "0.0020", "0.0025"]);
  });

  it("uses the decimals the spacing needs and no more", () => {
    expect(tickDecimals(5)).toBe(0);
    expect(tickDecimals(0.5)).toBe(1);
    expect(tickDecimals(0.25)).toBe(2);
    expect(tickLabels([-2, 0, 2, 4], 2)).toEqual(["-2", "0", "2", "4"]);
    expect(tickLabels([-0.5, 0, 0.5], 0.5)).toEqual(["-0.5", "0.0", "0.5"]);
  });

  it("keeps a minimum span centred on the data", () => {
    expect(atLeastSpan(0.001, 0.003, 2)).toEqual([-0.998, 1.002]);
    expect(atLeastSpan(-5, 5, 2)).toEqual([-5, 5]);
    expect(atLeastSpan(null, null, 2)).toEqual([-1, 1]);
    expect(atLeastSpan(Infinity, -Infinity, 2)).toEqual([-1, 1]);
    expect(atLeastSpan(Number.NaN, 4, 2)).toEqual([3, 5]);
  });
});
