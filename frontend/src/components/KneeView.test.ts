import { describe, expect, it } from "vitest";
import { embeddedViewUrl, isolatedViewUrl } from "./KneeView";

describe("the 3D view's embedded URL", () => {
  it("names the console's loopback host by its other name, so the view gets its own process", () => {
    expect(isolatedViewUrl("http://127.0.0.1:8010/", "127.0.0.1")).toBe("http://localhost:8010/");
    expect(isolatedViewUrl("http://localhost:8010/", "localhost")).toBe("http://127.0.0.1:8010/");
    expect(isolatedViewUrl("http://viewer.example:8010/", "127.0.0.1")).toBe("http://viewer.example:8010/");
  });

  it("halves the view's resolution only where WebGL is drawn in software", () => {
    const url = "http://viewer.example:8010/";
    expect(embeddedViewUrl(url, false)).toBe(url);
    const soft = new URL(embeddedViewUrl(url, true));
    expect(soft.searchParams.get("fixedDpr")).toBe("0.5");
    expect(soft.host).toBe("viewer.example:8010");
  });
});
