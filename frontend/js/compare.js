// Comparison page: two or more stored runs overlaid from their first sample, with their
// metrics and gain sets side by side. The choice is kept in the address (?runs=3,5). With
// "the twin's predictions" each run's stored prediction is drawn dashed beside
// it; the table says whether the run's twin found a mismatch.

import { get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import {
  METRICS,
  cell,
  formatMetric,
  formatNumber,
  formatReference,
  formatStartAngle,
  runTitle,
} from "./run-format.js";
import { PLOT_CONFIG, predictedTraces, signalLayout, signalTraces } from "./signal-plots.js";
import { runTwinText } from "./twin.js";

const RUNS_LISTED = 200;
/** Runs whose start angles differ by more than this are not the same move [deg]. */
const START_TOLERANCE_DEG = 1;
const COLORS = ["#1f6feb", "#cf222e", "#1a7f37", "#8250df", "#bf8700", "#0598bc", "#e16f24"];

const byId = (id) => document.getElementById(id);
const message = byId("message");
const plot = byId("compare-plot");
const signalsById = new Map();
let runsById = new Map();

function report(error) {
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

function chosenIds() {
  const param = new URLSearchParams(location.search).get("runs") ?? "";
  return param.split(",").filter(Boolean).map(Number);
}

function choose(ids) {
  const url = new URL(location.href);
  if (ids.length) url.searchParams.set("runs", ids.join(","));
  else url.searchParams.delete("runs");
  history.replaceState(null, "", url);
  render().catch(report);
}

function showChoices(runs) {
  const chosen = new Set(chosenIds());
  const choices = runs.map((run) => {
    const label = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.value = run.id;
    box.checked = chosen.has(run.id);
    box.addEventListener("change", () => {
      const ids = chosenIds().filter((id) => id !== run.id);
      choose(box.checked ? [...ids, run.id] : ids);
    });
    label.append(
      box,
      ` ${runTitle(run)} · ${run.controller_type.toUpperCase()} · ${run.status} · from ${formatStartAngle(run)}`,
    );
    return label;
  });
  byId("run-choices").replaceChildren(...choices);
}

/** A stored run in full (GET /api/runs/{id}: its `twin` too, which the list leaves out). */
const detailsById = new Map();
async function detailOf(id) {
  if (!detailsById.has(id)) detailsById.set(id, await get(`/api/runs/${id}`));
  return detailsById.get(id);
}

async function signalsOf(id) {
  if (!signalsById.has(id)) signalsById.set(id, await get(`/api/runs/${id}/signals?format=json`));
  return signalsById.get(id);
}

function headerRow(runs, color, outliers) {
  const row = document.createElement("tr");
  row.append(document.createElement("th"));
  runs.forEach((run, index) => {
    const th = document.createElement("th");
    th.className = "number";
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = color(index);
    th.append(swatch, runTitle(run));
    if (outliers.has(run)) {
      th.classList.add("start-differs");
      th.title = `started from ${formatStartAngle(run)}, not where the others did`;
      th.append(" ⚠");
    }
    row.append(th);
  });
  return row;
}

function tableRow(title, values, marked = () => false) {
  const row = document.createElement("tr");
  const th = document.createElement("th");
  th.textContent = title;
  row.append(th, ...values.map((value, i) => cell(value, marked(i) ? "number start-differs" : "number")));
  return row;
}

/** The runs that did not start where the others did: the reference is the run with the
 *  most others within START_TOLERANCE_DEG of it (the first on a tie); marked are those
 *  farther than that from it. Runs stored without a start angle are left out. */
function startOutliers(runs) {
  const known = runs.filter((run) => typeof run.start_angle_deg === "number");
  const near = (a, b) => Math.abs(a.start_angle_deg - b.start_angle_deg) <= START_TOLERANCE_DEG;
  let reference = null;
  let most = -1;
  for (const run of known) {
    const count = known.filter((other) => near(run, other)).length;
    if (count > most) [reference, most] = [run, count];
  }
  return { reference, outliers: new Set(known.filter((run) => !near(run, reference))) };
}

function showStartWarning({ reference, outliers }) {
  const warning = byId("start-warning");
  warning.hidden = outliers.size === 0;
  if (warning.hidden) return;
  const named = [...outliers].map((run) => `${runTitle(run)} from ${formatStartAngle(run)}`);
  warning.textContent =
    `Start angles differ by more than ${START_TOLERANCE_DEG}°: ${named.join(", ")}, ` +
    `but ${runTitle(reference)} from ${formatStartAngle(reference)}. ` +
    "The same reference is not the same move from another start (start runs with Home first).";
}

function fillTable(table, runs, rows, color, outliers) {
  table.querySelector("thead").replaceChildren(headerRow(runs, color, outliers));
  table.querySelector("tbody").replaceChildren(...rows);
}

function gainRows(runs, outliers) {
  const names = [...new Set(runs.flatMap((run) => Object.keys(run.gains ?? {})))];
  return [
    tableRow("start angle", runs.map(formatStartAngle), (i) => outliers.has(runs[i])),
    tableRow("controller", runs.map((run) => run.controller_type.toUpperCase())),
    ...names.map((name) => tableRow(name, runs.map((run) => formatNumber(run.gains?.[name])))),
    tableRow("gain changes", runs.map((run) => String(run.gain_changes?.length ?? 0))),
    tableRow("reference", runs.map((run) => formatReference(run.reference))),
    tableRow("payload [g]", runs.map((run) => formatNumber(run.payload_g))),
    tableRow("backend", runs.map((run) => run.backend)),
  ];
}

async function render() {
  const ids = chosenIds().filter((id) => runsById.has(id));
  const runs = ids.map((id) => runsById.get(id));
  const color = (index) => COLORS[index % COLORS.length];
  byId("compare-hint").hidden = runs.length >= 2;
  const [signals, details] = await Promise.all([
    Promise.all(ids.map(signalsOf)),
    Promise.all(ids.map(detailOf)),
  ]);
  const twin = byId("twin-toggle").checked;
  const traces = signals.flatMap((runSignals, index) => {
    const series = (channel) => (runSignals[channel] ? { x: runSignals.t, y: runSignals[channel] } : null);
    const look = { color: color(index), name: runTitle(runs[index]) };
    return [...signalTraces(series, look), ...(twin ? predictedTraces(series, look) : [])];
  });
  const layout = signalLayout({ xTitle: "t from run start [s]", showLegend: true });
  await Plotly.react(plot, traces, layout, PLOT_CONFIG);
  plot.dataset.runsShown = ids.join(",");
  const starts = startOutliers(runs);
  showStartWarning(starts);
  fillTable(
    byId("metrics-table"),
    runs,
    [
      ...METRICS.map((metric) => tableRow(metric.title, runs.map((run) => formatMetric(run, metric)))),
      tableRow("lateness p99 [ms]", runs.map((run) => formatNumber(run.timing?.lateness_p99_ms))),
      tableRow("status", runs.map((run) => run.status)),
      tableRow(
        "twin",
        details.map((run) => runTwinText(run.twin)),
        (i) => Boolean(details[i].twin?.mismatch),
      ),
    ],
    color,
    starts.outliers,
  );
  fillTable(byId("gains-table"), runs, gainRows(runs, starts.outliers), color, starts.outliers);
}

async function start() {
  const page = await get(`/api/runs?limit=${RUNS_LISTED}`);
  const runs = page.items;
  for (const id of chosenIds()) {
    if (!runs.some((run) => run.id === id)) runs.push(await get(`/api/runs/${id}`));
  }
  runsById = new Map(runs.map((run) => [run.id, run]));
  showChoices(runs);
  await render();
}

byId("twin-toggle").addEventListener("change", () => render().catch(report));

start().catch(report);
