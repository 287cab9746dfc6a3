// Design page: the PD gain surface as a job (contour of F, feasible region, optimum —
// Figures 3-1…3-4), Nyquist and Bode of a controller on a model with and without the
// second-strain low-pass and their margins (Figures 3-26/3-27), and an LQR design whose K
// is applied to the live controller in one click.

import { get, post } from "./api.js";
import { choiceField, fillChoices } from "./gain-sliders.js";
import { followEstop, mountHeader } from "./header.js";
import { MAGNITUDE_HOVER, PHASE_HOVER, PLOT_CONFIG, unwrapDeg } from "./freq.js";
import { waitForJob } from "./job-progress.js";
import { applyController, describeAnalysis, showPreflight } from "./preflight.js";

const byId = (id) => document.getElementById(id);
/** L(e^{jωT}) is a ratio (A/A): its Nyquist points have no unit. */
const NYQUIST_HOVER = "L = %{x:.3f} %{y:+.3f}j (A/A)";
const message = byId("message");
let catalogue = [];
/** The designed LQR as Apply sends it: {type, K, observer}. */
let designedSpec = null;
let designedVerdict = null;

function report(error) {
  message.classList.remove("ok");
  message.textContent = error?.message ?? String(error);
}

function say(text) {
  message.classList.add("ok");
  message.textContent = text;
}

mountHeader(report);
followEstop();

const fmt = (v, digits = 4) => (v === null || v === undefined ? "∞" : Number(v).toPrecision(digits));

async function fillModels() {
  const models = await get("/api/models");
  for (const select of document.querySelectorAll(".model-select")) {
    select.replaceChildren(
      ...models.map((m) => new Option(`${m.id} — ${m.label}`, m.id)),
    );
  }
}

// -- PD gain surface ---------------------------------------------------------------------

function surfaceRequest(form) {
  const body = { model: form.model.value, linear: form.linear.checked };
  for (const name of ["kp_min", "kp_max", "kd_min", "kd_max", "kp_points", "kd_points", "step_deg", "duration_s"]) {
    body[name] = Number(form[name].value);
  }
  return body;
}

/** Colour-bar ticks of a log10 scale: 1, 2, 5 × 10^n over [low, high] (values of F). */
function logTicks(low, high) {
  const ticks = [];
  for (let n = Math.floor(Math.log10(low)); n <= Math.ceil(Math.log10(high)); n += 1) {
    for (const m of [1, 2, 5]) {
      const v = m * 10 ** n;
      if (v >= low && v <= high) ticks.push(v);
    }
  }
  return ticks.length >= 2 ? ticks : [low, high].map((v) => Number(v.toPrecision(2)));
}

/** Where the optimum's label goes, in pixels from the marker: toward the middle of the
 *  grid, so that it stays inside the plot and off the marker. */
function labelOffset(best, kp, kd) {
  const right = best.kp > (kp[0] + kp[kp.length - 1]) / 2;
  const top = best.kd > (kd[0] + kd[kd.length - 1]) / 2;
  return { ax: right ? -70 : 70, ay: top ? 50 : -50 };
}

