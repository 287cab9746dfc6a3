// Live page: the four signals of the stream in a scrolling window (paused: zoom and a
// cursor), controller and gains applied live with their pre-flight verdict, presets, runs
// started and stopped, Home, loop health and connection state. With a digital twin
// its predictions of angle and strains dashed over the measured ones (a toggle, on
// when a twin is present) and its state: a mismatch is a notice naming the signals, no trip.

import { control, get, onTokenChange, post } from "./api.js";
import { GainSliders, choiceField } from "./gain-sliders.js";
import { mountHeader, showEstop } from "./header.js";
import { connectLive } from "./live-socket.js";
import { preflight, sendConfirmingForce, verdictText } from "./preflight.js";
import { formatNumber } from "./run-format.js";
import { SampleWindow } from "./sample-window.js";
import { PLOT_CONFIG, predictedTraces, signalLayout, signalTraces } from "./signal-plots.js";
import { mismatchText, mismatchedSignals, residualText } from "./twin.js";

const LONGEST_WINDOW_S = 60;
const SAMPLE_RATE_HZ = 1 / 0.003;
const TRACE_COLOR = "#1f6feb";
const TWIN_COLOR = "#e16f24";
const PX_PER_SLICE = 2;
const PREFLIGHT_DEBOUNCE_MS = 250;
const END_RECORD_RETRY_MS = 250;
const END_RECORD_TRIES = 40;

const byId = (id) => document.getElementById(id);

// -- messages ----------------------------------------------------------------------------
// A message says what the page did or why it could not; one about a state (a run started,
// the E-stop) goes when that state does.

const message = byId("message");
let messageTopic = null;

function report(error, topic = null) {
  message.className = "message";
  message.textContent = error?.message ?? String(error);
  messageTopic = topic;
}

function inform(text, topic = null) {
  message.className = "message ok";
  message.textContent = text;
  messageTopic = topic;
}

function clearMessage() {
  message.textContent = "";
  messageTopic = null;
}

mountHeader(report);

// -- plots -------------------------------------------------------------------------------
// Live: a static plot of each slice's envelope (cheap to redraw at every frame). Paused:
// every sample of the window, zoomable, with a cursor reading all four rows.

const samples = new SampleWindow(Math.ceil(LONGEST_WINDOW_S * SAMPLE_RATE_HZ * 1.2));
const plot = byId("live-plot");
const layout = signalLayout({ xTitle: "t [s] on the loop clock" });
const LIVE_PLOT_CONFIG = { ...PLOT_CONFIG, staticPlot: true };
const PAUSED_PLOT_CONFIG = { ...PLOT_CONFIG, scrollZoom: true };
const windowInput = byId("window-seconds");
const pauseButton = byId("plot-pause");
const twinToggle = byId("twin-toggle");
let windowSeconds = Number(windowInput.value);
let drawnRevision = -1;
let drawnWindow = windowSeconds;
let redraws = 0;
let paused = false;
/** Whether the operator set the twin toggle (else it follows whether a twin is present). */
let twinToggleSet = false;

/** The measured traces, and the twin's predictions when shown; `series(channel)`. */
function tracesOf(series) {
  const traces = signalTraces(series, { color: TRACE_COLOR });
  if (twinToggle.checked) traces.push(...predictedTraces(series, { color: TWIN_COLOR }));
  return traces;
}

windowInput.addEventListener("change", () => {
  const seconds = Number(windowInput.value);
  if (seconds >= 1 && seconds <= LONGEST_WINDOW_S) windowSeconds = seconds;
  else windowInput.value = windowSeconds;
  if (paused) drawPaused();
});

Plotly.newPlot(plot, [], layout, LIVE_PLOT_CONFIG);

function draw() {
  if (!paused && (samples.revision !== drawnRevision || windowSeconds !== drawnWindow)) {
    const widthPx = plot.clientWidth - layout.margin.l - layout.margin.r;
    const shownSamples = samples.envelope(windowSeconds, Math.max(1, widthPx / PX_PER_SLICE));
    layout.xaxis.autorange = false;
    layout.xaxis.range = shownSamples.range;
    layout.datarevision = samples.revision;
    Plotly.react(plot, tracesOf((channel) => shownSamples[channel]), layout, LIVE_PLOT_CONFIG);
    drawnRevision = samples.revision;
    drawnWindow = windowSeconds;
    redraws += 1;
    Object.assign(plot.dataset, {
      latestT: shownSamples.range[1],
      samplesReceived: samples.received,
      samplesDecimated: samples.decimated,
      nextIndex: samples.nextIndex,
      twinShown: String(twinToggle.checked),
    });
  }
  requestAnimationFrame(draw);
}
requestAnimationFrame(draw);

