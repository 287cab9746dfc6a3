// The pre-flight analysis of a controller (backend/app/API.md): its verdict in words, and
// the confirmation asked before a request refused as "predicted unstable" is sent again
// with `force: true`. Also the one way the pages other than Live (Design's LQR,
// Benchmark's rows) apply a controller: its pre-flight shown, then PUT /api/controller.

import { control, operatorToken, post } from "./api.js";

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
    const detail = token
      ? "the operator token was refused: enter it again (top right) to see the verdict"
      : "enter the operator token (top right) to see the verdict";
    return { analysis: null, verdict: "not analysable", detail };
  }
  if (!response.ok) {
    const detail = typeof payload?.detail === "string" ? payload.detail : `HTTP ${response.status}`;
    return { analysis: null, verdict: "not analysable", detail };
  }
  return payload;
}

/** A pre-flight result in one line, naming the plant it was judged on (the API's
 *  `model`: "pre-flight on thesis:380: stable · GM 3.81 · PM 23.4°"; `livePlant`: "on the
 *  live plant (thesis:380)", where a page also shows another model's analysis). */
export function verdictText(result, livePlant = false) {
  const plant = livePlant ? `the live plant (${result.model})` : result.model;
  const where = result.model ? ` on ${plant}` : "";
  const analysis = analysisText(result.analysis);
  const detail = (result.detail ?? "").replace(/\.?\s*Send "force".*$/s, "");
  return analysis
    ? `pre-flight${where}: ${result.verdict} · ${analysis}`
    : `pre-flight${where}: ${detail || result.verdict}`;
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

// -- applying a controller from the Design and Benchmark pages ---------------------------

const precise = (value, digits) =>
  value === null || value === undefined ? "∞" : Number(value).toPrecision(digits);

/** Gain and phase margin and the unstable modes of an analysis (the pre-flight's or the
 *  margins route's), in one line. */
export function describeAnalysis(a) {
  const parts = [
    `gain margin ${precise(a.gain_margin, 3)}`,
    `phase margin ${precise(a.phase_margin_deg, 3)}°`,
  ];
  const modes = a.unstable_modes ?? [];
  if (modes.length) {
    parts.push(
      `unstable modes ${modes.map((m) => `${m.frequency_hz.toFixed(1)} Hz (ζ ${m.damping.toFixed(3)})`).join(", ")}`,
    );
  }
  return parts.join(", ");
}

/** The server's pre-flight of `spec` on the plant the loop runs (POST
 *  /api/controller/preflight, which changes nothing), shown in the `badge`: what applying
 *  it will be told. Resolves to `{analysis, verdict, detail}`. */
export async function showPreflight(badge, spec) {
  const result = await post("/api/controller/preflight", spec);
  badge.className = `badge ${{ stable: "ok", "predicted unstable": "bad" }[result.verdict] ?? "warn"}`;
  badge.textContent = verdictText(result, true);
  badge.hidden = false;
  return result;
}

/** PUT `spec` as the live controller under the page's lease (`force`: already confirmed).
 *  A 409 "predicted unstable" is shown (`show(refusal)`) with its analysis and sent again
 *  with `"force": true` only if the operator confirms. Resolves to `{state, forced}` (the
 *  controller applied), or `{state: null, refusal}` (nothing changed). */
export async function applyController(spec, { force = false, show = () => {} } = {}) {
  try {
    const state = await control("PUT", "/api/controller", force ? { ...spec, force } : spec);
    return { state, forced: force };
  } catch (error) {
    if (!isPredictedUnstable(error)) throw error;
    const analysis = error.body?.analysis;
    const refusal = `${error.message}${analysis ? ` (${describeAnalysis(analysis)})` : ""}`;
    show(refusal);
    if (!confirm(`The server refused: ${refusal}.\nApply it anyway (force)?`)) {
      return { state: null, refusal };
    }
    const state = await control("PUT", "/api/controller", { ...spec, force: true });
    return { state, forced: true };
  }
}
