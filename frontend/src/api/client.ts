// The typed API client: paths and bodies come from the generated schema (npm run gen:api).
import createClient, { type Middleware } from "openapi-fetch";
import type { paths } from "./schema";
import { ApiError, toApiError } from "./errors";

let csrfToken = "";
export function setCsrfToken(token: string): void {
  csrfToken = token;
}

let onUnauthorized: () => void = () => {};
export function setUnauthorizedHandler(handler: () => void): void {
  onUnauthorized = handler;
}

const SAFE_METHODS = new Set(["GET", "HEAD", "OPTIONS"]);

const csrf: Middleware = {
  onRequest({ request }) {
    if (!SAFE_METHODS.has(request.method) && csrfToken) request.headers.set("X-Genu-CSRF", csrfToken);
    return request;
  },
  onResponse({ response, request }) {
    if (response.status === 401 && !request.url.endsWith("/api/auth/login") && !request.url.endsWith("/api/auth/me")) {
      onUnauthorized();
    }
    return response;
  },
};

export const api = createClient<paths>({ baseUrl: window.location.origin, credentials: "same-origin" });
api.use(csrf);

interface FetchResult<T> {
  data?: T;
  error?: unknown;
  response: Response;
}

/** Await an openapi-fetch call and return its data, or throw an ApiError with a friendly message. */
export async function call<T>(pending: Promise<FetchResult<T>>): Promise<T> {
  const { data, error, response } = await pending;
  if (!response.ok) throw toApiError(response.status, error);
  if (data === undefined) throw new ApiError(response.status, "The server sent an empty answer.");
  return data;
}

/** As `call`, for endpoints whose schema has no response model: the caller names the shape. */
export async function callAs<T>(pending: Promise<FetchResult<unknown>>): Promise<T> {
  return (await call(pending)) as T;
}