/** The window as it is now, every sample (copied: the stream goes on filling the store). */
function drawPaused() {
  const { start, end, range } = samples.lastSeconds(windowSeconds);
  const t = samples.t.slice(start, end);
  const traces = tracesOf((channel) => ({ x: t, y: samples.values[channel].slice(start, end) }));
  const pausedLayout = signalLayout({ xTitle: "t [s] on the loop clock (paused)" });
  Object.assign(pausedLayout, {
    hovermode: "x unified",
    hoversubplots: "axis",
    hoverlabel: { bgcolor: "rgba(255, 255, 255, 0.92)" },
    dragmode: "zoom",
  });
  Object.assign(pausedLayout.xaxis, {
    range,
    autorange: false,
    showspikes: true,
    spikemode: "across",
    spikesnap: "cursor",
    spikethickness: 1,
  });
  Plotly.react(plot, traces, pausedLayout, PAUSED_PLOT_CONFIG);
  plot.dataset.paused = "true";
}

pauseButton.addEventListener("click", () => {
  paused = !paused;
  pauseButton.textContent = paused ? "Resume" : "Pause";
  pauseButton.setAttribute("aria-pressed", String(paused));
  byId("plot-mode").textContent = paused
    ? "paused: drag to zoom, double-click to zoom out, hover to read the values"
    : "live";
  if (paused) {
    drawPaused();
  } else {
    plot.dataset.paused = "false";
    Plotly.react(plot, [], layout, LIVE_PLOT_CONFIG);
    drawnRevision = -1;
  }
});

twinToggle.addEventListener("change", () => {
  twinToggleSet = true;
  drawnRevision = -1;
  if (paused) drawPaused();
});

