// Comparison page: two or more stored runs overlaid from their first sample, with their
// metrics and gain sets side by side. The choice is kept in the address (?runs=3,5).

import { get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import {
  METRICS,
  cell,
  formatMetric,
  formatNumber,
  formatReference,
  runTitle,
} from "./run-format.js";
import { PLOT_CONFIG, signalLayout, signalTraces } from "./signal-plots.js";

const RUNS_LISTED = 200;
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
    label.append(box, ` ${runTitle(run)} · ${run.controller_type.toUpperCase()} · ${run.status}`);
    return label;
  });
  byId("run-choices").replaceChildren(...choices);
}

async function signalsOf(id) {
  if (!signalsById.has(id)) signalsById.set(id, await get(`/api/runs/${id}/signals?format=json`));
  return signalsById.get(id);
}

function headerRow(runs, color) {
  const row = document.createElement("tr");
  row.append(document.createElement("th"));
  runs.forEach((run, index) => {
    const th = document.createElement("th");
    th.className = "number";
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = color(index);
    th.append(swatch, runTitle(run));
    row.append(th);
  });
  return row;
}

function tableRow(title, values) {
  const row = document.createElement("tr");
  const th = document.createElement("th");
  th.textContent = title;
  row.append(th, ...values.map((value) => cell(value, "number")));
  return row;
}

function fillTable(table, runs, rows, color) {
  table.querySelector("thead").replaceChildren(headerRow(runs, color));
  table.querySelector("tbody").replaceChildren(...rows);
}

function gainRows(runs) {
  const names = [...new Set(runs.flatMap((run) => Object.keys(run.gains ?? {})))];
  return [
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
  const signals = await Promise.all(ids.map(signalsOf));
  const traces = signals.flatMap((runSignals, index) =>
    signalTraces((channel) => ({ x: runSignals.t, y: runSignals[channel] }), {
      color: color(index),
      name: runTitle(runs[index]),
    }),
  );
  const layout = signalLayout({ xTitle: "t from run start [s]", showLegend: true });
  await Plotly.react(plot, traces, layout, PLOT_CONFIG);
  plot.dataset.runsShown = ids.join(",");
  fillTable(
    byId("metrics-table"),
    runs,
    [
      ...METRICS.map((metric) => tableRow(metric.title, runs.map((run) => formatMetric(run, metric)))),
      tableRow("lateness p99 [ms]", runs.map((run) => formatNumber(run.timing?.lateness_p99_ms))),
      tableRow("status", runs.map((run) => run.status)),
    ],
    color,
  );
  fillTable(byId("gains-table"), runs, gainRows(runs), color);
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

start().catch(report);
