/// <reference types="vitest/config" />
import { defineConfig } from "vite";
import react from "@vitejs/plugin-react";

// The backend serves dist/ from the same origin as /api, so the console needs no CORS.
// `npm run dev` proxies /api to a backend on 127.0.0.1:8000.
export default defineConfig({
  plugins: [react()],
  base: "/",
  build: { outDir: "dist", sourcemap: true, chunkSizeWarningLimit: 800 },
  server: {
    host: "127.0.0.1",
    proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true } },
  },
  test: {
    environment: "jsdom",
    include: ["src/**/*.test.ts", "src/**/*.test.tsx"],
    // A guard against a hang, not a time limit: a file's first render took over the default 5 s
    // on a loaded two-core machine. Files without a DOM say `@vitest-environment node`.
    testTimeout: 60_000,
  },
});
