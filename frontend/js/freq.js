// Frequency responses of the identified structures, evaluated as the fits are (behind a
// zero-order hold at the loop period, some samples late), and in continuous time for the
// model comparison. Complex numbers are [re, im] pairs. Modes: A ω² / (s² + 2ζω s + ω²).

export const SAMPLE_PERIOD_S = 0.003;

const add = (a, b) => [a[0] + b[0], a[1] + b[1]];
const sub = (a, b) => [a[0] - b[0], a[1] - b[1]];
const mul = (a, b) => [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]];
const scale = (a, k) => [a[0] * k, a[1] * k];
function div(a, b) {
  const d = b[0] * b[0] + b[1] * b[1];
  return [(a[0] * b[0] + a[1] * b[1]) / d, (a[1] * b[0] - a[0] * b[1]) / d];
}
const cexp = (a) => scale([Math.cos(a[1]), Math.sin(a[1])], Math.exp(a[0]));
function csqrt(x) {
  // square root of a real number, complex when negative
  return x >= 0 ? [Math.sqrt(x), 0] : [0, Math.sqrt(-x)];
}

/** Log-spaced frequencies [Hz]. */
export function logspace(fMin, fMax, n = 300) {
  const a = Math.log10(fMin);
  const b = Math.log10(fMax);
  return Array.from({ length: n }, (_, i) => 10 ** (a + ((b - a) * i) / (n - 1)));
}

function zAt(f, dt) {
  return cexp([0, 2 * Math.PI * f * dt]);
}

function delayed(value, z, delaySamples) {
  let out = value;
  for (let k = 0; k < delaySamples; k += 1) out = div(out, z);
  return out;
}

/** b1 / (s + a1) behind a ZOH (dt null: continuous). */
export function firstOrder({ b1, a1 }, f, dt = SAMPLE_PERIOD_S, delaySamples = 0) {
  if (!dt) return div([b1, 0], [a1, 2 * Math.PI * f]);
  const z = zAt(f, dt);
  const p = Math.exp(-a1 * dt);
  const value = scale(div([1 - p, 0], sub(z, [p, 0])), b1 / a1);
  return delayed(value, z, delaySamples);
}

/** A sum of modes {frequency_hz, damping, gain} behind a ZOH (dt null: continuous). */
export function modes(list, f, dt = SAMPLE_PERIOD_S, delaySamples = 0) {
  const s = [0, 2 * Math.PI * f];
  if (!dt) {
    return list.reduce((total, m) => {
      const w = 2 * Math.PI * m.frequency_hz;
      const den = add(add(mul(s, s), scale(s, 2 * m.damping * w)), [w * w, 0]);
      return add(total, div([m.gain * w * w, 0], den));
    }, [0, 0]);
  }
  const z = zAt(f, dt);
  let total = [0, 0];
  for (const m of list) {
    const w = 2 * Math.PI * m.frequency_hz;
    const root = scale(csqrt(m.damping * m.damping - 1), w);
    const poles = [add([-m.damping * w, 0], root), sub([-m.damping * w, 0], root)];
    total = add(total, [m.gain, 0]);
    for (const [mine, other] of [poles, [poles[1], poles[0]]]) {
      const r = div([m.gain * w * w, 0], mul(mine, sub(mine, other)));
      const term = div(mul(r, sub(z, [1, 0])), sub(z, cexp(scale(mine, dt))));
      total = add(total, term);
    }
  }
  return delayed(total, z, delaySamples);
}

/** b1 / (s² + a2 s + a3) (G_1, second order) as the one mode it is. */
export function secondOrder({ b1, a2, a3 }, f, dt = SAMPLE_PERIOD_S, delaySamples = 0) {
  const w = Math.sqrt(a3);
  const mode = { frequency_hz: w / (2 * Math.PI), damping: a2 / (2 * w), gain: b1 / a3 };
  return modes([mode], f, dt, delaySamples);
}

/** Magnitude [dB] and phase [deg] (unwrapped along the list) of complex values. */
export function bodeOf(values) {
  const magnitude = values.map(([re, im]) => 20 * Math.log10(Math.hypot(re, im)));
  const phase = [];
  let previous = null;
  for (const [re, im] of values) {
    let p = (Math.atan2(im, re) * 180) / Math.PI;
    if (previous !== null) {
      while (p - previous > 180) p -= 360;
      while (p - previous < -180) p += 360;
    }
    phase.push(p);
    previous = p;
  }
  return { magnitude, phase };
}

