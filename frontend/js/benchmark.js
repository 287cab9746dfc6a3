// Benchmark page: every controller on the full nonlinear model with noise per
// payload and step, as a job of the process pool (POST /api/benchmark); the table of its
// rows with the time-optimal limit of each payload and step, the step responses of each
// payload overlaid, and "Use this controller": the row's controller with its gains applied
// to the live loop the way the Design page applies an LQR (pre-flight shown, a refusal
// changes nothing unless the operator forces it). With draws > 0 the job also runs the
// Monte Carlo robustness study (one controller over draws of model
// uncertainty per payload): a table of the share of draws meeting the targets.

import { ApiError, get, post } from "./api.js";
import { PLOT_CONFIG } from "./freq.js";
import { followEstop, mountHeader } from "./header.js";
import { waitForJob } from "./job-progress.js";
import { applyController, showPreflight } from "./preflight.js";

const PAYLOADS = [0, 75, 150, 380];
const COLORS = ["#1f6feb", "#cf222e", "#1a7f37", "#8250df", "#bf8700", "#0598bc", "#e16f24", "#57606a"];
const DASHES = ["solid", "dash", "dot", "dashdot"];
/** The benchmark's targets (100° step, one configuration on all four payloads). */
const TARGET = { ratio: 1.34, overshoot: 0.05, finalErrorDeg: 0.5, peakA: 5.0, gainMargin: 2, phaseMarginDeg: 40 };
/** The robustness study's per_target keys (backend TARGETS) as column heads and their meaning. */
const TARGET_LABELS = {
  settle: ["settle", "settles within ±1° in at most 1.34 × the time-optimal move"],
  overshoot: ["overshoot", "overshoot ≤ 5 %"],
  final_error: ["final error", "|final error| ≤ 0.5°"],
  peak_current: ["peak", "peak current ≤ 5 A"],
  adc_saturation: ["A/D", "no A/D saturation of either strain channel"],
  residual_vibration: ["residual", "second-strain residual RMS ≤ 1/3 of PIDP's at 0 g"],
  linear_margins: ["margins", "stable on the drawn linear model with GM ≥ 2 and PM ≥ 40°"],
};
/** The default controller of the robustness study (the one chosen for the rig), if registered. */
const ROBUST_DEFAULT = "scheduled";

const byId = (id) => document.getElementById(id);
const message = byId("message");
let controllerNames = [];
/** The live controller as GET /api/controller gives it (its rows are marked). */
let live = null;

