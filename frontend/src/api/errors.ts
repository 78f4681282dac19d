// Turns any failed request into a message a clinician can read, and 422 details into per-field
// messages (keyed "first_name" or "phases.2.stiffness_nm_per_rad").

export class ApiError extends Error {
  readonly status: number;
  readonly fieldErrors: Record<string, string>;
  constructor(status: number, message: string, fieldErrors: Record<string, string> = {}) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.fieldErrors = fieldErrors;
  }
}

interface ValidationItem {
  loc?: unknown[];
  msg?: unknown;
  type?: unknown;
}

/** The validator's messages in a clinician's words (pydantic's wording is for programmers). */
const PLAIN: [RegExp, (m: RegExpMatchArray) => string][] = [
  [/^Field required/, () => "Please fill this in."],
  [/^String should have at least 1 character/, () => "Please fill this in."],
  [/^String should have at least (\d+) characters/, (m) => `Use at least ${m[1]} characters.`],
  [/^String should have at most (\d+) characters?/, (m) => `Use at most ${m[1]} characters.`],
  [/^Input should be a valid date/, () => "Enter a date (day, month and year)."],
  [/^Input should be a valid (number|integer|decimal)/, () => "Enter a number."],
  [/^Input should be a finite number/, () => "Enter a number."],
  [/^Input should be greater than or equal to (\S+)/, (m) => `Must be at least ${m[1]}.`],
  [/^Input should be less than or equal to (\S+)/, (m) => `Must be at most ${m[1]}.`],
  [/^Input should be greater than (\S+)/, (m) => `Must be more than ${m[1]}.`],
  [/^Input should be less than (\S+)/, (m) => `Must be less than ${m[1]}.`],
  [/^Input should be /, () => "Choose one of the offered values."],
  [/^Extra inputs are not permitted/, () => "This value is not expected here."],
];

export function plainMessage(msg: string): string {
  const cleaned = cleanMessage(msg);
  for (const [re, words] of PLAIN) {
    const m = cleaned.match(re);
    if (m) return words(m);
  }
  return sentence(humanize(cleaned));
}

const FRIENDLY: Record<number, string> = {
  400: "The request could not be carried out.",
  401: "Please sign in again.",
  403: "Your account is not allowed to do this.",
  404: "This item does not exist (it may have been removed).",
  409: "This conflicts with the current state; reload and try again.",
  413: "This is too large to send.",
  422: "Some fields need attention.",
  429: "Too many attempts. Please wait a few minutes and try again.",
  501: "This function is not available on this installation yet.",
  503: "The orthosis controller is not reachable right now.",
};

/** Strip pydantic's "Value error, " prefix so messages read as plain sentences. */
function cleanMessage(msg: string): string {
  return msg.replace(/^Value error, /, "").replace(/^Assertion failed, /, "");
}

/** Field names inside a field's own message read as words: "schedule_version_id" → "schedule version id". */
export function humanize(text: string): string {
  return text.replace(/\b([a-z]+(?:_[a-z0-9]+)+)\b/g, (m) => m.replace(/_/g, " "));
}

/** Server details are short lower-case phrases; show them as sentences. */
export function sentence(text: string): string {
  const t = text.trim();
  if (!t) return t;
  const first = t.charAt(0).toUpperCase() + t.slice(1);
  return /[.!?]$/.test(first) ? first : `${first}.`;
}

export function fieldKey(loc: unknown[]): string {
  const parts = loc.filter((p, i) => !(i === 0 && (p === "body" || p === "query" || p === "path")));
  return parts.map(String).join(".");
}

export function toApiError(status: number, body: unknown): ApiError {
  const detail = (body as { detail?: unknown } | null | undefined)?.detail;
  if (status === 422 && Array.isArray(detail)) {
    const fields: Record<string, string> = {};
    for (const item of detail as ValidationItem[]) {
      const key = Array.isArray(item.loc) ? fieldKey(item.loc) : "";
      const msg = typeof item.msg === "string" ? plainMessage(item.msg) : "Check this value.";
      if (!(key in fields)) fields[key] = msg;
    }
    const general = fields[""];
    return new ApiError(status, general ?? FRIENDLY[422] ?? "", fields);
  }
  if (status === 501) return new ApiError(status, FRIENDLY[501]!);
  // A short, sentence-like detail from the server is shown as it is; anything else is replaced.
  if (typeof detail === "string" && detail.length > 0 && detail.length < 240 && !detail.includes("Traceback")) {
    return new ApiError(status, sentence(detail));
  }
  if (status >= 500) return new ApiError(status, FRIENDLY[status] ?? "The server had a problem. Please try again.");
  return new ApiError(status, FRIENDLY[status] ?? `The request failed (HTTP ${status}).`);
}

export function messageOf(err: unknown): string {
  if (err instanceof ApiError) return err.message;
  if (err instanceof TypeError) return "The console cannot reach the Genu server. Check the connection.";
  return "Something went wrong. Please try again.";
}