function showSurface(result) {
  const { kp, kd, cost, feasible, best } = result;
  // Grids are [kp][kd]; Plotly's z is [y][x] with x = kp, y = kd. F spans decades (a
  // feasible IAE of ~1 against penalties of 10 per violated constraint): log colours.
  const logF = kd.map((_, j) => kp.map((_, i) => (cost[i][j] > 0 ? Math.log10(cost[i][j]) : null)));
  const shade = kd.map((_, j) => kp.map((_, i) => (feasible[i][j] ? null : 1)));
  const values = cost.flat().filter((v) => v > 0);
  const ticks = logTicks(Math.min(...values), Math.max(...values));
  const traces = [
    {
      type: "heatmap",
      x: kp,
      y: kd,
      z: logF,
      name: "F",
      colorscale: "Viridis",
      reversescale: true,
      zsmooth: false,
      colorbar: {
        title: { text: "F [rad·s]" },
        tickvals: ticks.map(Math.log10),
        ticktext: ticks.map(String),
      },
      customdata: kd.map((_, j) => kp.map((_, i) => [cost[i][j], feasible[i][j] ? "feasible" : "violates a constraint"])),
      hovertemplate: "kp %{x:.3f} A/rad<br>kd %{y:.3f} A·s/rad<br>F %{customdata[0]:.3f} rad·s<br>%{customdata[1]}<extra></extra>",
    },
    {
      // The infeasible region: a translucent white veil, so its colours pale but stay
      // readable, and the feasible cells stand out at full strength.
      type: "heatmap",
      x: kp,
      y: kd,
      z: shade,
      name: "pale: infeasible (violates a constraint)",
      colorscale: [[0, "rgba(255, 255, 255, 0.62)"], [1, "rgba(255, 255, 255, 0.62)"]],
      showscale: false,
      showlegend: true,
      zsmooth: false,
      hoverinfo: "skip",
    },
  ];
  const annotations = [];
  if (best) {
    traces.push({
      type: "scatter",
      mode: "markers",
      x: [best.kp],
      y: [best.kd],
      name: "optimum",
      marker: { symbol: "star", size: 18, color: "#ff7b00", line: { color: "#ffffff", width: 1.5 } },
      hovertemplate: "optimum<br>kp %{x:.3f} A/rad<br>kd %{y:.3f} A·s/rad<extra></extra>",
    });
    annotations.push({
      x: best.kp,
      y: best.kd,
      ...labelOffset(best, kp, kd),
      text: `optimum kp ${best.kp.toFixed(2)}, kd ${best.kd.toFixed(2)}<br>F ${fmt(best.cost, 3)}`,
      showarrow: true,
      arrowhead: 0,
      arrowcolor: "#1d232b",
      standoff: 9,
      bgcolor: "rgba(255, 255, 255, 0.92)",
      bordercolor: "#1d232b",
      borderpad: 4,
      font: { size: 12, color: "#1d232b" },
    });
  }
  Plotly.newPlot(
    byId("surface-plot"),
    traces,
    {
      title: { text: "PD gain surface F(kp, kd): IAE + 10 per violated constraint", font: { size: 14 } },
      margin: { l: 60, r: 16, t: 36, b: 44 },
      xaxis: { title: { text: "kp [A/rad]" } },
      yaxis: { title: { text: "kd [A·s/rad]" } },
      legend: { orientation: "h", y: -0.15 },
      annotations,
    },
    PLOT_CONFIG,
  );
  byId("surface-best").textContent = best
    ? `optimum: kp ${fmt(best.kp)}, kd ${fmt(best.kd)}, F ${fmt(best.cost)}, IAE ${fmt(best.iae)},` +
      ` peak current ${fmt(best.peak_current_a, 3)} A, overshoot ${fmt(100 * best.overshoot, 3)} %,` +
      ` settling ${best.settling_time_s === null ? "never" : `${fmt(best.settling_time_s, 3)} s`}`
    : "no feasible gain pair on this grid";
  document.body.dataset.surface = best ? "ready" : "none";
}

async function computeSurface(event) {
  event.preventDefault();
  const form = event.target;
  const progress = byId("surface-progress");
  const state = byId("surface-state");
  byId("surface-start").disabled = true;
  progress.hidden = false;
  progress.value = 0;
  try {
    const job = await post("/api/design/pd-surface", surfaceRequest(form));
    const done = await waitForJob(job.id, progress, state);
    if (done.status !== "completed") throw new Error(done.error ?? done.status);
    showSurface(done.result);
  } finally {
    byId("surface-start").disabled = false;
  }
}

// -- margins -----------------------------------------------------------------------------

