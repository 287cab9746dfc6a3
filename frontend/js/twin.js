// The digital twin's state in words: which signals left the model's prediction,
// the residuals. From the status's `twin` ({model, residual_rms, mismatch, reason}) on the
// live page, and from a stored run's `twin` ({model, mismatch, events, residual_rms_max}) on
// the comparison page. A mismatch is a notice, never a trip.

import { formatNumber } from "./run-format.js";

export const TWIN_SIGNALS = ["angle", "base_strain", "second_strain"];
const DEG_PER_RAD = 180 / Math.PI;

export const signalTitle = (signal) => signal.replace("_", " ");

/** The signals a mismatch names: its own list where it carries one, else those its reason
 *  names (the twin's reason starts with each signal's name). */
export function mismatchedSignals(twin) {
  const listed = twin?.signals ?? twin?.mismatched_signals;
  if (Array.isArray(listed) && listed.length > 0) return listed;
  const reason = twin?.reason ?? "";
  return TWIN_SIGNALS.filter((signal) => new RegExp(`\\b${signal}\\b`).test(reason));
}

/** One residual in its display unit: the angle in degrees, strains in volts. */
function residual(signal, value) {
  if (value === null || value === undefined) return "–";
  const shown = (v) => Number(v).toPrecision(2);
  return signal === "angle" ? `${shown(value * DEG_PER_RAD)}°` : `${shown(value)} V`;
}

/** "angle 0.01°, base strain 0.002 V, …": a twin's residual RMS per signal. */
export function residualText(residuals) {
  return TWIN_SIGNALS.filter((signal) => residuals && signal in residuals)
    .map((signal) => `${signalTitle(signal)} ${residual(signal, residuals[signal])}`)
    .join(", ");
}

/** The live notice: which signals no longer follow the model, and why. */
export function mismatchText(twin) {
  const signals = mismatchedSignals(twin).map(signalTitle);
  const named = signals.length ? signals.join(", ") : "the measured signals";
  const follow = signals.length === 1 ? "follows" : "follow";
  return `Twin mismatch: ${named} no longer ${follow} the model ${twin.model}${
    twin.reason ? ` (${twin.reason})` : ""
  }. A notice only: the loop runs on.`;
}

/** A stored run's twin in a table cell: whether it mismatched, when and on what. */
export function runTwinText(twin) {
  if (!twin) return "–";
  const mismatches = (twin.events ?? []).filter((e) => !e.match && e.signals);
  if (!twin.mismatch && mismatches.length === 0) return `matched ${twin.model}`;
  const first = mismatches[0];
  const signals = (first?.signals ?? []).map(signalTitle).join(", ");
  const when = first?.t === undefined ? "" : ` at ${formatNumber(first.t)} s`;
  return `mismatch${when}${signals ? `: ${signals}` : ""} (${twin.model})`;
}
