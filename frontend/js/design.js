// Design page: the PD gain surface as a job (contour of F, feasible region, optimum —
// Figures 3-1…3-4), Nyquist and Bode of a controller on a model with and without the
// second-strain low-pass and their margins (Figures 3-26/3-27), and an LQR design whose K
// is applied to the live controller in one click.

import { control, get, operatorToken, post } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import { PLOT_CONFIG, unwrapDeg } from "./freq.js";

const POLL_MS = 300;
const byId = (id) => document.getElementById(id);
const message = byId("message");
let catalogue = [];
let designedK = null;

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

async function waitForJob(id, progress, state) {
  for (;;) {
    const job = await get(`/api/jobs/${id}`);
    progress.value = job.progress.fraction;
    state.textContent =
      job.status === "running"
        ? `${(100 * job.progress.fraction).toFixed(0)} % · ${job.progress.elapsed_s.toFixed(1)} s elapsed · ${
            job.progress.eta_s === null ? "–" : job.progress.eta_s.toFixed(1)
          } s left`
        : job.status;
    if (job.status !== "running") return job;
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
  }
}

function showSurface(result) {
  const { kp, kd, cost, feasible, best } = result;
  // Grids are [kp][kd]; Plotly's z is [y][x] with x = kp, y = kd.
  const z = kd.map((_, j) => kp.map((_, i) => (feasible[i][j] ? cost[i][j] : null)));
  const zAll = kd.map((_, j) => kp.map((_, i) => cost[i][j]));
  const infeasible = { x: [], y: [] };
  kp.forEach((p, i) => kd.forEach((d, j) => {
    if (!feasible[i][j]) {
      infeasible.x.push(p);
      infeasible.y.push(d);
    }
  }));
  const traces = [
    {
      type: "contour",
      x: kp,
      y: kd,
      z: zAll,
      name: "F (all)",
      colorscale: "Greys",
      showscale: false,
      opacity: 0.35,
      contours: { coloring: "heatmap" },
      hoverinfo: "skip",
    },
    {
      type: "contour",
      x: kp,
      y: kd,
      z,
      name: "F (feasible)",
      colorscale: "Viridis",
      reversescale: true,
      connectgaps: false,
      colorbar: { title: { text: "F" } },
      contours: { coloring: "heatmap", showlabels: true },
      hovertemplate: "kp %{x:.3f}<br>kd %{y:.3f}<br>F %{z:.3f}<extra></extra>",
    },
    {
      type: "scatter",
      mode: "markers",
      x: infeasible.x,
      y: infeasible.y,
      name: "violates a constraint",
      marker: { symbol: "x", size: 5, color: "#cf222e" },
      hoverinfo: "skip",
    },
  ];
  if (best) {
    traces.push({
      type: "scatter",
      mode: "markers+text",
      x: [best.kp],
      y: [best.kd],
      name: "optimum",
      text: [`optimum kp ${best.kp.toFixed(2)}, kd ${best.kd.toFixed(2)}`],
      textposition: "top right",
      marker: { symbol: "star", size: 16, color: "#ff7b00", line: { color: "#1d232b", width: 1 } },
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
    nyquist: { x: loop.re, y: loop.im, name, mode: "lines", line: { color, dash } },
    magnitude: { x: loop.frequency_hz, y: loop.magnitude_db, name, mode: "lines", line: { color, dash } },
    phase: {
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

function showQ(Q) {
  const inputs = [];
  Q.forEach((row, i) =>
    row.forEach((value, j) => {
      const input = document.createElement("input");
      input.type = "number";
      input.step = "any";
      input.value = value;
      input.title = `Q[${i + 1}][${j + 1}]`;
      input.dataset.i = i;
      input.dataset.j = j;
      if (i === j) input.className = "diagonal";
      input.addEventListener("input", () => {
        // Q is symmetric: a cross term is entered once, mirrored.
        const mirror = byId("lqr-q").querySelector(`input[data-i="${j}"][data-j="${i}"]`);
        if (mirror !== input) mirror.value = input.value;
      });
      inputs.push(input);
    }),
  );
  byId("lqr-q").replaceChildren(...inputs);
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
    Q: defaultQ === null ? null : readQ(),
    R: Number(byId("lqr-r").value),
    dt: Number(byId("lqr-dt").value),
  };
  const design = await post("/api/design/lqr", body);
  if (defaultQ === null) {
    defaultQ = design.Q;
    showQ(design.Q);
  }
  designedK = design.K;
  byId("lqr-k").textContent = `[${design.K.map((k) => k.toPrecision(5)).join(", ")}]`;
  const radius = Math.max(...design.closed_loop_poles.map(([re, im]) => Math.hypot(re, im)));
  byId("lqr-poles").textContent = `on ${design.model}: largest closed-loop pole |z| = ${radius.toFixed(4)}`;
  byId("lqr-apply").disabled = false;
  document.body.dataset.lqr = "designed";
}

async function applyLqr() {
  if (!designedK) return;
  const state = await control("PUT", "/api/controller", { type: "lqr", K: designedK });
  say(`live controller: ${state.type.toUpperCase()} with K = [${state.gains.K.map((k) => k.toPrecision(4)).join(", ")}]`);
  document.body.dataset.lqr = "applied";
}

async function start() {
  await fillModels();
  catalogue = await get("/api/controllers");
  byId("margins-type").replaceChildren(...catalogue.map((c) => new Option(c.type.toUpperCase(), c.type)));
  byId("margins-type").value = "pidp";
  showGainFields("pidp");
  // The default Q (Eq 4-4) comes from the backend's own default design (a viewer without
  // the token sees it after the first design).
  const first = operatorToken()
    ? await post("/api/design/lqr", { model: "thesis:0" }).catch(() => null)
    : null;
  if (first) {
    defaultQ = first.Q;
    showQ(first.Q);
  }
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
