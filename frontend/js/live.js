// Live page: the four signals of the stream in a scrolling window, controller and gains
// applied live, runs started and stopped, loop health and connection state.

import { control, get } from "./api.js";
import { GainSliders } from "./gain-sliders.js";
import { mountHeader, showEstop } from "./header.js";
import { connectLive } from "./live-socket.js";
import { SampleWindow } from "./sample-window.js";
import { PLOT_CONFIG, signalLayout, signalTraces } from "./signal-plots.js";

const LONGEST_WINDOW_S = 60;
const SAMPLE_RATE_HZ = 1 / 0.003;
const TRACE_COLOR = "#1f6feb";
const PX_PER_SLICE = 2;

const byId = (id) => document.getElementById(id);
const message = byId("message");

function report(error) {
  message.className = "message";
  message.textContent = error?.message ?? String(error);
}

function inform(text) {
  message.className = "message ok";
  message.textContent = text;
}

mountHeader(report);

// -- plots -------------------------------------------------------------------------------

const samples = new SampleWindow(Math.ceil(LONGEST_WINDOW_S * SAMPLE_RATE_HZ * 1.2));
const plot = byId("live-plot");
const layout = signalLayout({ xTitle: "t [s] on the loop clock" });
const LIVE_PLOT_CONFIG = { ...PLOT_CONFIG, staticPlot: true };
const windowInput = byId("window-seconds");
let windowSeconds = Number(windowInput.value);
let drawnRevision = -1;
let drawnWindow = windowSeconds;
let redraws = 0;

windowInput.addEventListener("change", () => {
  const seconds = Number(windowInput.value);
  if (seconds >= 1 && seconds <= LONGEST_WINDOW_S) windowSeconds = seconds;
  else windowInput.value = windowSeconds;
});

Plotly.newPlot(plot, [], layout, LIVE_PLOT_CONFIG);

function draw() {
  if (samples.revision !== drawnRevision || windowSeconds !== drawnWindow) {
    const widthPx = plot.clientWidth - layout.margin.l - layout.margin.r;
    const shownSamples = samples.envelope(windowSeconds, Math.max(1, widthPx / PX_PER_SLICE));
    layout.xaxis.autorange = false;
    layout.xaxis.range = shownSamples.range;
    layout.datarevision = samples.revision;
    const traces = signalTraces((channel) => shownSamples[channel], { color: TRACE_COLOR });
    Plotly.react(plot, traces, layout, LIVE_PLOT_CONFIG);
    drawnRevision = samples.revision;
    drawnWindow = windowSeconds;
    redraws += 1;
    Object.assign(plot.dataset, {
      latestT: shownSamples.range[1],
      samplesReceived: samples.received,
      nextIndex: samples.nextIndex,
    });
  }
  requestAnimationFrame(draw);
}
requestAnimationFrame(draw);

setInterval(() => {
  byId("health-redraws").textContent = `${redraws} /s`;
  redraws = 0;
}, 1000);

// -- the stream --------------------------------------------------------------------------

function onSamples(frame) {
  samples.append(frame);
  byId("health-samples").textContent = samples.received;
  byId("health-lost").textContent = samples.lost;
}

const CONNECTION_BADGES = { open: "ok", connecting: "warn", reconnecting: "bad" };

function onConnection(state) {
  const badge = byId("connection");
  badge.textContent = state;
  badge.className = `badge ${CONNECTION_BADGES[state]}`;
}

function formatMs(value) {
  return value === undefined || value === null ? "–" : `${value.toFixed(3)} ms`;
}

let liveStatus = null;

function onStatus(status) {
  liveStatus = status;
  showEstop(status.estop, status.estop_reason);
  byId("health-backend").textContent = status.backend;
  byId("health-worker").textContent = status.worker_alive
    ? status.enabled
      ? "running, output enabled"
      : "running, output off"
    : `dead${status.worker_death ? `: ${status.worker_death.reason ?? ""}` : ""}`;
  byId("health-lateness").textContent = formatMs(status.timing?.lateness_p99_ms);
  byId("health-overruns").textContent = status.timing?.overruns ?? "–";
  showController(status.controller);
  showRun(status.active_run);
}

