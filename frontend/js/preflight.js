// The pre-flight analysis of a controller (backend/app/API.md): its verdict in words, and
// the confirmation asked before a request refused as "predicted unstable" is sent again
// with `force: true`.

import { operatorToken } from "./api.js";

const fixed = (value, digits = 2) =>
  value === null || value === undefined ? "∞" : Number(value).toFixed(digits);

/** The analysis in one line: margins and the unstable modes. */
export function analysisText(analysis) {
  if (!analysis) return "";
  const parts = [
    `GM ${fixed(analysis.gain_margin)}`,
    `PM ${fixed(analysis.phase_margin_deg, 1)}°`,
  ];
  const modes = analysis.unstable_modes ?? [];
  if (modes.length > 0) {
    const listed = modes
      .map((mode) => `${fixed(mode.frequency_hz)} Hz (ζ ${fixed(mode.damping, 3)})`)
      .join(", ");
    parts.push(`unstable modes: ${listed}`);
  }
  return parts.join(" · ");
}

/** POST /api/controller/preflight: `{analysis, verdict, detail}`; changes nothing, so it
 *  never asks for the token (a viewer without one sees why there is no verdict). */
export async function preflight(body) {
  const headers = { Accept: "application/json", "Content-Type": "application/json" };
  const token = operatorToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  const response = await fetch("/api/controller/preflight", {
    method: "POST",
    headers,
    body: JSON.stringify(body),
  });
  const payload = await response.json().catch(() => null);
  if (response.status === 401) {
    return { analysis: null, verdict: "not analysable", detail: "the verdict needs the operator token" };
  }
  if (!response.ok) {
    const detail = typeof payload?.detail === "string" ? payload.detail : `HTTP ${response.status}`;
    return { analysis: null, verdict: "not analysable", detail };
  }
  return payload;
}

export function isPredictedUnstable(error) {
  return error?.status === 409 && String(error.message).startsWith("predicted unstable");
}

/** Shows the refusal with its analysis; resolves to whether the operator forces it. */
function confirmForce(what, error) {
  const dialog = document.getElementById("force-dialog");
  const refusal = error.message.replace(/\s*Send "force".*$/s, "");
  dialog.querySelector(".force-what").textContent = `${what}: ${refusal}`;
  dialog.querySelector(".force-analysis").textContent = analysisText(error.body?.analysis);
  return new Promise((resolve) => {
    dialog.addEventListener("close", () => resolve(dialog.returnValue === "force"), {
      once: true,
    });
    dialog.returnValue = "";
    dialog.showModal();
  });
}

/** `send(force)` once unforced; when refused as predicted unstable, asks and sends it again
 *  with force if the operator confirms. Resolves to the response, or null if cancelled. */
export async function sendConfirmingForce(what, send) {
  try {
    return await send(false);
  } catch (error) {
    if (!isPredictedUnstable(error)) throw error;
    if (!(await confirmForce(what, error))) return null;
    return send(true);
  }
}
