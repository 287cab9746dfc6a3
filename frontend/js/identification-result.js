// Result of one identification (?id=3): Bode magnitude and phase with the measured points
// and the fitted curves — G_1 first vs second order (Figure 2-7) and the closed-loop
// confirmation (Figure 2-9) for a rigid one, the fitted modes of G_2 / G_3 (Figures
// 2-14…2-23) for strain and multisine — and the parameters beside the thesis's.

import { control, get } from "./api.js";
import { followEstop, mountHeader } from "./header.js";
import { identificationPlan, statusBadge } from "./run-format.js";
import {
  PLOT_CONFIG,
  bodeLayout,
  bodeTraces,
  firstOrder,
  logspace,
  modes,
  pointTraces,
  secondOrder,
} from "./freq.js";

const COLORS = { measured: "#1d232b", first: "#cf222e", second: "#1f6feb", comp: "#1a7f37", thesis: "#8c959f" };
/** Eq 2-6 (the thesis's first-order G_1, 0 g) and Eq 2-19 (friction). */
const THESIS_FIRST_ORDER = { b1: 2.0817, a1: 0.8746 };
const THESIS_FRICTION = { breakaway_a: 0.32, kinetic_a: 0.22 };

const byId = (id) => document.getElementById(id);
const message = byId("message");

function report(error) {
  message.textContent = error?.message ?? String(error);
}

mountHeader(report);
followEstop();

const fmt = (v, digits = 4) =>
  v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toPrecision(digits);

/** A table: `head` cells, then rows of cells; numbers right-aligned. */
function table(title, head, rows) {
  const wrap = document.createElement("div");
  const h = document.createElement("h3");
  h.textContent = title;
  const t = document.createElement("table");
  t.className = "data";
  const headRow = document.createElement("tr");
  for (const name of head) {
    const th = document.createElement("th");
    th.textContent = name;
    if (name.startsWith("thesis")) th.className = "thesis number";
    else if (name !== head[0]) th.className = "number";
    headRow.append(th);
  }
  t.createTHead().append(headRow);
  const body = t.createTBody();
  for (const cells of rows) {
    const row = body.insertRow();
    cells.forEach((value, i) => {
      const td = row.insertCell();
      td.textContent = typeof value === "number" ? fmt(value) : value;
      if (i > 0) td.className = head[i]?.startsWith("thesis") ? "thesis number" : "number";
    });
  }
  wrap.append(h, t);
  return wrap;
}

function range(points, low = 0.5, high = 2) {
  const f = points.frequency_hz;
  return logspace(Math.min(...f) * low, Math.max(...f) * high);
}

function plot(panel, div, traces, title) {
  byId(panel).hidden = false;
  Plotly.newPlot(byId(div), traces, bodeLayout(title), PLOT_CONFIG);
}

