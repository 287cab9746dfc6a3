// Runs page: stored runs with their metrics, filtered on the server; delete, download,
// and a selection to compare.

import { del, get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import {
  METRICS,
  cell,
  durationSeconds,
  formatForced,
  formatGains,
  formatMetric,
  formatNumber,
  formatReference,
  formatPlant,
  formatStartAngle,
  formatTime,
  verdictNode,
} from "./run-format.js";

const PAGE_SIZE = 50;
const REFRESH_WHILE_RUNNING_MS = 2000;

const byId = (id) => document.getElementById(id);
const filters = byId("filters");
const table = byId("runs-table");
const compareButton = byId("compare-selected");
const message = byId("message");
const selected = new Set();
let offset = 0;
let refreshTimer = null;

function report(error) {
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

function query() {
  const params = new URLSearchParams({ limit: PAGE_SIZE, offset });
  for (const [name, value] of new FormData(filters)) {
    if (value) params.set(name, value);
  }
  return params;
}

function statusBadge(run) {
  const td = document.createElement("td");
  const badge = document.createElement("span");
  const kinds = { completed: "ok", stopped: "warn", aborted: "bad", running: "" };
  badge.className = `badge ${kinds[run.status] ?? ""}`;
  badge.textContent = run.status;
  if (run.reason) badge.title = run.reason;
  td.append(badge);
  return td;
}

function downloadLinks(run) {
  const td = document.createElement("td");
  td.className = "downloads";
  for (const format of ["csv", "mat", "json"]) {
    const link = document.createElement("a");
    link.href = `/api/runs/${run.id}/signals?format=${format}`;
    link.download = `flexlab-run-${run.id}.${format}`;
    link.textContent = format;
    td.append(link);
  }
  return td;
}

function selectBox(run) {
  const td = document.createElement("td");
  const box = document.createElement("input");
  box.type = "checkbox";
  box.setAttribute("aria-label", `select run ${run.id}`);
  box.checked = selected.has(run.id);
  box.addEventListener("change", () => {
    if (box.checked) selected.add(run.id);
    else selected.delete(run.id);
    showSelection();
  });
  td.append(box);
  return td;
}

function deleteButton(run) {
  const td = document.createElement("td");
  const button = document.createElement("button");
  button.type = "button";
  button.className = "danger";
  button.textContent = "Delete";
  button.disabled = run.status === "running";
  button.addEventListener("click", async () => {
    if (!confirm(`Delete run ${run.id}${run.label ? ` “${run.label}”` : ""} and its signals?`)) {
      return;
    }
    try {
      await del(`/api/runs/${run.id}`);
      selected.delete(run.id);
      showSelection();
      await load();
    } catch (error) {
      report(error);
    }
  });
  td.append(button);
  return td;
}

function nodeCell(node, className) {
  const td = document.createElement("td");
  td.className = className;
  td.append(node);
  return td;
}

/** The table's columns, in order: heading, cell of a run, numbers aligned right. */
const COLUMNS = [
  { title: "", render: selectBox },
  { title: "run", render: (run) => cell(run.id) },
  { title: "label", render: (run) => cell(run.label ?? "") },
  { title: "status", render: statusBadge },
  { title: "verdict", render: (run) => nodeCell(verdictNode(run), "verdict-cell") },
  { title: "plant", render: (run) => cell(formatPlant(run), "plant") },
  { title: "forced", render: (run) => cell(formatForced(run), run.forced ? "forced" : "") },
  { title: "signals", render: downloadLinks },
  { title: "", render: deleteButton },
  { title: "controller", render: (run) => cell(run.controller_type.toUpperCase()) },
  { title: "gains", render: (run) => cell(formatGains(run.gains)) },
  { title: "reference", render: (run) => cell(formatReference(run.reference)) },
  { title: "start angle", numeric: true, render: formatStartAngle },
  { title: "tags", render: (run) => cell(run.tags.join(", ")) },
  { title: "started", render: (run) => cell(formatTime(run.started_at)) },
  { title: "length [s]", numeric: true, render: (run) => formatNumber(durationSeconds(run)) },
  ...METRICS.map((metric) => ({
    title: metric.title,
    numeric: true,
    render: (run) => formatMetric(run, metric),
  })),
  {
    title: "lateness p99 [ms]",
    numeric: true,
    render: (run) => formatNumber(run.timing?.lateness_p99_ms),
  },
];

table.querySelector("thead tr").append(
  ...COLUMNS.map((column) => {
    const th = document.createElement("th");
    th.textContent = column.title;
    if (column.numeric) th.className = "number";
    return th;
  }),
);

function runRow(run) {
  const row = document.createElement("tr");
  row.dataset.runId = run.id;
  row.append(
    ...COLUMNS.map((column) =>
      column.numeric ? cell(column.render(run), "number") : column.render(run),
    ),
  );
  return row;
}

function showSelection() {
  compareButton.disabled = selected.size < 2;
  compareButton.textContent = `Compare selected (${selected.size})`;
}

async function load() {
  clearTimeout(refreshTimer);
  const page = await get(`/api/runs?${query()}`);
  const body = table.querySelector("tbody");
  body.replaceChildren(...page.items.map(runRow));
  if (page.items.length === 0) {
    const row = document.createElement("tr");
    const empty = cell("No runs match.");
    empty.colSpan = COLUMNS.length;
    row.append(empty);
    body.append(row);
  }
  const last = Math.min(page.offset + page.items.length, page.total);
  byId("page-state").textContent = `${page.total ? page.offset + 1 : 0}–${last} of ${page.total}`;
  byId("page-previous").disabled = page.offset === 0;
  byId("page-next").disabled = last >= page.total;
  message.textContent = "";
  if (page.items.some((run) => run.status === "running")) {
    refreshTimer = setTimeout(() => load().catch(report), REFRESH_WHILE_RUNNING_MS);
  }
}

filters.addEventListener("submit", (event) => {
  event.preventDefault();
  offset = 0;
  load().catch(report);
});
filters.addEventListener("change", () => filters.requestSubmit());
byId("page-previous").addEventListener("click", () => {
  offset = Math.max(0, offset - PAGE_SIZE);
  load().catch(report);
});
byId("page-next").addEventListener("click", () => {
  offset += PAGE_SIZE;
  load().catch(report);
});
compareButton.addEventListener("click", () => {
  location.href = `/compare.html?runs=${[...selected].join(",")}`;
});

showSelection();
load().catch(report);
