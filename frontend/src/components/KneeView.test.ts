import { describe, expect, it } from "vitest";
import { LIVE_VIEW_HIDDEN_KEY, embeddedViewUrl, liveViewHidden, rememberLiveViewHidden, webGlDrawingOf } from "./KneeView";

describe("the 3D view's embedded URL", () => {
  it("halves the view's resolution only where WebGL is drawn in software", () => {
    const url = "http://viewer.example:8010/";
    expect(embeddedViewUrl(url, false)).toBe(url);
    const soft = new URL(embeddedViewUrl(url, true));
    expect(soft.searchParams.get("fixedDpr")).toBe("0.5");
    expect(soft.host).toBe("viewer.example:8010");
  });

  it("keeps a view on the console's origin a path on it", () => {
    expect(embeddedViewUrl("/viser/live/", false)).toBe("/viser/live/");
    expect(embeddedViewUrl("/viser/live/", true)).toBe("/viser/live/?fixedDpr=0.5");
  });
});

function memoryStore() {
  const m = new Map<string, string>();
  return {
    getItem: (k: string) => m.get(k) ?? null,
    setItem: (k: string, v: string) => void m.set(k, v),
    removeItem: (k: string) => void m.delete(k),
    map: m,
  };
}

describe("the live 3D view's hidden preference", () => {
  it("is shown until hidden, and remembers both choices", () => {
    const store = memoryStore();
    expect(liveViewHidden(store)).toBe(false);
    rememberLiveViewHidden(true, store);
    expect(store.map.get(LIVE_VIEW_HIDDEN_KEY)).toBe("1");
    expect(liveViewHidden(store)).toBe(true);
    rememberLiveViewHidden(false, store);
    expect(store.map.has(LIVE_VIEW_HIDDEN_KEY)).toBe(false);
    expect(liveViewHidden(store)).toBe(false);
  });

  it("is shown when the browser refuses its storage", () => {
    const refusing = {
      getItem: () => {
        throw new Error("denied");
      },
      setItem: () => {
        throw new Error("denied");
      },
      removeItem: () => {
        throw new Error("denied");
      },
    };
    expect(liveViewHidden(refusing)).toBe(false);
    expect(() => rememberLiveViewHidden(true, refusing)).not.toThrow();
    expect(liveViewHidden(null)).toBe(false);
  });
});

/** A WebGL context as far as the probe asks it: its renderer's name, with or without the debug extension. */
function contextNaming(renderer: string, debugInfo: boolean): WebGLRenderingContext {
  const UNMASKED = 0x9246;
  const RENDERER = 0x1f01;
  return {
    RENDERER,
    getExtension: (name: string) => (debugInfo && name === "WEBGL_debug_renderer_info" ? { UNMASKED_RENDERER_WEBGL: UNMASKED } : null),
    getParameter: (p: number) => (p === (debugInfo ? UNMASKED : RENDERER) ? renderer : "wrong parameter"),
  } as unknown as WebGLRenderingContext;
}

describe("how the browser draws the 3D view", () => {
  it("tells a graphics processor, a CPU rasteriser and no WebGL apart", () => {
    expect(webGlDrawingOf(null)).toBe("none");
    expect(webGlDrawingOf(contextNaming("ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero)))", true))).toBe("software");
    expect(webGlDrawingOf(contextNaming("llvmpipe (LLVM 15.0.6, 256 bits)", false))).toBe("software");
    expect(webGlDrawingOf(contextNaming("ANGLE (Intel, Mesa Intel(R) UHD Graphics 620)", true))).toBe("gpu");
  });
});
