// How runs are shown in tables: metric columns, numbers, times, gains.

export const METRICS = [
  { key: "iae", title: "IAE [rad·s]" },
  { key: "overshoot", title: "overshoot [%]", scale: 100 },
  { key: "settling_time_s", title: "settling [s]" },
  { key: "steady_state_error_deg", title: "ss error [deg]" },
  { key: "peak_current_a", title: "peak current [A]" },
  { key: "base_strain_peak_v", title: "base strain peak [V]" },
  { key: "second_strain_peak_v", title: "second strain peak [V]" },
  { key: "second_strain_settling_time_s", title: "second strain settling [s]" },
];

export function formatNumber(value, scale = 1) {
  if (value === null || value === undefined) return "–";
  return Number.parseFloat((value * scale).toPrecision(4)).toString();
}

export function formatMetric(run, metric) {
  return formatNumber(run.metrics?.[metric.key], metric.scale);
}

export function formatTime(iso) {
  return iso ? new Date(iso).toLocaleString([], { dateStyle: "short", timeStyle: "medium" }) : "–";
}

export function durationSeconds(run) {
  if (!run.ended_at) return null;
  return (Date.parse(run.ended_at) - Date.parse(run.started_at)) / 1000;
}

/** What an identification's experiment does, from its parameters (`kind` among them):
 *  a run's stored reference, or an identification's config with its kind. */
export function identificationPlan(p) {
  const hz = (low, high) => `${formatNumber(low)}–${formatNumber(high)} Hz`;
  switch (p.kind) {
    case "rigid":
      return `square 0 → ${formatNumber(p.amplitude_deg)}° → 0, ${p.periods} × ${formatNumber(p.period_s)} s, PD ${formatNumber(p.kp)}/${formatNumber(p.kd)}`;
    case "strain": {
      const freqs = p.frequencies_hz
        ? `${p.frequencies_hz.length} frequencies`
        : `${hz(p.f_min_hz, p.f_max_hz)}, ${p.points} frequencies`;
      return `stepped sine ${freqs}, ${formatNumber(p.amplitude_a)} A, ${p.periods} periods each`;
    }
    case "multisine":
      return `multisine ${hz(p.f_min_hz, p.f_max_hz)}, ${p.components} components, ${p.periods} × ${formatNumber(p.period_s)} s, ${formatNumber(p.peak_a)} A peak`;
    case "friction":
      return `current ramps ±${formatNumber(p.peak_a)} A at ${formatNumber(p.rate_a_per_s)} A/s`;
    default:
      return p.kind ?? "";
  }
}

/** An identification's status badge: `rejected · accepted` once an operator accepted a
 *  rejected one (the quality gate). */
export function statusBadge(badge, ident) {
  const accepted = ident.status === "rejected" && ident.accepted_at;
  badge.textContent = accepted ? "rejected · accepted" : ident.status;
  const tone = accepted ? "warn" : { completed: "ok", failed: "bad", rejected: "bad", cancelled: "warn" }[ident.status];
  badge.className = `badge ${tone ?? ""}`;
}

export function formatReference(reference) {
  if (!reference?.type) return "–";
  if (reference.type === "identification") {
    return `identification ${reference.kind}: ${identificationPlan(reference)}`;
  }
  const period = reference.period_s ? `, ${reference.period_s} s` : "";
  return `${reference.type} ${reference.amplitude_deg}°${period}`;
}

/** Where the run started (its first sample's angle); "—" for a run stored without it. */
export function formatStartAngle(run) {
  const angle = run.start_angle_deg;
  return angle === null || angle === undefined ? "—" : `${angle.toFixed(1)}°`;
}

/** The gains in short; the dither's gains only when it is on (dither_a > 0), the reference
 *  shaper's only when there is one (shaper "zv", "zvd" or "ei"; names as they are). */
export function formatGains(gains) {
  const ditherOff = !(gains?.dither_a > 0);
  const shaperOff = !gains?.shaper || gains.shaper === "none";
  return Object.entries(gains ?? {})
    .filter(([name]) => !(ditherOff && name.startsWith("dither_")))
    .filter(([name]) => !(shaperOff && name.startsWith("shaper")))
    .map(([name, value]) => `${name} ${formatGain(value)}`)
    .join(", ");
}

function formatGain(value) {
  if (typeof value === "string") return value;
  if (Array.isArray(value)) return `[${value.map((v) => formatNumber(v)).join(" ")}]`;
  return formatNumber(value);
}

export function runTitle(run) {
  return `#${run.id}${run.label ? ` ${run.label}` : ""}`;
}

/** A table cell with text, and a class. */
export function cell(text, className = "") {
  const td = document.createElement("td");
  td.textContent = text;
  if (className) td.className = className;
  return td;
}

/** Fills `table` (its thead and first tbody) with a head row and rows of cells: text, or a
 *  DOM node; every column after the first is a number column. */
export function fillTable(table, head, rows) {
  const headRow = document.createElement("tr");
  head.forEach((h, i) => {
    const th = document.createElement("th");
    th.textContent = h;
    if (i > 0) th.className = "number";
    headRow.append(th);
  });
  (table.tHead ?? table.createTHead()).replaceChildren(headRow);
  (table.tBodies[0] ?? table.createTBody()).replaceChildren(
    ...rows.map((cells) => {
      const row = document.createElement("tr");
      cells.forEach((value, i) => {
        const td = document.createElement("td");
        if (value instanceof Node) td.append(value);
        else td.textContent = value;
        if (i > 0) td.className = "number";
        row.append(td);
      });
      return row;
    }),
  );
  return table;
}