function showGainFields(type, values = {}) {
  const entry = catalogue.find((c) => c.type === type);
  const fields = Object.entries(entry.gains).map(([name, range]) => {
    const label = document.createElement("label");
    label.className = "field";
    label.textContent = name;
    const input = document.createElement("input");
    input.type = "number";
    input.step = "any";
    input.dataset.gain = name;
    input.value = values[name] ?? range.default;
    label.append(input);
    return label;
  });
  // Gains that are one of a few names (the LQR's observer), the first the default. Not the
  // reference shaper: it is outside the loop, no margin depends on it.
  for (const [name, names] of Object.entries(entry.choices ?? {})) {
    if (name !== "shaper") fields.push(choiceField(name, names, values[name]));
  }
  byId("margins-gains").replaceChildren(...fields);
  marginsK = Array.isArray(values.K) ? values.K : null;
  // Without the low-pass only where the controller has one it can do without.
  const lpfOptional = "lpf_hz" in entry.gains && type !== "lqr";
  byId("margins-no-lpf").disabled = !lpfOptional;
}

let marginsK = null;

function marginsController() {
  const controller = { type: byId("margins-type").value };
  for (const input of byId("margins-gains").querySelectorAll("input[data-gain]")) {
    controller[input.dataset.gain] = Number(input.value);
  }
  for (const select of byId("margins-gains").querySelectorAll("select[data-gain]")) {
    controller[select.dataset.gain] = select.value;
  }
  if (marginsK && controller.type === "lqr") controller.K = marginsK;
  return controller;
}

async function useLive() {
  const live = await get("/api/controller");
  byId("margins-type").value = live.type;
  showGainFields(live.type, live.gains);
}

function loopTraces(loop, name, color, dash) {
  return {
    nyquist: { x: loop.re, y: loop.im, name, mode: "lines", line: { color, dash }, hovertemplate: NYQUIST_HOVER },
    magnitude: {
      x: loop.frequency_hz,
      y: loop.magnitude_db,
      name,
      mode: "lines",
      line: { color, dash },
      hovertemplate: MAGNITUDE_HOVER,
    },
    phase: {
      hovertemplate: PHASE_HOVER,
      x: loop.frequency_hz,
      y: unwrapDeg(loop.phase_deg),
      name,
      showlegend: false,
      mode: "lines",
      line: { color, dash },
      yaxis: "y2",
    },
  };
}