setInterval(() => {
  byId("health-redraws").textContent = paused ? "paused" : `${redraws} /s`;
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

/** The loop's speed as the status says it: 1 real time, N×, or as fast as it can. */
function speedText(speed) {
  if (speed === 1) return "real time";
  return speed === "max" ? "max (as fast as the CPU allows)" : `${speed}× real time`;
}

function onStatus(status) {
  const previous = liveStatus;
  liveStatus = status;
  document.body.dataset.statusFrames = Number(document.body.dataset.statusFrames ?? 0) + 1;
  showEstop(status.estop, status.estop_reason);
  byId("health-backend").textContent = status.backend;
  byId("health-plant").textContent = status.plant ?? "the rig";
  byId("health-speed").textContent = speedText(status.speed);
  byId("health-worker").textContent = status.worker_alive
    ? status.enabled
      ? "running, output enabled"
      : "running, output off"
    : `dead${status.worker_death ? `: ${status.worker_death.reason ?? ""}` : ""}`;
  byId("health-lateness").textContent = formatMs(status.timing?.lateness_p99_ms);
  byId("health-overruns").textContent = status.timing?.overruns ?? "–";
  if (previous && status.estop !== previous.estop) {
    // A latched E-stop ends what "run N started" said; a reset ends the errors before it.
    const isError = message.className === "message" && message.textContent !== "";
    if (messageTopic === "run" || (!status.estop && isError)) clearMessage();
  }
  showController(status.controller);
  // Another plant (PUT /api/plant, the Payloads page) is judged anew: its name is the verdict's.
  if (previous && status.plant !== previous.plant) schedulePreflight();
  showRun(status.active_run);
  showLoopState(status);
  showTwin(status.twin);
}

/** The twin's state: its model and residuals, the toggle (on by default once a twin is
 *  present), and a mismatch notice naming the signals that left the prediction. */
function showTwin(twin) {
  const present = Boolean(twin);
  twinToggle.disabled = !present;
  if (!twinToggleSet && twinToggle.checked !== present) {
    twinToggle.checked = present;
    drawnRevision = -1;
  }
  byId("health-twin").textContent = present
    ? `${twin.model}${twin.residual_rms ? ` · residual ${residualText(twin.residual_rms)}` : ""}`
    : "none";
  const notice = byId("twin-notice");
  const mismatch = present && Boolean(twin.mismatch);
  notice.hidden = !mismatch;
  notice.textContent = mismatch ? mismatchText(twin) : "";
  notice.dataset.signals = mismatch ? mismatchedSignals(twin).join(",") : "";
}

connectLive({
  onState: onConnection,
  onFrame: (frame) => {
    if (frame.type === "samples") onSamples(frame);
    else if (frame.type === "status") onStatus(frame);
  },
});

// -- controller, gains, pre-flight ---------------------------------------------------------

const typeSelect = byId("controller-type");
const sliders = new GainSliders(byId("gains"), changeGain);
let gainRanges = {};
let gainChoices = {};
let shownType = null;
const choicesBox = byId("choices");
const pendingGains = {};
let gainRequest = null;

/** Sends gain changes one request at a time, the newest values of all moved gains. */
function changeGain(name, value) {
  pendingGains[name] = value;
  gainRequest ??= sendPendingGains();
  schedulePreflight();
}

async function sendPendingGains() {
  while (Object.keys(pendingGains).length > 0) {
    const body = { ...pendingGains };
    for (const name of Object.keys(body)) delete pendingGains[name];
    const what = Object.entries(body)
      .map(([name, value]) => `${name} ${typeof value === "string" ? value : formatNumber(value)}`)
      .join(", ");
    try {
      const applied = await sendConfirmingForce(what, (force) =>
        control("PATCH", "/api/controller/gains", force ? { ...body, force } : body),
      );
      if (applied) {
        inform(`${applied.type} gains applied`);
        // A newer value moved meanwhile stays shown: it is sent next.
        if (Object.keys(pendingGains).length === 0) {
          sliders.show(applied.gains, { force: true });
          showChoices(applied.gains);
        }
      } else {
        inform(`${what} not applied`);
        sliders.show(liveStatus?.controller?.gains, { force: true });
        showChoices(liveStatus?.controller?.gains);
      }
    } catch (error) {
      report(error);
      sliders.show(liveStatus?.controller?.gains, { force: true });
      showChoices(liveStatus?.controller?.gains);
    }
  }
  gainRequest = null;
  schedulePreflight();
}

/** Resolves once every gain typed or moved so far has been answered by the server. */
async function gainsSent() {
  while (gainRequest !== null) await gainRequest;
}

function showController(controller) {
  if (!controller || !gainRanges[controller.type]) return;
  if (controller.type !== shownType) {
    shownType = controller.type;
    typeSelect.value = controller.type;
    sliders.build(gainRanges[controller.type], controller.gains);
    buildChoices(gainChoices[controller.type] ?? {}, controller.gains);
    schedulePreflight();
  } else if (gainRequest === null) {
    sliders.show(controller.gains);
    showChoices(controller.gains);
    // Gains changed elsewhere (another tab, a script): their verdict too. Not postponing
    // one already due: status frames that come faster than the debounce (a loaded machine
    // delivers them in bursts) would otherwise put the first verdict off for ever.
    if (preflightTimer === null && JSON.stringify(shownGains()) !== analysedGains) schedulePreflight();
  }
  showLqrGain(controller);
}

/** How a choice gain is shown: the reference shaper (every controller's) first, its kinds
 *  as the literature writes them. */
const CHOICE_LOOK = {
  shaper: { title: "Reference shaper", text: (n) => (n === "none" ? n : n.toUpperCase()) },
};

/** The gains that are one of a few names (the reference shaper, the LQR's observer): a
 *  select each, the first name the default; a change is sent like a slider's. */
function buildChoices(choices, gains) {
  const entries = Object.entries(choices);
  entries.sort(([a], [b]) => Number(b in CHOICE_LOOK) - Number(a in CHOICE_LOOK));
  const fields = entries.map(([name, names]) => {
    const field = choiceField(name, names, gains?.[name], CHOICE_LOOK[name]);
    const select = field.querySelector("select");
    select.addEventListener("change", () => changeGain(name, select.value));
    return field;
  });
  choicesBox.replaceChildren(...fields);
}

function showChoices(gains) {
  for (const select of choicesBox.querySelectorAll("select[data-gain]")) {
    select.value = gains?.[select.dataset.gain] ?? select.options[0].value;
  }
}

/** The gains as shown: the sliders' values and the choices'. */
function shownGains() {
  const values = sliders.values();
  for (const select of choicesBox.querySelectorAll("select[data-gain]")) {
    values[select.dataset.gain] = select.value;
  }
  return values;
}

async function selectController(spec, what) {
  const selected = await sendConfirmingForce(what, (force) =>
    control("PUT", "/api/controller", force ? { ...spec, force } : spec),
  );
  if (selected === null) {
    inform(`${what} not applied`);
    typeSelect.value = shownType;
    return;
  }
  inform(`${what} applied`);
  shownType = null; // rebuilt with the gains selected
  showController(selected);
}

typeSelect.addEventListener("change", () => {
  selectController({ type: typeSelect.value }, `controller ${typeSelect.value}`).catch((error) => {
    report(error);
    typeSelect.value = shownType;
  });
});

// The verdict of the gains as shown, beside them: sent a moment after they stop changing,
// only the newest answer shown.
const verdictBox = byId("preflight");
let preflightTimer = null;
let preflightSequence = 0;
let analysedGains = null;

function schedulePreflight() {
  clearTimeout(preflightTimer);
  preflightTimer = setTimeout(runPreflight, PREFLIGHT_DEBOUNCE_MS);
}

async function runPreflight() {
  preflightTimer = null;
  if (shownType === null) return;
  const sequence = ++preflightSequence;
  const gains = shownGains();
  analysedGains = JSON.stringify(gains);
  let result;
  try {
    result = await preflight(gains);
  } catch (error) {
    result = { verdict: "not analysable", detail: error.message, analysis: null };
  }
  if (sequence !== preflightSequence) return;
  verdictBox.className = `verdict ${result.verdict === "stable" ? "ok" : result.verdict === "predicted unstable" ? "bad" : "warn"}`;
  verdictBox.dataset.verdict = result.verdict;
  verdictBox.title = result.detail ?? "";
  verdictBox.textContent = verdictText(result);
}

// A token entered (or forgotten) changes what the pre-flight may say: ask again.
onTokenChange(() => schedulePreflight());

// The LQR's state feedback as the loop runs it (the status's `controller.K`): the K applied
// as a gain, or the one the live LQR designed on the worker's model.
const kBox = byId("lqr-k");

function showLqrGain(controller) {
  kBox.hidden = controller.type !== "lqr";
  if (controller.type !== "lqr" || !controller.K) return;
  writeK(controller.K, controller.gains.K ? "applied K" : "K designed by the live LQR (Eq 4-4)");
}

function writeK(K, title) {
  const shown = K.map((k) => formatNumber(Math.abs(k) < 1e-12 ? 0 : k));
  kBox.textContent = `${title}: [${shown.join(", ")}]`;
  kBox.dataset.k = JSON.stringify(K);
}

// -- presets -----------------------------------------------------------------------------

const presetSelect = byId("preset-select");
let presets = [];

async function loadPresets(selectName = null) {
  presets = await get("/api/presets");
  presetSelect.replaceChildren(
    ...presets.map((p) => new Option(`${p.name} (${p.controller_type})`, String(p.id))),
  );
  if (selectName !== null) {
    presetSelect.value = String(presets.find((p) => p.name === selectName)?.id ?? "");
  }
  byId("preset-apply").disabled = presets.length === 0 || inRecovery();
}

byId("preset-apply").addEventListener("click", async () => {
  const preset = presets.find((p) => String(p.id) === presetSelect.value);
  if (!preset) return;
  try {
    await gainsSent();
    await selectController({ type: preset.controller_type, ...preset.gains }, `preset ${preset.name}`);
  } catch (error) {
    report(error);
  }
});

byId("preset-save").addEventListener("click", async () => {
  const nameInput = byId("preset-name");
  const name = nameInput.value.trim();
  if (!name) {
    report("preset name: enter a name to save the live gains under");
    nameInput.focus();
    return;
  }
  try {
    await gainsSent();
    const live = await get("/api/controller");
    await post("/api/presets", { name, controller_type: live.type, gains: live.gains });
    await loadPresets(name);
    nameInput.value = "";
    inform(`preset ${name} saved (${live.type})`);
  } catch (error) {
    report(error);
  }
});

async function loadControllers() {
  const controllers = await get("/api/controllers");
  gainRanges = Object.fromEntries(controllers.map((c) => [c.type, c.gains]));
  gainChoices = Object.fromEntries(controllers.map((c) => [c.type, c.choices ?? {}]));
  typeSelect.replaceChildren(
    ...controllers.map((c) => new Option(c.type.toUpperCase(), c.type)),
  );
  const status = await get("/api/status");
  liveStatus ??= status;
  showController(status.controller);
}

// -- runs, Home, the loop's state --------------------------------------------------------

const startButton = byId("run-start");
const stopButton = byId("run-stop");
const homeButton = byId("home");
const referenceType = byId("reference-type");
const periodInput = byId("reference-period");
const runState = byId("run-state");
let activeRunId = null;
let activeRunLabel = null;
let homeRequest = false;
const startAngles = new Map();

const inRecovery = () => Boolean(liveStatus?.recovery);

function angleText(runId) {
  const angle = startAngles.get(runId);
  return angle === undefined || angle === null ? "" : `, started at ${angle.toFixed(1)}°`;
}

/** Asks for the stored run until it has its first sample's angle. */
async function fetchStartAngle(runId) {
  if (startAngles.get(runId) !== undefined) return;
  startAngles.set(runId, null);
  try {
    const run = await get(`/api/runs/${runId}`);
    if (run.start_angle_deg === null || run.start_angle_deg === undefined) {
      startAngles.delete(runId);
    } else {
      startAngles.set(runId, run.start_angle_deg);
    }
  } catch {
    startAngles.delete(runId);
  }
}

function showRun(reported) {
  // A run whose end was reported never shows as running again (a status that trails).
  const activeRun = String(reported?.id) === runState.dataset.endedRun ? null : reported;
  const ended = activeRunId !== null && activeRun?.id !== activeRunId ? activeRunId : null;
  activeRunId = activeRun?.id ?? null;
  activeRunLabel = activeRun?.label ?? null;
  if (ended !== null) reportEnd(ended);
  if (activeRunId !== null) {
    fetchStartAngle(activeRunId);
    const homing = liveStatus?.homing ? ", homing first" : "";
    runState.classList.remove("bad", "warn");
    delete runState.dataset.verdict;
    runState.textContent = `run ${activeRunId}${activeRunLabel ? ` “${activeRunLabel}”` : ""} running${homing}${angleText(activeRunId)}`;
  } else if (ended === null && !runState.dataset.endedRun) {
    runState.textContent = "";
  }
  updateControls();
}

/** Says on the run's line how the run that just ended ended and where it started; the
 *  "run N started" message goes. */
async function reportEnd(runId) {
  runState.dataset.endedRun = String(runId);
  try {
    let run = await get(`/api/runs/${runId}`);
    // The stored record may trail the stream by a moment: ask until it has its end.
    for (let tries = 0; run.status === "running" && tries < END_RECORD_TRIES; tries += 1) {
      await new Promise((resolve) => setTimeout(resolve, END_RECORD_RETRY_MS));
      run = await get(`/api/runs/${runId}`);
    }
    startAngles.set(runId, run.start_angle_deg ?? null);
    const text = `run ${runId} ${run.status}${run.reason ? `: ${run.reason}` : ""}${angleText(runId)}`;
    const findings = run.findings?.length ? `: ${run.findings.join("; ")}` : "";
    runState.textContent = `${text}. Verdict ${run.verdict}${findings}.`;
    runState.dataset.verdict = run.verdict ?? "";
    runState.classList.toggle("bad", run.verdict === "failed");
    runState.classList.toggle("warn", run.verdict === "missed");
    if (messageTopic === "run") clearMessage(); // the run's line says how it ended
  } catch (error) {
    report(error);
  }
}

const LOOP_STATES = {
  homing: "Homing: bringing the arm to 0° (≤ 2 A).",
  holding: "Holding the run's final reference until the arm is still.",
};

function showLoopState(status) {
  const box = byId("loop-state");
  let text = "";
  if (status.recovery) {
    text = `Recovery: only Home is allowed (≤ 1 A, back inside the soft limits). ${status.recovery}`;
  } else if (status.homing || homeRequest) {
    text = LOOP_STATES.homing;
  } else if (status.holding) {
    text = LOOP_STATES.holding;
  }
  box.hidden = text === "";
  box.textContent = text;
  box.className = `loop-state${status.recovery ? " recovery" : ""}`;
  box.dataset.state = status.recovery
    ? "recovery"
    : status.homing || homeRequest
      ? "homing"
      : status.holding
        ? "holding"
        : "";
  updateControls();
}

/** Which controls act now: in recovery only Home; during a run Stop; else Start and Home
 *  (with the E-stop latched the server says why they are refused). */
function updateControls() {
  const recovery = inRecovery();
  const running = activeRunId !== null;
  const homing = homeRequest || Boolean(liveStatus?.homing);
  startButton.disabled = recovery || running || homing;
  stopButton.disabled = recovery || !running;
  homeButton.disabled = running || homing;
  typeSelect.disabled = recovery;
  sliders.setDisabled(recovery);
  for (const select of choicesBox.querySelectorAll("select")) select.disabled = recovery;
  for (const id of ["preset-save", "preset-select"]) byId(id).disabled = recovery;
  byId("preset-apply").disabled = recovery || presets.length === 0;
}

referenceType.addEventListener("change", () => {
  periodInput.disabled = referenceType.value === "step";
});
periodInput.disabled = referenceType.value === "step";

/** The number typed in `id`, or an Error naming the field (an empty box is not a 0). */
function numberIn(id, name, check = () => true, rule = "a number") {
  const input = byId(id);
  const value = Number(input.value);
  if (input.value.trim() === "" || !Number.isFinite(value) || !check(value)) {
    input.focus();
    throw new Error(`${name}: enter ${rule}${input.value.trim() === "" ? " (the box is empty)" : ""}`);
  }
  return value;
}

function runRequest() {
  const periodic = referenceType.value !== "step";
  return {
    reference: {
      type: referenceType.value,
      amplitude_deg: numberIn("reference-amplitude", "amplitude", () => true, "the amplitude in degrees"),
      period_s: periodic ? numberIn("reference-period", "period", (v) => v > 0, "a period > 0 s") : null,
    },
    duration_s: numberIn("run-duration", "duration", (v) => v > 0 && v <= 3600, "a duration in (0, 3600] s"),
    label: byId("run-label").value.trim() || null,
    tags: byId("run-tags")
      .value.split(",")
      .map((tag) => tag.trim())
      .filter(Boolean),
    home_first: byId("home-first").checked,
  };
}

startButton.addEventListener("click", async () => {
  let body;
  try {
    body = runRequest();
  } catch (error) {
    report(error);
    return;
  }
  try {
    // The run uses the live controller: the gains typed before Start reach it first.
    await gainsSent();
    const run = await sendConfirmingForce("the live controller", (force) =>
      control("POST", "/api/runs", force ? { ...body, force } : body),
    );
    if (run === null) {
      inform("run not started");
      return;
    }
    delete runState.dataset.endedRun;
    inform(`run ${run.id} started${body.home_first ? " (homing first)" : ""}`, "run");
    if (run.start_angle_deg !== undefined && run.start_angle_deg !== null) {
      startAngles.set(run.id, run.start_angle_deg);
    }
    if (activeRunId !== run.id) showRun({ id: run.id, label: run.label });
  } catch (error) {
    report(error);
  }
});

stopButton.addEventListener("click", async () => {
  try {
    const run = await control("POST", `/api/runs/${activeRunId}/stop`);
    inform(`run ${run.id} ${run.status}`, "run");
    showRun(null);
  } catch (error) {
    report(error);
  }
});

homeButton.addEventListener("click", async () => {
  homeRequest = true;
  if (liveStatus) showLoopState(liveStatus);
  clearMessage(); // the loop's state says it is homing
  try {
    const home = await control("POST", "/api/home");
    inform(
      `home: ${formatNumber(home.angle_deg)}° at ${formatNumber(home.speed_rad_s)} rad/s after ${formatNumber(home.elapsed_s)} s`,
      "home",
    );
  } catch (error) {
    report(`home refused: ${error.message}`, "home");
  } finally {
    homeRequest = false;
    if (liveStatus) showLoopState(liveStatus);
  }
});

loadControllers().catch(report);
loadPresets().catch(report);