function showRigid(ident, results) {
  const { frequency_response: fr, parameters: p, goodness: g, residuals: r } = results;
  const delay = ident.config.delay_samples ?? 0;
  const thesis = ident.thesis?.rigid;
  const f = range(fr.speed_response, 0.5, 3);
  const secondOrderFit = bodeTraces(f, (x) => secondOrder(p.second_order, x, undefined, delay), {
    name: "second-order fit",
    color: COLORS.second,
  });
  const measured = { name: "measured G_c (u → ω)", color: COLORS.measured, alignTo: secondOrderFit };
  const traces = [
    ...pointTraces(fr.speed_response, measured),
    ...bodeTraces(f, (x) => firstOrder(p.first_order, x, undefined, delay), {
      name: "first-order fit",
      color: COLORS.first,
      dash: "dash",
    }),
    ...secondOrderFit,
  ];
  if (p.friction_compensated) {
    traces.push(
      ...bodeTraces(f, (x) => secondOrder(p.friction_compensated, x, undefined, delay), {
        name: "friction-compensated fit",
        color: COLORS.comp,
        dash: "dot",
      }),
    );
  }
  if (thesis) {
    traces.push(
      ...bodeTraces(f, (x) => secondOrder(thesis, x, undefined, delay), {
        name: `thesis ${ident.thesis.payload_g} g`,
        color: COLORS.thesis,
        dash: "dashdot",
        width: 1.5,
      }),
    );
  }
  plot("plot-a-panel", "bode-a", traces, "G_1: first vs second order (Figure 2-7)");

  if (fr.angle_response && fr.closed_loop_predicted) {
    const lines = (points, name, color, dash) =>
      pointTraces(points, { name, color }).map((trace) => ({
        ...trace,
        mode: "lines+markers",
        line: { color, dash },
      }));
    plot(
      "plot-b-panel",
      "bode-b",
      [
        ...lines(fr.angle_response, "measured r → θ", COLORS.measured, "solid"),
        ...lines(fr.closed_loop_predicted, "predicted from the fit", COLORS.second, "dash"),
      ],
      "Closed loop, measured vs predicted (Figure 2-9)",
    );
  }

  const rows = [
    ["first order b1/(s+a1): b1", p.first_order.b1, ident.payload_g === 0 ? THESIS_FIRST_ORDER.b1 : "–"],
    ["first order: a1", p.first_order.a1, ident.payload_g === 0 ? THESIS_FIRST_ORDER.a1 : "–"],
  ];
  for (const [key, name] of [
    ["second_order", "second order b1/(s²+a2 s+a3)"],
    ["friction_compensated", "friction-compensated"],
  ]) {
    if (!p[key]) continue;
    for (const c of ["b1", "a2", "a3"]) rows.push([`${name}: ${c}`, p[key][c], thesis ? thesis[c] : "–"]);
  }
  const fits = ["first_order", "second_order"].map((key) => [
    key.replace("_", " "),
    g[key].residual,
    g[key].fit_percent,
    g[key].rms_magnitude_db,
    g[key].rms_phase_deg,
    String(g[key].n_points),
  ]);
  byId("param-tables").replaceChildren(
    table("G_1 (u → ω)", ["parameter", "identified", "thesis"], rows),
    table("Goodness of fit", ["fit", "residual", "fit %", "rms magnitude [dB]", "rms phase [deg]", "points"], fits),
    table("Other residuals", ["residual", "value"], [
      ["friction-compensated rms angle error [rad]", r.friction_compensated_rms_angle_error_rad],
      ["friction-compensated fit %", g.friction_compensated?.fit_percent ?? "–"],
      ["closed-loop rms error", r.closed_loop_rms_error],
      ...(p.friction_compensated?.friction
        ? [
            [
              "Coulomb u_C taken off [A]",
              `${p.friction_compensated.friction.kinetic_a} (${p.friction_compensated.friction.source})`,
            ],
            [
              "viscous K [A/(rad/s)]",
              `${p.friction_compensated.friction.viscous_a_per_rad_s} (${p.friction_compensated.friction.viscous_source})`,
            ],
          ]
        : []),
    ]),
  );
}

function modeRows(fitted, thesis) {
  const n = Math.max(fitted.length, thesis?.length ?? 0);
  return Array.from({ length: n }, (_, i) => {
    const a = fitted[i] ?? {};
    const b = thesis?.[i] ?? {};
    return [
      `mode ${i + 1}`,
      a.frequency_hz ?? "–",
      b.frequency_hz ?? "–",
      a.damping ?? "–",
      b.damping ?? "–",
      a.gain ?? "–",
      b.gain ?? "–",
    ];
  });
}

function showStrain(ident, results) {
  const { frequency_response: fr, parameters: p, goodness: g } = results;
  const delay = p.delay_samples ?? ident.config.delay_samples ?? 0;
  const thesis = ident.thesis;
  const parts = [
    ["base", "base_modes", "G_2: u → base strain", "plot-a-panel", "bode-a"],
    ["second", "second_modes", "G_3: u → second strain", "plot-b-panel", "bode-b"],
  ];
  const tables = [];
  for (const [key, modesKey, title, panel, div] of parts) {
    const points = fr[key];
    const f = range(points, 0.7, 1.5);
    const fit = bodeTraces(f, (x) => modes(p[modesKey], x, undefined, delay), {
      name: `${p[modesKey].length} fitted modes`,
      color: COLORS.second,
    });
    const traces = [...pointTraces(points, { name: "measured", color: COLORS.measured, alignTo: fit }), ...fit];
    if (thesis) {
      traces.push(
        ...bodeTraces(f, (x) => modes(thesis[modesKey], x, undefined, delay), {
          name: `thesis ${thesis.payload_g} g`,
          color: COLORS.thesis,
          dash: "dash",
          width: 1.5,
        }),
      );
    }
    plot(panel, div, traces, `${title} (Figures 2-14…2-23)`);
    const head = ["", "f [Hz]", "thesis f", "ζ", "thesis ζ", "gain A", "thesis A"];
    tables.push(table(`${title}: modes A ω²/(s²+2ζω s+ω²)`, head, modeRows(p[modesKey], thesis?.[modesKey])));
    const q = g[key];
    tables.push(
      table(`${title}: goodness`, ["", "residual", "fit %", "rms magnitude [dB]", "rms phase [deg]", "points"], [
        ["modes", q.residual, q.fit_percent, q.rms_magnitude_db, q.rms_phase_deg, String(q.n_points)],
      ]),
    );
  }
  byId("param-tables").replaceChildren(...tables);
}