async function analyse(event) {
  event.preventDefault();
  const model = event.target.model.value;
  const controller = marginsController();
  const cases = [["with the low-pass", controller, "#1f6feb", "solid"]];
  if (!byId("margins-no-lpf").disabled && byId("margins-no-lpf").checked) {
    cases.push(["without the low-pass", { ...controller, lpf_hz: null }, "#cf222e", "dash"]);
  }
  const results = [];
  for (const [name, spec] of cases) {
    results.push(await post("/api/analysis/margins", { model, controller: spec }));
  }
  const traces = results.map((r, i) => loopTraces(r.loop, cases[i][0], cases[i][2], cases[i][3]));
  const critical = {
    x: [-1],
    y: [0],
    mode: "markers",
    name: "−1",
    marker: { symbol: "x", size: 12, color: "#1d232b" },
    hovertemplate: NYQUIST_HOVER,
  };
  Plotly.newPlot(
    byId("nyquist-plot"),
    [...traces.map((t) => t.nyquist), critical],
    {
      title: { text: `Nyquist of L on ${model}`, font: { size: 14 } },
      margin: { l: 60, r: 16, t: 36, b: 44 },
      xaxis: { title: { text: "Re" }, range: [-3, 1.5] },
      yaxis: { title: { text: "Im" }, range: [-2.5, 2.5], scaleanchor: "x" },
      legend: { orientation: "h", y: -0.15 },
    },
    PLOT_CONFIG,
  );
  Plotly.newPlot(
    byId("loop-bode-plot"),
    traces.flatMap((t) => [t.magnitude, t.phase]),
    {
      title: { text: "Bode of L (loop broken at the plant input)", font: { size: 14 } },
      margin: { l: 60, r: 16, t: 36, b: 44 },
      xaxis: { type: "log", title: { text: "frequency [Hz]" }, anchor: "y2" },
      yaxis: { title: { text: "magnitude [dB]" }, domain: [0.55, 1] },
      yaxis2: { title: { text: "phase [deg]" }, domain: [0, 0.45] },
      legend: { orientation: "h", y: -0.15 },
    },
    PLOT_CONFIG,
  );
  const head = ["", "stable", "gain margin", "gain margin [dB]", "phase margin [deg]", "stability margin", "phase crossover [Hz]", "gain crossover [Hz]", "mode damping ζ"];
  const table = byId("margins-table");
  const headRow = document.createElement("tr");
  for (const h of head) headRow.append(Object.assign(document.createElement("th"), { textContent: h }));
  table.tHead.replaceChildren(headRow);
  table.tBodies[0].replaceChildren(
    ...results.map((r, i) => {
      const row = document.createElement("tr");
      const cells = [
        cases[i][0],
        r.stable ? "yes" : "NO",
        fmt(r.gain_margin, 3),
        r.gain_margin === null ? "∞" : fmt(20 * Math.log10(r.gain_margin), 3),
        fmt(r.phase_margin_deg, 3),
        fmt(r.stability_margin, 3),
        fmt(r.phase_crossover_hz, 3),
        fmt(r.gain_crossover_hz, 3),
        r.mode_damping.map((m) => `${m.frequency_hz.toFixed(1)} Hz: ${m.damping.toFixed(3)}`).join(", "),
      ];
      for (const c of cells) row.append(Object.assign(document.createElement("td"), { textContent: c }));
      return row;
    }),
  );
  document.body.dataset.margins = "ready";
}

// -- LQR ---------------------------------------------------------------------------------

let defaultQ = null;
let stateNames = [];

/** Q as a labelled 9 × 9 grid: a header row and column with the state names of Eq 4-3. */
function showQ(Q) {
  const cells = [document.createElement("span")];
  const header = (text, axis) => {
    const head = document.createElement("span");
    head.className = `q-head q-${axis}`;
    head.textContent = text;
    head.title = text;
    return head;
  };
  for (const name of stateNames) cells.push(header(name.split(" ")[0], "col"));
  Q.forEach((row, i) => {
    cells.push(header(stateNames[i], "row"));
    row.forEach((value, j) => {
      const input = document.createElement("input");
      input.type = "number";
      input.step = "any";
      input.value = value;
      input.title = `Q[${stateNames[i]}][${stateNames[j]}]`;
      input.dataset.i = i;
      input.dataset.j = j;
      if (i === j) input.className = "diagonal";
      input.addEventListener("input", () => {
        // Q is symmetric: a cross term is entered once, mirrored.
        const mirror = byId("lqr-q").querySelector(`input[data-i="${j}"][data-j="${i}"]`);
        if (mirror !== input) mirror.value = input.value;
      });
      cells.push(input);
    });
  });
  byId("lqr-q").replaceChildren(...cells);
}

function readQ() {
  const Q = Array.from({ length: 9 }, () => Array(9).fill(0));
  for (const input of byId("lqr-q").querySelectorAll("input")) {
    Q[Number(input.dataset.i)][Number(input.dataset.j)] = Number(input.value);
  }
  return Q;
}