connectLive({
  onState: onConnection,
  onFrame: (frame) => {
    if (frame.type === "samples") onSamples(frame);
    else if (frame.type === "status") onStatus(frame);
  },
});

// -- controller and gains ----------------------------------------------------------------

const typeSelect = byId("controller-type");
const sliders = new GainSliders(byId("gains"), changeGain);
let gainRanges = {};
let shownType = null;
const pendingGains = {};
let gainRequest = null;

/** Sends gain changes one request at a time, the newest values of all moved gains. */
function changeGain(name, value) {
  pendingGains[name] = value;
  gainRequest ??= sendPendingGains();
}

async function sendPendingGains() {
  while (Object.keys(pendingGains).length > 0) {
    const body = { ...pendingGains };
    for (const name of Object.keys(body)) delete pendingGains[name];
    try {
      const applied = await control("PATCH", "/api/controller/gains", body);
      inform(`${applied.type} gains applied`);
    } catch (error) {
      report(error);
      sliders.show(liveStatus?.controller?.gains, { force: true });
    }
  }
  gainRequest = null;
}

function showController(controller) {
  if (!controller || !gainRanges[controller.type]) return;
  if (controller.type !== shownType) {
    shownType = controller.type;
    typeSelect.value = controller.type;
    sliders.build(gainRanges[controller.type], controller.gains);
  } else if (gainRequest === null) {
    sliders.show(controller.gains);
  }
}

typeSelect.addEventListener("change", async () => {
  try {
    const selected = await control("PUT", "/api/controller", { type: typeSelect.value });
    inform(`controller ${selected.type} selected`);
    showController(selected);
  } catch (error) {
    report(error);
    typeSelect.value = shownType;
  }
});

async function loadControllers() {
  const controllers = await get("/api/controllers");
  gainRanges = Object.fromEntries(controllers.map((c) => [c.type, c.gains]));
  typeSelect.replaceChildren(
    ...controllers.map((c) => new Option(c.type.toUpperCase(), c.type)),
  );
  showController((await get("/api/status")).controller);
}

// -- runs --------------------------------------------------------------------------------

const startButton = byId("run-start");
const stopButton = byId("run-stop");
const referenceType = byId("reference-type");
const periodInput = byId("reference-period");
let activeRunId = null;

function showRun(activeRun) {
  activeRunId = activeRun?.id ?? null;
  startButton.disabled = activeRunId !== null;
  stopButton.disabled = activeRunId === null;
  byId("run-state").textContent = activeRun
    ? `run ${activeRun.id}${activeRun.label ? ` “${activeRun.label}”` : ""} running`
    : "";
}

referenceType.addEventListener("change", () => {
  periodInput.disabled = referenceType.value === "step";
});
periodInput.disabled = referenceType.value === "step";

startButton.addEventListener("click", async () => {
  const reference = {
    type: referenceType.value,
    amplitude_deg: Number(byId("reference-amplitude").value),
    period_s: referenceType.value === "step" ? null : Number(periodInput.value),
  };
  const controller = liveStatus?.controller;
  const label = byId("run-label").value.trim();
  if (!controller) {
    report("no controller selected yet");
    return;
  }
  try {
    const run = await control("POST", "/api/runs", {
      controller: { type: controller.type, ...controller.gains },
      reference,
      duration_s: Number(byId("run-duration").value),
      label: label || null,
      tags: byId("run-tags")
        .value.split(",")
        .map((tag) => tag.trim())
        .filter(Boolean),
    });
    inform(`run ${run.id} started`);
    showRun({ id: run.id, label: run.label });
  } catch (error) {
    report(error);
  }
});

stopButton.addEventListener("click", async () => {
  try {
    const run = await control("POST", `/api/runs/${activeRunId}/stop`);
    inform(`run ${run.id} ${run.status}`);
    showRun(null);
  } catch (error) {
    report(error);
  }
});

loadControllers().catch(report);