function showFriction(results) {
  const p = results.parameters;
  const rows = [
    ["breakaway u_C [A]", p.breakaway_a, THESIS_FRICTION.breakaway_a],
    ["kinetic (moving) [A]", p.kinetic_a, THESIS_FRICTION.kinetic_a],
  ];
  const directions = (p.directions ?? []).map((d) => [
    d.direction > 0 ? "positive" : "negative",
    d.breakaway_a,
    d.kinetic_a,
  ]);
  byId("param-tables").replaceChildren(
    table("Friction (Eq 2-19)", ["parameter", "identified", "thesis"], rows),
    table("Per direction", ["direction", "breakaway [A]", "kinetic [A]"], directions),
  );
}

async function show() {
  const id = new URLSearchParams(location.search).get("id");
  if (!id) throw new Error("no identification given (?id=…)");
  const ident = await get(`/api/identifications/${id}`);
  document.title = `flexlab · identification ${ident.id}`;
  byId("result-title").textContent = `identification ${ident.id} · ${ident.kind} · ${ident.payload_label}`;
  statusBadge(byId("result-status"), ident);
  showVerdict(ident);
  byId("result-plan").textContent = identificationPlan({ kind: ident.kind, ...ident.config });
  byId("result-times").textContent = `experiment ${fmt(ident.experiment_s, 3)} s · analysis ${fmt(ident.analysis_s, 3)} s`;
  if (ident.run_id) {
    const link = byId("result-run");
    link.href = `/api/runs/${ident.run_id}/signals?format=csv`;
    link.hidden = false;
  }
  if (!ident.results) {
    message.textContent = ident.error
      ? `${ident.status}: ${ident.error}`
      : `not completed yet (${ident.status})`;
    return;
  }
  if (ident.kind === "rigid") showRigid(ident, ident.results);
  else if (ident.kind === "friction") showFriction(ident.results);
  else showStrain(ident, ident.results);
  document.body.dataset.ready = "true";
}

/** A rejected identification: the quality gate's reasons, and either when an operator
 *  accepted it or the button that does (after a confirm). */
function showVerdict(ident) {
  const box = byId("result-verdict");
  box.hidden = ident.status !== "rejected";
  if (box.hidden) return;
  const accepted = ident.accepted_at !== null;
  box.classList.toggle("accepted", accepted);
  byId("verdict-title").textContent = accepted
    ? "Rejected by the quality gate, accepted by an operator: offered as a model"
    : "Rejected by the quality gate: not offered as a model";
  byId("verdict-reasons").replaceChildren(
    ...ident.rejection_reasons.map((reason) => {
      const item = document.createElement("li");
      item.textContent = reason;
      return item;
    }),
  );
  const note = byId("verdict-accepted");
  note.hidden = !accepted;
  if (accepted) note.textContent = `accepted by operator at ${new Date(ident.accepted_at).toLocaleString()}`;
  const button = byId("verdict-accept");
  button.hidden = accepted;
  button.onclick = () => {
    const question =
      `Accept identification ${ident.id} despite the quality gate?\n\n` +
      `${ident.rejection_reasons.join("\n")}\n\n` +
      `Its model (identified:${ident.payload_label}) will be offered on the Payloads and Design pages.`;
    if (!confirm(question)) return;
    control("POST", `/api/identifications/${ident.id}/accept`)
      .then((updated) => {
        statusBadge(byId("result-status"), updated);
        showVerdict(updated);
      })
      .catch(report);
  };
}

show().catch(report);
