// The four time-aligned rows every page plots: angle with its reference, effort, base
// strain, second strain. One Plotly figure with a shared time axis, so the rows can never
// drift apart. Signals arrive in SI units; angles are shown in degrees.

const DEG_PER_RAD = 180 / Math.PI;

const ROW_TITLES = ["angle [deg]", "effort [A]", "base strain [V]", "second strain [V]"];

/** Plotted values of one channel: degrees for the angles, as sent otherwise. */
function inDisplayUnits(name, values) {
  if (name !== "angle" && name !== "reference") return values;
  return Float64Array.from(values, (v) => v * DEG_PER_RAD);
}

/** The traces of one set of signals with a colour and a name; `series(channel)` gives a
 *  channel's {x, y} (times [s] and values in SI units). */
export function signalTraces(series, { color, name = "" }) {
  const trace = (channel, yaxis, label, line = {}) => {
    const { x, y } = series(channel);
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
      line: { color, width: 1.5, ...line },
      hoverinfo: "x+y+name",
    };
  };
  return [
    trace("angle", "y", "angle"),
    trace("reference", "y", "reference", { dash: "dot", width: 1 }),
    trace("effort", "y2", "effort"),
    trace("base_strain", "y3", "base strain"),
    trace("second_strain", "y4", "second strain"),
  ];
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