function report(error) {
  message.classList.remove("ok");
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

const fixed = (v, digits = 2) => (v === null || v === undefined ? "–" : Number(v).toFixed(digits));
const precise = (v, digits = 3) => (v === null || v === undefined ? "–" : Number(v).toPrecision(digits));

/** The value of `table` under the key that is the number `x` ("100" or "100.0" for 100). */
function atNumber(table, x) {
  const key = Object.keys(table ?? {}).find((k) => Number(k) === Number(x));
  return key === undefined ? undefined : table[key];
}

// -- the form --------------------------------------------------------------------------

function checkbox(name, value, label, checked = true) {
  const wrap = document.createElement("label");
  const input = document.createElement("input");
  input.type = "checkbox";
  input.name = name;
  input.value = value;
  input.checked = checked;
  wrap.append(input, ` ${label}`);
  return wrap;
}

function fillForm(catalogue) {
  byId("bench-payloads").append(...PAYLOADS.map((p) => checkbox("payload", p, `${p}`)));
  controllerNames = catalogue.map((c) => c.type);
  byId("bench-controllers").append(...controllerNames.map((name) => checkbox("controller", name, name)));
  const select = byId("robust-controller");
  select.append(...controllerNames.map((name) => new Option(name, name)));
  select.value = controllerNames.includes(ROBUST_DEFAULT) ? ROBUST_DEFAULT : controllerNames[0];
}

function checked(name) {
  return [...document.querySelectorAll(`input[name=${name}]:checked`)].map((i) => i.value);
}

function benchmarkRequest() {
  const steps = byId("bench-steps")
    .value.split(/[,\s]+/)
    .filter((s) => s !== "")
    .map(Number);
  const controllers = checked("controller");
  const request = {
    payloads: checked("payload").map(Number),
    steps_deg: steps,
    seeds: Number(byId("bench-seeds").value),
    duration_s: Number(byId("bench-duration").value),
    // All of them: null, so that the server's registry decides (new controllers included).
    controllers: controllers.length === controllerNames.length ? null : controllers,
  };
  const draws = Number(byId("robust-draws").value || 0);
  // Draws 0: no study; anything else goes to the server, which names a bad value.
  if (draws !== 0) request.robustness = { controller: byId("robust-controller").value, draws };
  return request;
}

/** The form as a request left it (the newest benchmark's, on opening the page). */
function showRequest(request) {
  if (!request) return;
  for (const input of document.querySelectorAll("input[name=payload]")) {
    input.checked = request.payloads.includes(Number(input.value));
  }
  for (const input of document.querySelectorAll("input[name=controller]")) {
    input.checked = request.controllers.includes(input.value);
  }
  byId("bench-steps").value = request.steps_deg.join(", ");
  byId("bench-seeds").value = request.seeds;
  byId("bench-duration").value = request.duration_s;
  byId("robust-draws").value = request.robustness?.draws ?? 0;
  if (request.robustness) byId("robust-controller").value = request.robustness.controller;
}

async function runBenchmark(event) {
  event.preventDefault();
  const progress = byId("bench-progress");
  const state = byId("bench-state");
  byId("bench-start").disabled = true;
  progress.hidden = false;
  progress.value = 0;
  document.body.dataset.benchmark = "running";
  try {
    const request = benchmarkRequest();
    const job = await post("/api/benchmark", request);
    state.textContent = "started";
    message.textContent = "";
    const done = await waitForJob(job.id, progress, state);
    if (done.status !== "completed") throw new Error(`the benchmark ${done.status}: ${done.error}`);
    showResult(done.result, `${done.id}, computed in ${done.progress.elapsed_s.toFixed(1)} s`);
  } catch (error) {
    document.body.dataset.benchmark = "failed";
    throw error;
  } finally {
    byId("bench-start").disabled = false;
  }
}

// -- the result ------------------------------------------------------------------------

function showResult(result, source) {
  const seeds = result.rows[0]?.seeds;
  byId("bench-source").textContent = seeds ? `${source}; each row the mean over ${seeds} noise seeds` : source;
  showTable(result);
  showRobustness(result.robustness);
  showResponses(result);
  document.body.dataset.benchmark = "shown";
}

function cell(text, { number = false, miss = false, title = "" } = {}) {
  const td = document.createElement("td");
  td.textContent = text;
  if (number) td.className = "number";
  if (miss) td.classList.add("miss");
  if (title) td.title = title;
  return td;
}

function optimalRow(payload, step, seconds) {
  const tr = document.createElement("tr");
  tr.className = "optimal group-start";
  tr.append(
    cell("time-optimal (limit)", { title: "bang-bang move of G_R under |u| ≤ 5 A" }),
    cell(String(payload), { number: true }),
    cell(String(step), { number: true }),
    cell(fixed(seconds, 3), { number: true }),
    cell("1.00", { number: true }),
  );
  for (let i = 0; i < 9; i += 1) tr.append(cell(""));
  return tr;
}

/** A margin: null is infinite on a stable loop, not analysable where there is no linear form. */
function margin(row, value, digits) {
  if (value !== null && value !== undefined) return fixed(value, digits);
  return row.stable_linear === null || row.stable_linear === undefined ? "–" : "∞";
}

function rowCells(row) {
  const ratio = row.settle_ratio_to_optimal;
  return [
    cell(row.controller),
    cell(String(row.payload_g), { number: true }),
    cell(String(row.step_deg), { number: true }),
    cell(row.settle_1deg_s === null ? "never" : fixed(row.settle_1deg_s, 3), {
      number: true,
      miss: row.settle_1deg_s === null,
    }),
    cell(fixed(ratio, 2), { number: true, miss: ratio === null || ratio > TARGET.ratio }),
    cell(fixed(100 * row.overshoot, 1), { number: true, miss: row.overshoot > TARGET.overshoot }),
    cell(fixed(row.final_error_deg, 2), {
      number: true,
      miss: Math.abs(row.final_error_deg) > TARGET.finalErrorDeg,
    }),
    cell(precise(row.second_strain_residual_rms_v, 3), { number: true }),
    cell(fixed(row.peak_current_a, 2), { number: true, miss: row.peak_current_a > TARGET.peakA + 1e-9 }),
    cell(String(row.adc_saturated_ticks), { number: true, miss: row.adc_saturated_ticks > 0 }),
    cell(row.stable_linear === null ? "n/a" : row.stable_linear ? "yes" : "NO", {
      miss: row.stable_linear !== true,
      title: row.stable_linear === null ? "no linear form (a switching law)" : "",
    }),
    cell(margin(row, row.gain_margin, 2), { number: true, miss: row.gain_margin !== null && row.gain_margin < TARGET.gainMargin }),
    cell(margin(row, row.phase_margin_deg, 1), {
      number: true,
      miss: row.phase_margin_deg !== null && row.phase_margin_deg < TARGET.phaseMarginDeg,
    }),
  ];
}

function showTable(result) {
  const rows = [...result.rows].sort(
    (a, b) => a.payload_g - b.payload_g || a.step_deg - b.step_deg,
  );
  const body = [];
  let group = null;
  for (const row of rows) {
    const key = `${row.payload_g}/${row.step_deg}`;
    if (key !== group) {
      group = key;
      const seconds = atNumber(atNumber(result.time_optimal_s, row.payload_g), row.step_deg);
      body.push(optimalRow(row.payload_g, row.step_deg, seconds));
    }
    const tr = document.createElement("tr");
    tr.dataset.controller = row.controller;
    tr.dataset.payload = row.payload_g;
    tr.dataset.step = row.step_deg;
    const use = document.createElement("button");
    use.type = "button";
    use.className = "use-controller";
    use.textContent = "Use this controller";
    use.title = `${row.controller} with ${gainsText(row.gains)}`;
    use.addEventListener("click", () => useController(row, use).catch(applyFailed));
    const action = document.createElement("td");
    action.append(use);
    tr.append(...rowCells(row), action);
    body.push(tr);
  }
  byId("bench-table").tBodies[0].replaceChildren(...body);
  showLive();
}

const percent = (share) => `${(100 * share).toFixed(0)} %`;

function headCell(text, { number = false, title = "" } = {}) {
  const th = document.createElement("th");
  th.textContent = text;
  if (number) th.className = "number";
  if (title) th.title = title;
  return th;
}

/** The robustness study, when the result has one: per payload the share of
 *  draws meeting every target, then each target's share (red below 100 %). */
function showRobustness(study) {
  const panel = byId("robust-panel");
  panel.hidden = !study;
  if (!study) return;
  const payloads = Object.keys(study.payloads).sort((a, b) => Number(a) - Number(b));
  const targets = Object.keys(study.payloads[payloads[0]]?.per_target ?? {});
  byId("robust-source").textContent =
    `${study.controller} over ${study.draws} draw${study.draws === 1 ? "" : "s"} of model uncertainty` +
    ` per payload: ${study.step_deg}° steps of ${study.duration_s} s, draws of seed ${study.seed}`;
  const table = byId("robust-table");
  table.tHead.rows[0].replaceChildren(
    headCell("payload [g]", { number: true }),
    headCell("every target", { number: true, title: "share of the draws meeting all of the targets" }),
    ...targets.map((t) => {
      const [label, title] = TARGET_LABELS[t] ?? [t.replaceAll("_", " "), t];
      const th = headCell(label, { number: true, title });
      th.dataset.target = t;
      return th;
    }),
  );
  table.tBodies[0].replaceChildren(
    ...payloads.map((payload) => {
      const share = study.payloads[payload];
      const tr = document.createElement("tr");
      tr.dataset.payload = payload;
      const all = cell(percent(share.share_meeting_targets), {
        number: true,
        miss: share.share_meeting_targets < 1,
      });
      all.classList.add("all");
      tr.append(
        cell(payload, { number: true }),
        all,
        ...targets.map((t) => cell(percent(share.per_target[t]), { number: true, miss: share.per_target[t] < 1 })),
      );
      return tr;
    }),
  );
}

function showResponses(result) {
  const box = byId("response-plots");
  box.replaceChildren();
  const responses = result.responses ?? {};
  const payloads = [...new Set(result.rows.map((r) => r.payload_g))].sort((a, b) => a - b);
  const colourOf = (name) => COLORS[Math.max(controllerNames.indexOf(name), 0) % COLORS.length];
  // Every panel in the grid first: each plot then takes its column's width.
  const plots = payloads.map((payload) => {
    const panel = document.createElement("div");
    panel.className = "panel";
    const plot = document.createElement("div");
    plot.className = "response-plot";
    plot.id = `response-${payload}`;
    panel.append(plot);
    box.append(panel);
    return plot;
  });
  payloads.forEach((payload, index) => {
    const plot = plots[index];
    const byStep = atNumber(responses, payload) ?? {};
    const steps = Object.keys(byStep).map(Number).sort((a, b) => a - b);
    const traces = [];
    steps.forEach((step, i) => {
      const dash = DASHES[i % DASHES.length];
      for (const [name, r] of Object.entries(atNumber(byStep, step))) {
        traces.push({
          x: r.t,
          y: r.angle_deg,
          name,
          legendgroup: name,
          showlegend: i === 0,
          mode: "lines",
          line: { color: colourOf(name), dash, width: 1.5 },
          hovertemplate: `${name}, ${step}°<br>t %{x:.3f} s<br>%{y:.2f}°<extra></extra>`,
        });
      }
      const limit = atNumber(atNumber(result.time_optimal_s, payload), step);
      if (limit !== undefined) {
        // The physical limit: where the time-optimal move arrives, up to the step.
        traces.push({
          x: [limit, limit],
          y: [0, step],
          name: `limit ${step}°: ${limit.toFixed(2)} s`,
          mode: "lines",
          line: { color: "#57606a", dash: "dot", width: 1.5 },
          hovertemplate: `time-optimal ${step}°: %{x:.3f} s<extra></extra>`,
        });
      }
    });
    const dashes = steps.map((step, i) => `${DASHES[i % DASHES.length]} ${step}°`).join(", ");
    Plotly.newPlot(
      plot,
      traces,
      {
        title: { text: `${payload} g: step responses (${dashes})`, font: { size: 14 } },
        margin: { l: 56, r: 16, t: 36, b: 44 },
        xaxis: { title: { text: "t [s]" } },
        yaxis: { title: { text: "angle [°]" } },
        legend: { font: { size: 11 } },
      },
      PLOT_CONFIG,
    );
  });
}

// -- Use this controller ---------------------------------------------------------------

function gainsText(gains) {
  return Object.entries(gains ?? {})
    .map(([k, v]) => `${k} ${Array.isArray(v) ? `[${v.map((x) => precise(x, 3)).join(", ")}]` : typeof v === "number" ? precise(v, 4) : v}`)
    .join(", ");
}

function showLive(controller = live) {
  live = controller;
  byId("live-controller").textContent = controller
    ? `${controller.type.toUpperCase()}: ${gainsText(controller.gains)}`
    : "none selected";
  for (const tr of byId("bench-table").tBodies[0].rows) {
    tr.classList.toggle("live", tr.dataset.controller === controller?.type);
  }
}

function showApplyState(text, ok = false) {
  const state = byId("apply-state");
  state.classList.toggle("ok", ok);
  state.textContent = text;
}

function applyFailed(error) {
  showApplyState(`not applied: ${error?.message ?? error}`);
  document.body.dataset.apply = "failed";
  for (const button of document.querySelectorAll("button.use-controller")) button.disabled = false;
}

/** The row's controller with its gains as the live one: its pre-flight verdict shown,
 *  then PUT /api/controller (a refusal shown, forced only when the operator confirms). */
async function useController(row, button) {
  const spec = row.use;
  const what = `${row.controller} (benchmarked on ${row.payload_g} g, ${row.step_deg}°)`;
  for (const b of document.querySelectorAll("button.use-controller")) b.disabled = true;
  document.body.dataset.apply = "checking";
  showApplyState(`pre-flight of ${what}…`, true);
  await showPreflight(byId("apply-preflight"), spec);
  const applied = await applyController(spec, { show: showApplyState });
  for (const b of document.querySelectorAll("button.use-controller")) b.disabled = false;
  if (applied.state === null) {
    showApplyState(`not applied: ${applied.refusal}`);
    document.body.dataset.apply = "refused";
    return;
  }
  showApplyState(`${what} applied${applied.forced ? " (forced)" : ""}`, true);
  showLive(applied.state);
  button.focus();
  document.body.dataset.apply = "applied";
}

// -- start -----------------------------------------------------------------------------

async function start() {
  fillForm(await get("/api/controllers"));
  showLive(await get("/api/controller"));
  try {
    const latest = await get("/api/benchmark/latest");
    showRequest(latest.request);
    showResult(latest.result, `${latest.id} (the newest), computed in ${latest.progress.elapsed_s.toFixed(1)} s`);
  } catch (error) {
    if (!(error instanceof ApiError && error.status === 404)) throw error;
  }
  document.body.dataset.ready = "true";
}

byId("bench-form").addEventListener("submit", (e) => runBenchmark(e).catch(report));
start().catch(report);
