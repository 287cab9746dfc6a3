// The four time-aligned rows every page plots: angle with its reference, effort, base
// strain, second strain. One Plotly figure with a shared time axis, so the rows can never
// drift apart. Signals arrive in SI units; angles are shown in degrees.

const DEG_PER_RAD = 180 / Math.PI;

const ANGLES = new Set(["angle", "reference", "predicted_angle"]);

const ROW_TITLES = ["angle [deg]", "effort [A]", "base strain [V]", "second strain [V]"];

/** Hover label of a row's traces (yaxis → value with its unit; the trace's name beside). */
const HOVER = {
  y: "t %{x:.3f} s<br>%{y:.2f}°",
  y2: "t %{x:.3f} s<br>%{y:.3f} A",
  y3: "t %{x:.3f} s<br>%{y:.4f} V",
  y4: "t %{x:.3f} s<br>%{y:.4f} V",
};

/** Plotted values of one channel: degrees for the angles, as sent otherwise. */
function inDisplayUnits(name, values) {
  if (!ANGLES.has(name)) return values;
  return Float64Array.from(values, (v) => (v === null ? NaN : v * DEG_PER_RAD)); // null: a gap
}

/** The traces of one set of signals with a colour and a name; `series(channel)` gives a
 *  channel's {x, y} (times [s] and values in SI units), or nothing for a channel the set
 *  lacks (no trace). `dash`: the line style of them all (a prediction's "dash"). */
export function signalTraces(series, { color, name = "", dash = "solid" }) {
  const trace = (channel, yaxis, label, line = {}) => {
    const shown = series(channel);
    if (!shown) return null;
    const { x, y } = shown;
    return {
      type: "scatter",
      mode: "lines",
      x,
      y: inDisplayUnits(channel, y),
      xaxis: "x",
      yaxis,
      name: name ? `${name} ${label}` : label,
      legendgroup: name || label,
      showlegend: channel === "angle",
      line: { color, width: 1.5, dash, ...line },
      hovertemplate: HOVER[yaxis],
    };
  };
  return [
    trace("angle", "y", "angle"),
    trace("reference", "y", "reference", { dash: "dot", width: 1 }),
    trace("effort", "y2", "effort"),
    trace("base_strain", "y3", "base strain"),
    trace("second_strain", "y4", "second strain"),
  ].filter(Boolean);
}

/** The digital twin's predictions of one set of signals, dashed on the angle and
 *  strain rows: `series(channel)` as for signalTraces, channels `predicted_angle`,
 *  `predicted_base_strain`, `predicted_second_strain`; none for a set without them. */
export function predictedTraces(series, { color, name = "" }) {
  const trace = (channel, yaxis, label) => {
    const shown = series(channel);
    if (!shown) return null;
    const title = name ? `${name} ${label}` : label;
    return {
      type: "scatter",
      mode: "lines",
      x: shown.x,
      y: inDisplayUnits(channel, shown.y),
      xaxis: "x",
      yaxis,
      name: title,
      legendgroup: `${name} twin`,
      showlegend: channel === "predicted_angle",
      line: { color, width: 1.5, dash: "dash" },
      hovertemplate: HOVER[yaxis],
      meta: { predicted: channel },
    };
  };
  return [
    trace("predicted_angle", "y", "predicted angle"),
    trace("predicted_base_strain", "y3", "predicted base strain"),
    trace("predicted_second_strain", "y4", "predicted second strain"),
  ].filter(Boolean);
}

export function signalLayout({ xTitle = "t [s]", showLegend = false } = {}) {
  const layout = {
    grid: { rows: ROW_TITLES.length, columns: 1, pattern: "coupled", roworder: "top to bottom" },
    margin: { l: 64, r: 16, t: 8, b: 40 },
    showlegend: showLegend,
    legend: { orientation: "h", y: -0.08 },
    xaxis: { title: { text: xTitle }, zeroline: false },
    paper_bgcolor: "rgba(0,0,0,0)",
    plot_bgcolor: "#fbfcfd",
    font: { size: 11 },
  };
  ROW_TITLES.forEach((title, index) => {
    layout[`yaxis${index === 0 ? "" : index + 1}`] = {
      title: { text: title },
      zeroline: true,
      zerolinecolor: "#d0d4da",
    };
  });
  return layout;
}

export const PLOT_CONFIG = { displaylogo: false, responsive: true };
