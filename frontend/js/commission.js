// Commission page: start a commissioning (a payload label, the verification
// step), follow its steps with their progress (GET /api/commissioning/{id}) and the running
// step's signals live from the /ws/live stream, each step's result as it arrives, the
// verification (the model's prediction against the measured run), "Use this controller",
// the report; the past commissionings, each to open. Coming back to the page (a reload)
// opens the one it showed, or the running one.

import { control, get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import { recordLive } from "./live-recorder.js";
import { analysisText } from "./preflight.js";
import { cell, fillTable, formatGains, formatNumber, formatTime, statusBadge } from "./run-format.js";
import { PLOT_CONFIG, signalLayout, signalTraces } from "./signal-plots.js";

const POLL_MS = 400;
const LISTED = 50;
const LIVE_WINDOW_S = 20;
const LABEL_MAX = 100;
const STEP_LIMITS_DEG = [5, 120];
const COLORS = { measured: "#1f6feb", predicted: "#e16f24" };

/** The procedure's steps (backend STEPS) as the page names them; `rig`: the arm moves. */
const STEPS = [
  { key: "home", title: "Home", rig: true },
  { key: "friction", title: "Friction (current ramps)", rig: true },
  { key: "rigid", title: "Rigid body (Algorithm I)", rig: true },
  { key: "strain", title: "Strain modes (multisine)", rig: true },
  { key: "model", title: "Model assembled and stored", rig: false },
  { key: "design", title: "Controller designed and pre-flighted", rig: false },
  { key: "verification", title: "Verification run", rig: true },
];
const STEP_TITLES = Object.fromEntries(STEPS.map((s) => [s.key, s.title]));

/** Benchmark metrics of the verification (backend benchmark_metrics), as the table shows them. */
const VERIFY_METRICS = [
  ["settle_1deg_s", "settling ±1° [s]"],
  ["settle_ratio_to_optimal", "ratio to the time-optimal move"],
  ["overshoot", "overshoot [%]", 100],
  ["final_error_deg", "final error [°]"],
  ["second_strain_residual_rms_v", "second strain residual [V rms]"],
  ["peak_current_a", "peak current [A]"],
  ["adc_saturated_ticks", "A/D saturated [ticks]"],
];

const byId = (id) => document.getElementById(id);
const message = byId("message");
let followed = null;
let pollTimer = null;
let drawnVerification = null;

function report(error) {
  message.classList.remove("ok");
  message.textContent = error?.message ?? String(error);
  delete message.dataset.commissioning;
}

/** A message; `about`: the commissioning it reports on while running ("started", "cancel
 *  sent"), replaced by how that one ended when it ends. */
function inform(text, about = null) {
  message.classList.add("ok");
  message.textContent = text;
  if (about === null) delete message.dataset.commissioning;
  else message.dataset.commissioning = String(about);
}

/** The running message of `c` replaced once it has ended: "commissioning 3 completed". */
function reportEnd(c) {
  if (c.status === "running" || message.dataset.commissioning !== String(c.id)) return;
  inform(`commissioning ${c.id} ${c.status}${c.status === "completed" ? "" : ` at “${STEP_TITLES[c.step] ?? c.step}”`}`);
  message.classList.toggle("ok", c.status === "completed");
}

/** A refused request in plain words: what was refused and the server's reason. */
function refusal(what, error) {
  if (error?.status === 409) return new Error(`${what} refused: ${error.message}`);
  if (error?.status === 400 || error?.status === 422) {
    return new Error(`${what}: a bad value: ${error.message}`);
  }
  return error;
}

mountHeader(report);
followEstop();

// -- the running step's signals, live ------------------------------------------------------

let recordedStep = null;
const samples = recordLive({
  plot: byId("cm-live-plot"),
  windowS: LIVE_WINDOW_S,
  recording: () => recordedStep !== null,
  shown: () => !byId("cm-live").hidden,
  onState: (state) => {
    byId("cm-live-state").textContent = state;
  },
});

/** Records the stream while a step that drives the arm runs; a new step starts afresh. */
function followSignals(c) {
  const step = STEPS.find((s) => s.key === c.step);
  const recording = c.status === "running" && step?.rig ? c.step : null;
  if (recording !== null && recording !== recordedStep) samples.clear();
  recordedStep = recording;
  const live = byId("cm-live");
  live.hidden = recording === null && samples.length === 0;
  live.querySelector("h2").firstChild.textContent = recording
    ? `${STEP_TITLES[recording]}: its signals, live (last ${LIVE_WINDOW_S} s; stream `
    : `The last step's signals (last ${LIVE_WINDOW_S} s; stream `;
}

// -- the form ---------------------------------------------------------------------------

/** The request typed, or an Error naming the field that is wrong (nothing is sent). */
function request() {
  const labelInput = byId("cm-label");
  const label = labelInput.value.trim();
  if (label === "" || label.length > LABEL_MAX) {
    labelInput.focus();
    throw new Error(`payload label: enter 1 to ${LABEL_MAX} characters${label === "" ? " (the box is empty)" : ""}`);
  }
  const stepInput = byId("cm-step");
  const step = Number(stepInput.value);
  const [low, high] = STEP_LIMITS_DEG;
  if (stepInput.value.trim() === "" || !Number.isFinite(step) || Math.abs(step) < low || Math.abs(step) > high) {
    stepInput.focus();
    throw new Error(`verification step: enter ${low}° ≤ |step| ≤ ${high}° (got “${stepInput.value}”)`);
  }
  return { payload_label: label, verify_step_deg: step };
}

async function start(event) {
  event.preventDefault();
  message.textContent = "";
  let body;
  try {
    body = request();
  } catch (error) {
    report(error);
    return;
  }
  let answer;
  try {
    answer = await control("POST", "/api/commissioning", body);
  } catch (error) {
    throw refusal("Start", error);
  }
  inform(`commissioning ${answer.id} started`, answer.id);
  follow(answer.id);
  await listCommissionings();
}

async function cancel() {
  if (followed === null) return;
  try {
    await control("POST", `/api/commissioning/${followed}/cancel`);
  } catch (error) {
    throw refusal("Cancel", error);
  }
  inform(`commissioning ${followed}: cancel sent`, followed);
  if (pollTimer) clearTimeout(pollTimer);
  await poll();
}

async function useController() {
  if (followed === null) return;
  const id = followed;
  let answer;
  try {
    answer = await control("POST", `/api/commissioning/${id}/use`);
  } catch (error) {
    byId("cm-use-state").classList.remove("ok");
    byId("cm-use-state").textContent = refusal("Use this controller", error).message;
    return;
  }
  const live = answer?.controller ?? {};
  const state = byId("cm-use-state");
  state.classList.add("ok");
  state.textContent = `The live controller is now ${live.type ?? "the designed one"}${
    live.gains ? ` (${formatGains(live.gains)})` : ""
  }, from commissioning ${id}.`;
  state.dataset.used = String(id);
}

// -- following one ----------------------------------------------------------------------

function seconds(s) {
  return s === null || s === undefined ? "–" : `${Number(s).toFixed(1)} s`;
}

/** Each step's state: from results.steps where the procedure recorded it, else from where
 *  the procedure is (before: done, at: running or how it ended, after: to come). */
function stepStates(c) {
  const at = STEPS.findIndex((s) => s.key === c.step);
  return STEPS.map((step, index) => {
    const recorded = c.results?.steps?.[step.key]?.status;
    if (recorded) return recorded;
    if (c.status === "completed") return "completed";
    if (at < 0 || index > at) return c.status === "running" ? "pending" : "not run";
    if (index < at) return "completed";
    return c.status;
  });
}

function showSteps(c) {
  const states = stepStates(c);
  const items = STEPS.map((step, index) => {
    const item = document.createElement("li");
    item.dataset.step = step.key;
    item.dataset.state = states[index];
    item.className = `cm-step ${states[index].replace(" ", "-")}`;
    const rigTime = c.results?.steps?.[step.key]?.rig_time_s;
    item.textContent = step.title;
    const state = document.createElement("span");
    state.className = "cm-step-state";
    state.textContent = `${states[index]}${rigTime ? ` · ${seconds(rigTime)} on the rig` : ""}`;
    item.append(" ", state);
    return item;
  });
  byId("cm-steps").replaceChildren(...items);
}

function show(c) {
  byId("cm-progress-box").hidden = false;
  byId("cm-title").textContent = `commissioning ${c.id} · ${c.payload_label} · step ${formatNumber(c.verify_step_deg)}°`;
  statusBadge(byId("cm-status"), c);
  byId("cm-status").dataset.status = c.status;
  const reason = byId("cm-reason");
  const ended = c.status === "failed" || c.status === "cancelled";
  reason.hidden = !ended;
  reason.textContent = ended
    ? `${c.status === "failed" ? "Failed" : "Cancelled"} at “${STEP_TITLES[c.step] ?? c.step ?? "–"}”: ${
        c.reason ?? "no reason given"
      }. Nothing of it is offered as a model or controller.`
    : "";
  showSteps(c);
  const fraction = c.progress?.fraction ?? (c.status === "completed" ? 1 : 0);
  byId("cm-progress").value = fraction;
  byId("cm-progress").dataset.fraction = fraction;
  const eta = c.progress?.eta_s;
  byId("cm-progress-text").textContent =
    c.status === "running"
      ? `${STEP_TITLES[c.step] ?? c.step ?? "starting"} · ${(100 * fraction).toFixed(0)} % · ${
          eta === null || eta === undefined ? "–" : `${Number(eta).toFixed(0)} s`
        } left`
      : `${c.status}${c.rig_time_s ? ` · ${seconds(c.rig_time_s)} on the rig` : ""}${
          c.ended_at ? ` · ended ${formatTime(c.ended_at)}` : ""
        }`;
  byId("cm-start").disabled = c.status === "running";
  byId("cm-cancel").disabled = c.status !== "running";
  followSignals(c);
  showResults(c);
  showVerification(c);
  showActions(c);
}

async function poll() {
  pollTimer = null;
  if (followed === null) return;
  const c = await get(`/api/commissioning/${followed}`);
  if (c.id !== followed) return; // another was opened meanwhile
  show(c);
  reportEnd(c);
  if (c.status === "running") pollTimer = setTimeout(() => poll().catch(report), POLL_MS);
  else await listCommissionings();
}

function follow(id) {
  if (id !== followed) {
    samples.clear();
    drawnVerification = null;
    byId("cm-use-state").textContent = "";
    delete byId("cm-use-state").dataset.used;
  }
  followed = id;
  const url = new URL(location.href);
  url.searchParams.set("id", id);
  history.replaceState(null, "", url);
  if (pollTimer) clearTimeout(pollTimer);
  poll().catch(report);
}

// -- each step's result -------------------------------------------------------------------

/** A results table: numbers shown to four digits, a missing value as "–". */
function table(head, rows, className = "") {
  const t = document.createElement("table");
  t.className = `data ${className}`;
  const shown = rows.map((values) => values.map((v) => (typeof v === "number" ? formatNumber(v) : (v ?? "–"))));
  return fillTable(t, head, shown);
}

/** The numbers of a result, nested keys joined ("positive breakaway_a"), bookkeeping left out. */
function numberRows(result, skip = new Set(["identification_id", "rig_time_s", "run_id"])) {
  const rows = [];
  const walk = (value, path) => {
    if (typeof value === "number") rows.push([path.join(" ").replaceAll(/_a\b/g, "").replaceAll("_", " "), value]);
    else if (value && typeof value === "object" && !Array.isArray(value)) {
      for (const [key, v] of Object.entries(value)) if (!skip.has(key)) walk(v, [...path, key]);
    }
  };
  walk(result, []);
  return rows;
}

function note(text) {
  const p = document.createElement("p");
  p.className = "hint";
  p.textContent = text;
  return p;
}

function identifiedNote(result) {
  const parts = [];
  if (result?.identification_id) parts.push(`identification ${result.identification_id}`);
  if (result?.rig_time_s) parts.push(`${seconds(result.rig_time_s)} on the rig`);
  return parts.length ? note(parts.join(" · ")) : null;
}

function section(id, content) {
  const box = byId(id);
  box.hidden = content === null;
  if (content !== null) box.querySelector(".cm-body").replaceChildren(...content.filter(Boolean));
}

function modeRows(name, modes) {
  return (modes ?? []).map((m, i) => [`${name} ${i + 1}`, m.frequency_hz, m.damping, m.gain]);
}

function showResults(c) {
  const r = c.results ?? {};
  section(
    "cm-friction",
    r.friction ? [table(["", "[A]"], numberRows(r.friction), "cm-friction-table"), identifiedNote(r.friction)] : null,
  );
  section(
    "cm-rigid",
    r.rigid
      ? [
          table(["parameter", "identified"], ["b1", "a2", "a3"].map((k) => [k, r.rigid[k]]), "cm-rigid-table"),
          r.payload_estimate_g === undefined || r.payload_estimate_g === null
            ? null
            : note(`the thesis payload whose b1 this is: about ${formatNumber(r.payload_estimate_g)} g`),
          identifiedNote(r.rigid),
        ]
      : null,
  );
  section(
    "cm-strain",
    r.strain
      ? [
          table(
            ["mode", "f [Hz]", "ζ", "gain"],
            [...modeRows("base strain", r.strain.base_modes), ...modeRows("second strain", r.strain.second_modes)],
            "cm-modes-table",
          ),
          identifiedNote(r.strain),
        ]
      : null,
  );
  section("cm-controller", r.controller ? controllerView(r) : null);
  byId("cm-results").hidden = !(r.friction || r.rigid || r.strain || r.controller || r.model_id);
}

function controllerView(r) {
  const { type, gains, preflight } = r.controller;
  const what = document.createElement("p");
  what.className = "cm-controller-gains";
  what.textContent = `${String(type).toUpperCase()}: ${formatGains(gains)}`;
  const verdict = document.createElement("p");
  const v = preflight?.verdict ?? "not analysed";
  verdict.className = `cm-preflight badge ${{ stable: "ok", "predicted unstable": "bad" }[v] ?? "warn"}`;
  verdict.dataset.verdict = v;
  const analysis = analysisText(preflight?.analysis);
  verdict.textContent = `pre-flight: ${v}${analysis ? ` · ${analysis}` : ""}${
    preflight?.detail && v !== "stable" ? ` · ${preflight.detail}` : ""
  }`;
  const parts = [what, verdict];
  if (r.model_id) parts.push(note(`designed on the stored model ${r.model_id}`));
  if (r.time_optimal_s) parts.push(note(`time-optimal move on the identified G_R: ${seconds(r.time_optimal_s)}`));
  return parts;
}

// -- the verification -------------------------------------------------------------------

function showVerification(c) {
  const { predicted, measured, agreement } = c.results ?? {};
  const box = byId("cm-verification");
  box.hidden = !(predicted && measured);
  if (box.hidden) return;
  const agree = byId("cm-agreement");
  if (agreement) {
    agree.className = `cm-agreement ${agreement.within_target ? "ok" : "bad"}`;
    agree.dataset.withinTarget = String(agreement.within_target);
    agree.textContent = `Predicted vs measured angle: ${formatNumber(agreement.angle_rms_deg)}° RMS, ${formatNumber(
      agreement.angle_max_deg,
    )}° at most — ${agreement.within_target ? "within" : "outside"} the 2° RMS target.`;
  } else {
    agree.textContent = "";
  }
  const rows = VERIFY_METRICS.map(([key, title, scale = 1]) => [
    title,
    formatNumber(predicted[key], scale),
    formatNumber(measured[key], scale),
  ]);
  fillTable(byId("cm-metrics"), ["metric", "predicted", "measured"], rows);
  if (drawnVerification === c.id || !predicted.signals || !measured.signals) return;
  drawnVerification = c.id;
  const series = (signals) => (channel) =>
    signals[channel] ? { x: signals.t, y: signals[channel] } : null;
  const traces = [
    ...signalTraces(series(measured.signals), { color: COLORS.measured, name: "measured" }),
    ...signalTraces(series(predicted.signals), { color: COLORS.predicted, name: "predicted", dash: "dash" }),
  ];
  const plot = byId("cm-verify-plot");
  Plotly.react(plot, traces, signalLayout({ xTitle: "t from the step [s]", showLegend: true }), PLOT_CONFIG).then(
    () => {
      plot.dataset.drawn = String(c.id);
    },
  );
}

/** Use: a completed one's controller only. The report: of any that ended (a failed or
 *  cancelled one's says what it reached). */
function showActions(c) {
  const done = c.status === "completed";
  byId("cm-actions").hidden = c.status === "running";
  byId("cm-use").hidden = !done;
  byId("cm-use").disabled = !done || !c.results?.controller;
  const link = byId("cm-report");
  link.hidden = c.status === "running";
  link.href = `/api/commissioning/${c.id}/report`;
  link.setAttribute("download", `commissioning-${c.id}.html`);
}

// -- the list ---------------------------------------------------------------------------

async function listCommissionings() {
  const page = await get(`/api/commissioning?limit=${LISTED}`);
  const items = Array.isArray(page) ? page : (page.items ?? []);
  const rows = items.map((c) => {
    const row = document.createElement("tr");
    row.dataset.commissioningId = c.id;
    const idCell = document.createElement("td");
    const link = document.createElement("a");
    link.href = `?id=${c.id}`;
    link.textContent = c.id;
    link.addEventListener("click", (e) => {
      e.preventDefault();
      follow(c.id);
    });
    idCell.append(link);
    const statusCell = document.createElement("td");
    const badge = document.createElement("span");
    statusBadge(badge, c);
    statusCell.append(badge);
    if (c.reason && c.status !== "completed") {
      const why = document.createElement("span");
      why.className = "cm-row-reason";
      why.textContent = c.reason;
      statusCell.append(" ", why);
    }
    row.append(
      idCell,
      cell(c.payload_label),
      cell(formatNumber(c.verify_step_deg), "number"),
      statusCell,
      cell(c.rig_time_s === null || c.rig_time_s === undefined ? "–" : Number(c.rig_time_s).toFixed(1), "number"),
      cell(formatTime(c.created_at)),
    );
    return row;
  });
  byId("cm-table").tBodies[0].replaceChildren(...rows);
  document.body.dataset.listed = String(items.length);
  return items;
}

byId("commission-form").addEventListener("submit", (e) => start(e).catch(report));
byId("cm-cancel").addEventListener("click", () => cancel().catch(report));
byId("cm-use").addEventListener("click", () => useController().catch(report));

listCommissionings()
  .then((items) => {
    const asked = new URLSearchParams(location.search).get("id");
    const running = items.find((c) => c.status === "running");
    if (asked) follow(Number(asked));
    else if (running) follow(running.id);
  })
  .catch(report);