async function designLqr(event) {
  event?.preventDefault();
  const form = byId("lqr-form");
  const body = {
    model: form.model.value,
    Q: readQ(),
    R: Number(byId("lqr-r").value),
    dt: Number(byId("lqr-dt").value),
  };
  const design = await post("/api/design/lqr", body);
  designedSpec = null;
  designedVerdict = null;
  byId("lqr-k").textContent = `[${design.K.map((k) => k.toPrecision(5)).join(", ")}]`;
  const radius = Math.max(...design.closed_loop_poles.map(([re, im]) => Math.hypot(re, im)));
  byId("lqr-poles").textContent = `on ${design.model}: largest closed-loop pole |z| = ${radius.toFixed(4)}`;
  byId("lqr-apply").disabled = false;
  designedSpec = { type: "lqr", K: design.K, observer: byId("lqr-observer").value };
  [designedVerdict] = await Promise.all([lqrVerdict(design.model, designedSpec), showPreflight(byId("lqr-preflight"), designedSpec)]);
  document.body.dataset.lqr = "designed";
}

/** The design's own analysis: the loop of the LQR controller (its observer and the
 *  low-pass included) on the design's model, as POST /api/analysis/margins finds it. */
async function lqrVerdict(model, controller) {
  const r = await post("/api/analysis/margins", { model, controller });
  const verdict = byId("lqr-verdict");
  verdict.className = `badge ${r.stable ? "ok" : "bad"}`;
  verdict.textContent = `${r.stable ? "stable" : "UNSTABLE"} on ${model}: ${describeAnalysis(r)}`;
  verdict.hidden = false;
  return r;
}

/** PUT the designed K. Never past a verdict of "unstable" without the operator's yes: the
 *  design's own analysis asks before sending, and the server's pre-flight 409 `predicted
 *  unstable` (its analysis shown) asks before sending again with `"force": true`. */
async function applyLqr() {
  if (!designedSpec) return;
  const spec = designedSpec;
  let force = false;
  if (designedVerdict && !designedVerdict.stable) {
    force = confirm(
      `This design's own analysis says UNSTABLE (${describeAnalysis(designedVerdict)}).\n` +
        "Apply it to the live controller anyway?",
    );
    if (!force) return refuseApply("not applied: the design's own analysis says unstable");
  }
  const applied = await applyController(spec, { force, show: showApplyState });
  if (applied.state === null) return refuseApply(`not applied: ${applied.refusal}`);
  const { state } = applied;
  showApplyState(applied.forced ? "applied (forced)" : "applied", true);
  say(`live controller: ${state.type.toUpperCase()} with K = [${state.gains.K.map((k) => k.toPrecision(4)).join(", ")}]`);
  document.body.dataset.lqr = "applied";
}

function showApplyState(text, ok = false) {
  const state = byId("lqr-apply-state");
  state.classList.toggle("ok", ok);
  state.textContent = text;
}

function refuseApply(text) {
  showApplyState(text);
  document.body.dataset.lqr = "refused";
}

async function start() {
  await fillModels();
  catalogue = await get("/api/controllers");
  byId("margins-type").replaceChildren(...catalogue.map((c) => new Option(c.type.toUpperCase(), c.type)));
  byId("margins-type").value = "pidp";
  fillChoices(byId("lqr-observer"), catalogue.find((c) => c.type === "lqr").choices.observer);
  showGainFields("pidp");
  // Q of Eq 4-4 and the state names from the backend, for a viewer too.
  const defaults = await get("/api/design/lqr/defaults");
  stateNames = defaults.states;
  defaultQ = defaults.Q;
  byId("lqr-r").value = defaults.R;
  byId("lqr-dt").value = defaults.dt;
  showQ(defaultQ);
  document.body.dataset.ready = "true";
}

byId("surface-form").addEventListener("submit", (e) => computeSurface(e).catch(report));
byId("margins-form").addEventListener("submit", (e) => analyse(e).catch(report));
byId("margins-type").addEventListener("change", (e) => showGainFields(e.target.value));
byId("margins-live").addEventListener("click", () => useLive().catch(report));
byId("lqr-form").addEventListener("submit", (e) => designLqr(e).catch(report));
byId("lqr-apply").addEventListener("click", () => applyLqr().catch(report));
byId("lqr-reset").addEventListener("click", () => defaultQ && showQ(defaultQ));
start().catch(report);
