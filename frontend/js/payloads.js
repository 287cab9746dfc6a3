// Payload comparison: Tables 2-1…2-3 (G_1, G_2 modes, G_3 modes) rebuilt from the models
// the API offers (thesis and identified, GET /api/models) and Figure 2-32 (G_1's Bode for
// each model). An operator can make a model the simulator's plant (PUT /api/plant).

import { control, get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import { PLOT_CONFIG, bodeLayout, bodeTraces, logspace, secondOrder } from "./freq.js";
import { fillTable } from "./run-format.js";

const COLORS = ["#1d232b", "#1f6feb", "#1a7f37", "#cf222e", "#8250df", "#bf8700", "#0598bc", "#e16f24"];
const byId = (id) => document.getElementById(id);
const message = byId("message");

function report(error) {
  message.classList.remove("ok");
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

const fmt = (v, digits = 4) => (v === null || v === undefined ? "–" : Number(v).toPrecision(digits));

const fill = (tableId, head, rows) => fillTable(byId(tableId), head, rows);

function modeCells(modes, n) {
  return Array.from({ length: n }, (_, i) => {
    const m = modes[i];
    return m ? `${fmt(m.frequency_hz, 3)} / ${fmt(m.damping, 3)} / ${fmt(m.gain, 3)}` : "–";
  });
}

function nameCell(model, plant) {
  const span = document.createElement("span");
  span.textContent = model.id;
  if (model.id === plant) span.append(" (simulated plant)");
  return span;
}

function plantButton(model, plant) {
  const button = document.createElement("button");
  button.type = "button";
  button.textContent = model.id === plant ? "simulated" : "Simulate";
  button.disabled = model.id === plant;
  button.addEventListener("click", () =>
    control("PUT", "/api/plant", { model: model.id })
      .then(() => {
        message.classList.add("ok");
        message.textContent = `the simulator now runs ${model.id}`;
        return show();
      })
      .catch(report),
  );
  return button;
}

async function show() {
  const [models, plantInfo] = await Promise.all([get("/api/models"), get("/api/plant")]);
  const plant = plantInfo.model;
  byId("plant-state").textContent = plant ? `simulated plant: ${plant}` : "real rig";
  const source = (part) => (part.source ? ` (${part.source})` : "");
  fill(
    "table-g1",
    ["model", "b1", "a2", "a3", "source", ...(plant ? [""] : [])],
    models.map((m) => [
      nameCell(m, plant),
      fmt(m.rigid.b1),
      fmt(m.rigid.a2),
      fmt(m.rigid.a3),
      m.rigid.source ?? "",
      ...(plant ? [plantButton(m, plant)] : []),
    ]),
  );
  fill(
    "table-friction",
    ["model", "breakaway [A]", "kinetic [A]", "viscous [A/(rad/s)]", "source"],
    models.map((m) => [
      m.id,
      fmt(m.friction.breakaway_a, 3),
      fmt(m.friction.kinetic_a, 3),
      fmt(m.friction.viscous_a_per_rad_s, 3),
      m.friction.source + (m.identifications.friction ? ` (identification ${m.identifications.friction})` : ""),
    ]),
  );
  const n2 = Math.max(...models.map((m) => m.base_modes.length));
  const n3 = Math.max(...models.map((m) => m.second_modes.length));
  fill(
    "table-g2",
    ["model", ...Array.from({ length: n2 }, (_, i) => `mode ${i + 1}`), "source"],
    models.map((m) => [m.id, ...modeCells(m.base_modes, n2), (m.base_modes[0]?.source ?? "") + ""]),
  );
  fill(
    "table-g3",
    ["model", ...Array.from({ length: n3 }, (_, i) => `mode ${i + 1}`), "source"],
    models.map((m) => [m.id, ...modeCells(m.second_modes, n3), source(m.second_modes[0] ?? {}).trim()]),
  );
  const f = logspace(0.02, 5);
  const traces = models.flatMap((m, i) =>
    bodeTraces(f, (x) => secondOrder(m.rigid, x, null), {
      name: m.id,
      color: COLORS[i % COLORS.length],
      dash: m.source === "thesis" ? "solid" : "dash",
    }),
  );
  Plotly.newPlot(byId("g1-plot"), traces, bodeLayout("G_1 of each payload model (Figure 2-32)"), PLOT_CONFIG);
  document.body.dataset.ready = "true";
}

show().catch(report);
