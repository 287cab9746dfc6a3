// The signals of an experiment as it runs (an identification, a commissioning's step): the
// /ws/live stream's samples kept while `recording()` holds, drawn in a plot of the last
// `windowS` seconds a few times a second. The Identify and Commission pages use it.

import { connectLive } from "./live-socket.js";
import { SampleWindow } from "./sample-window.js";
import { PLOT_CONFIG, signalLayout, signalTraces } from "./signal-plots.js";

const SAMPLE_RATE_HZ = 1 / 0.003;
const DRAW_EVERY_MS = 200;
const PX_PER_SLICE = 2;

/** Follows the stream into `plot` (drawn while `shown()`); `onState(state)` gets the
 *  stream's state. Returns the window of samples (clear() it when a new experiment starts). */
export function recordLive({ plot, windowS, recording, shown, onState, color = "#1f6feb" }) {
  const samples = new SampleWindow(Math.ceil(windowS * SAMPLE_RATE_HZ * 1.2));
  const layout = signalLayout({ xTitle: "t [s] on the loop clock" });
  let drawnRevision = -1;

  function draw() {
    if (!shown() || samples.revision === drawnRevision) return;
    const widthPx = plot.clientWidth - layout.margin.l - layout.margin.r;
    const window = samples.envelope(windowS, Math.max(1, widthPx / PX_PER_SLICE));
    layout.xaxis.range = window.range;
    layout.datarevision = samples.revision;
    Plotly.react(plot, signalTraces((channel) => window[channel], { color }), layout, PLOT_CONFIG);
    drawnRevision = samples.revision;
    plot.dataset.samplesShown = samples.length;
    plot.dataset.latestT = window.range[1];
  }

  connectLive({
    onState,
    onFrame: (frame) => {
      if (frame.type === "samples" && recording()) samples.append(frame);
    },
  });
  setInterval(draw, DRAW_EVERY_MS);
  return samples;
}