/** Hover labels of a Bode figure's traces, with units (the trace's name beside them). */
export const MAGNITUDE_HOVER = "%{x:.3g} Hz<br>%{y:.2f} dB";
export const PHASE_HOVER = "%{x:.3g} Hz<br>%{y:.1f}°";

/** Bode traces (magnitude on y, phase on y2) of `model(f)` over `frequencies`. */
export function bodeTraces(frequencies, model, { name, color, dash = "solid", width = 2 }) {
  const { magnitude, phase } = bodeOf(frequencies.map(model));
  const line = { color, dash, width };
  return [
    { x: frequencies, y: magnitude, name, legendgroup: name, mode: "lines", line, hovertemplate: MAGNITUDE_HOVER },
    {
      x: frequencies,
      y: phase,
      name,
      legendgroup: name,
      showlegend: false,
      mode: "lines",
      line,
      yaxis: "y2",
      hovertemplate: PHASE_HOVER,
    },
  ];
}

/** Phases [deg] unwrapped along the list (no jump larger than 180°). */
export function unwrapDeg(phases) {
  const out = [];
  for (const p0 of phases) {
    let p = p0;
    const previous = out.at(-1);
    if (previous !== undefined) {
      while (p - previous > 180) p -= 360;
      while (p - previous < -180) p += 360;
    }
    out.push(p);
  }
  return out;
}

/** `phases` [deg] at `frequencies` [Hz] moved by the whole turns that bring them nearest,
 *  on average, the phase curve `curve` ({x: frequencies, y: phases}, as bodeTraces draws
 *  it, interpolated on log frequency): a phase is known only to a turn, so measured points
 *  and a fit unwrapped from different first frequencies may start a turn apart. */
export function alignedPhases(frequencies, phases, curve) {
  const logs = curve.x.map(Math.log);
  const at = (f) => {
    const l = Math.log(f);
    const above = logs.findIndex((x) => x >= l);
    const i = Math.max(above < 0 ? logs.length - 1 : above, 1);
    const w = (l - logs[i - 1]) / (logs[i] - logs[i - 1]);
    return curve.y[i - 1] + w * (curve.y[i] - curve.y[i - 1]);
  };
  const offsets = phases.map((p, i) => at(frequencies[i]) - p);
  const turns = Math.round(offsets.reduce((a, b) => a + b, 0) / offsets.length / 360);
  return phases.map((p) => p + 360 * turns);
}

/** Measured points {frequency_hz, magnitude_db, phase_deg, valid?} as marker traces, their
 *  phase unwrapped and, given `alignTo` (a fit's bodeTraces), on the fit's turn. */
export function pointTraces(points, { name, color, symbol = "circle", alignTo = null }) {
  const valid = points.valid ?? points.frequency_hz.map(() => true);
  const unwrapped = unwrapDeg(points.phase_deg);
  const phase = alignTo ? alignedPhases(points.frequency_hz, unwrapped, alignTo[1]) : unwrapped;
  points = { ...points, phase_deg: phase };
  const pick = (values, keep) => values.filter((_, i) => valid[i] === keep);
  const traces = [];
  for (const keep of [true, false]) {
    const f = pick(points.frequency_hz, keep);
    if (!f.length) continue;
    const label = keep ? name : `${name} (clipped, not fitted)`;
    const marker = { color: keep ? color : "#9aa4ae", symbol: keep ? symbol : "x", size: 7 };
    traces.push(
      {
        x: f,
        y: pick(points.magnitude_db, keep),
        name: label,
        legendgroup: label,
        mode: "markers",
        marker,
        hovertemplate: MAGNITUDE_HOVER,
      },
      {
        x: f,
        y: pick(points.phase_deg, keep),
        name: label,
        legendgroup: label,
        showlegend: false,
        mode: "markers",
        marker,
        yaxis: "y2",
        hovertemplate: PHASE_HOVER,
      },
    );
  }
  return traces;
}

/** Layout of a Bode figure: magnitude above, phase below, one log frequency axis. */
export function bodeLayout(title) {
  return {
    title: { text: title, font: { size: 14 } },
    margin: { l: 60, r: 16, t: 36, b: 44 },
    xaxis: { type: "log", title: { text: "frequency [Hz]" }, anchor: "y2" },
    yaxis: { title: { text: "magnitude [dB]" }, domain: [0.55, 1] },
    yaxis2: { title: { text: "phase [deg]" }, domain: [0, 0.45] },
    legend: { orientation: "h", y: -0.18 },
    hovermode: "closest",
  };
}

export const PLOT_CONFIG = { displaylogo: false, responsive: true };
