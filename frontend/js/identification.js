// Identification page: launch an experiment (kind, its parameters with the thesis's
// defaults, a payload label), follow its progress (GET /api/identifications/{id}) with a
// progress bar and its signals live from the /ws/live stream, cancel it; the stored
// identifications with their plans, each linking to its result (a failed one with its
// reason). Coming back to the page (reload, navigation) follows the running one again.

import { control, get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import { recordLive } from "./live-recorder.js";
import { identificationPlan, statusBadge } from "./run-format.js";

const POLL_MS = 400;
const LISTED = 50;
const LIVE_WINDOW_S = 20;
const ACTIVE = new Set(["running", "analysing"]);

/** Each kind's parameters, defaults as API.md gives them (the thesis's). */
export const KIND_PARAMS = {
  rigid: {
    hint: "Closed loop, PD kp/kd on a square-wave reference 0 → amplitude → 0 (Algorithm I).",
    params: [
      ["amplitude_deg", 100, "amplitude [deg]"],
      ["period_s", 10, "period [s]"],
      ["periods", 4, "periods"],
      ["kp", 1.3, "kp [A/rad]"],
      ["kd", 0.62, "kd [A·s/rad]"],
      ["max_frequency_hz", 1.0, "highest harmonic [Hz]"],
      ["settle_periods", 1, "settling periods"],
    ],
  },
  strain: {
    hint: "Open loop stepped sine currents, log-spaced (Algorithm II).",
    params: [
      ["f_min_hz", 0.5, "lowest frequency [Hz]"],
      ["f_max_hz", 60, "highest frequency [Hz]"],
      ["points", 80, "frequencies"],
      ["amplitude_a", 4, "amplitude [A]"],
      ["periods", 4, "periods each"],
      ["settle_s", 3, "settling [s]"],
      ["base_modes", 3, "base-strain modes"],
      ["second_modes", 2, "second-strain modes"],
    ],
  },
  multisine: {
    hint: "Open loop Schroeder multisine: the strain responses in a fraction of the time.",
    params: [
      ["f_min_hz", 0.5, "lowest frequency [Hz]"],
      ["f_max_hz", 60, "highest frequency [Hz]"],
      ["components", 60, "components"],
      ["period_s", 2, "period [s]"],
      ["periods", 4, "periods"],
      ["settle_periods", 2, "settling periods"],
      ["peak_a", 4, "peak current [A]"],
      ["base_modes", 3, "base-strain modes"],
      ["second_modes", 2, "second-strain modes"],
    ],
  },
  friction: {
    hint: "Open loop slow current ramps 0 → +peak → 0 → −peak → 0: breakaway and kinetic currents.",
    params: [
      ["peak_a", 0.8, "peak current [A]"],
      ["rate_a_per_s", 0.02, "ramp rate [A/s]"],
      ["rest_s", 2, "rest [s]"],
      ["settle_s", 2, "settling [s]"],
    ],
  },
};

const byId = (id) => document.getElementById(id);
const message = byId("message");
const kindSelect = byId("ident-kind");
let followed = null;
let pollTimer = null;
let liveRecording = false;
/** The stream's samples while the followed identification's experiment runs. */
const samples = recordLive({
  plot: byId("ident-live-plot"),
  windowS: LIVE_WINDOW_S,
  recording: () => liveRecording,
  shown: () => !byId("ident-live").hidden,
  onState: (state) => {
    byId("ident-live-state").textContent = state;
  },
});

function report(error) {
  message.classList.remove("ok");
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

function showParams() {
  const spec = KIND_PARAMS[kindSelect.value];
  byId("kind-hint").textContent = spec.hint;
  const fields = spec.params.map(([name, value, title]) => {
    const label = document.createElement("label");
    label.className = "field";
    label.textContent = title;
    const input = document.createElement("input");
    input.name = name;
    input.type = "number";
    input.step = "any";
    input.value = value;
    input.dataset.param = name;
    label.append(input);
    return label;
  });
  byId("kind-params").replaceChildren(...fields);
}

function request() {
  const body = { kind: kindSelect.value };
  const label = byId("ident-label").value.trim();
  if (label) body.payload_label = label;
  for (const input of byId("kind-params").querySelectorAll("input[data-param]")) {
    if (input.value.trim() === "") continue;
    body[input.dataset.param] = Number(input.value);
  }
  return body;
}

const seconds = (s) => (s === null || s === undefined ? "–" : `${Number(s).toFixed(1)} s`);

const planOf = (ident) => identificationPlan({ kind: ident.kind, ...ident.config });
const resultHref = (ident) => `/identification-result.html?id=${ident.id}`;

function showProgress(ident) {
  byId("ident-progress-box").hidden = false;
  byId("ident-title").textContent = `identification ${ident.id} · ${ident.kind} · ${ident.payload_label}`;
  byId("ident-plan").textContent = planOf(ident);
  liveRecording = ident.status === "running";
  byId("ident-live").hidden = !liveRecording && samples.length === 0;
  statusBadge(byId("ident-status"), ident);
  const progress = byId("ident-progress");
  const { fraction, elapsed_s: elapsed, eta_s: eta } = ident.progress;
  if (ident.status === "analysing") progress.removeAttribute("value");
  else progress.value = fraction;
  byId("ident-progress-text").textContent =
    ident.status === "running"
      ? `${(100 * fraction).toFixed(0)} % · ${seconds(elapsed)} elapsed · ${seconds(eta)} left`
      : ident.status === "analysing"
        ? `experiment done (${seconds(ident.experiment_s)}); analysing in the process pool…`
        : ident.rejection_reasons
          ? ident.rejection_reasons.join(" ")
          : ident.error
          ? elapsed === null
            ? ident.error
            : `${ident.error} (after ${seconds(elapsed)}, ${(100 * fraction).toFixed(0)} %)`
          : `experiment ${seconds(ident.experiment_s)}, analysis ${seconds(ident.analysis_s)}`;
  const link = byId("ident-result-link");
  link.href = resultHref(ident);
  link.hidden = !["completed", "rejected", "failed", "cancelled"].includes(ident.status);
  link.textContent =
    ident.status === "completed"
      ? "Open the result →"
      : `Open the result (${ident.status}: ${ident.error ?? ident.rejection_reasons?.[0] ?? "no reason given"}) →`;
  byId("ident-cancel").disabled = ident.status !== "running";
  byId("ident-start").disabled = ACTIVE.has(ident.status);
}

async function poll() {
  pollTimer = null;
  if (followed === null) return;
  const ident = await get(`/api/identifications/${followed}`);
  showProgress(ident);
  if (ACTIVE.has(ident.status)) {
    pollTimer = setTimeout(() => poll().catch(report), POLL_MS);
  } else {
    await listIdentifications();
  }
}

function follow(id) {
  if (id !== followed) samples.clear();
  followed = id;
  const url = new URL(location.href);
  url.searchParams.set("follow", id);
  history.replaceState(null, "", url);
  if (pollTimer) clearTimeout(pollTimer);
  poll().catch(report);
}

async function launch(event) {
  event.preventDefault();
  message.textContent = "";
  const ident = await control("POST", "/api/identifications", request());
  showProgress(ident);
  follow(ident.id);
  await listIdentifications();
}

async function cancel() {
  if (followed === null) return;
  const ident = await control("POST", `/api/identifications/${followed}/cancel`);
  showProgress(ident);
}

/** The id cell: a link to the result (completed, failed or cancelled: the page gives the
 *  reason) or, while active, to following it here. */
function idCell(ident) {
  const cell = document.createElement("td");
  const link = document.createElement("a");
  link.textContent = ident.id;
  if (ACTIVE.has(ident.status)) {
    link.href = "#";
    link.addEventListener("click", (e) => {
      e.preventDefault();
      follow(ident.id);
    });
  } else {
    link.href = resultHref(ident);
  }
  cell.append(link);
  return cell;
}

function statusCell(ident) {
  const cell = document.createElement("td");
  const badge = document.createElement("span");
  statusBadge(badge, ident);
  cell.append(badge);
  const why = ident.error ?? ident.rejection_reasons?.join(" ");
  if (why) {
    const reason = document.createElement("a");
    reason.className = "ident-reason";
    reason.href = resultHref(ident);
    reason.textContent = why;
    cell.append(" ", reason);
  }
  return cell;
}

async function listIdentifications() {
  const page = await get(`/api/identifications?limit=${LISTED}`);
  const rows = page.items.map((ident) => {
    const row = document.createElement("tr");
    row.dataset.identId = ident.id;
    const text = (value, className = "") => {
      const cell = document.createElement("td");
      cell.textContent = value;
      if (className) cell.className = className;
      return cell;
    };
    row.append(
      idCell(ident),
      text(ident.kind),
      text(planOf(ident), "ident-plan"),
      text(ident.payload_label),
      statusCell(ident),
      text(ident.experiment_s === null ? "–" : ident.experiment_s.toFixed(1), "number"),
      text(ident.analysis_s === null ? "–" : ident.analysis_s.toFixed(1), "number"),
      text(new Date(ident.created_at).toLocaleString()),
    );
    return row;
  });
  byId("ident-table").querySelector("tbody").replaceChildren(...rows);
  return page.items;
}


kindSelect.addEventListener("change", showParams);
byId("launch-form").addEventListener("submit", (e) => launch(e).catch(report));
byId("ident-cancel").addEventListener("click", () => cancel().catch(report));
showParams();

listIdentifications()
  .then((items) => {
    const asked = new URLSearchParams(location.search).get("follow");
    const running = items.find((i) => ACTIVE.has(i.status));
    if (asked) follow(Number(asked));
    else if (running) follow(running.id);
  })
  .catch(report);
