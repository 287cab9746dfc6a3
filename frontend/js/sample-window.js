// The last samples of the live stream, every one of them, in contiguous typed arrays.
// Storage is twice the capacity; when it fills, the newest `capacity` samples move to the
// front, so appending costs no allocation and no per-sample shifting.

export const CHANNELS = ["reference", "angle", "speed", "base_strain", "second_strain", "effort"];
/** The digital twin's predictions of angle and strains: null in a frame (no twin,
 *  or a backend without one) is kept as NaN, a gap in the plot. */
export const PREDICTED = ["predicted_angle", "predicted_base_strain", "predicted_second_strain"];
const STORED = [...CHANNELS, ...PREDICTED];

export class SampleWindow {
  constructor(capacity) {
    this.capacity = capacity;
    this.t = new Float64Array(2 * capacity);
    this.values = Object.fromEntries(STORED.map((name) => [name, new Float64Array(2 * capacity)]));
    this.length = 0;
    this.received = 0;
    this.lost = 0;
    this.nextIndex = null;
    this.revision = 0;
  }

  clear() {
    this.length = 0;
    this.revision += 1;
  }

  /** Appends a samples frame: {index, t: [...], reference: [...], ...}, equal-length
   *  arrays, `index` the first sample's sequence number. A gap in the sequence is counted
   *  in `lost`: samples the loop wrote that never reached this page. */
  append(frame) {
    const count = frame.t.length;
    if (count === 0) return;
    if (this.nextIndex !== null && frame.index > this.nextIndex) {
      this.lost += frame.index - this.nextIndex;
    }
    this.nextIndex = frame.index + count;
    if (this.length > 0 && frame.t[0] <= this.t[this.length - 1]) this.clear();
    const keep = Math.min(count, this.capacity);
    const skip = count - keep;
    if (this.length + keep > this.t.length) this.compact(this.capacity - keep);
    this.t.set(frame.t.slice(skip), this.length);
    for (const name of CHANNELS) this.values[name].set(frame[name].slice(skip), this.length);
    for (const name of PREDICTED) {
      const values = this.values[name];
      const sent = frame[name];
      for (let i = 0; i < keep; i += 1) values[this.length + i] = sent?.[skip + i] ?? NaN;
    }
    this.length += keep;
    this.received += count;
    this.revision += 1;
  }

  compact(kept) {
    const from = this.length - kept;
    this.t.copyWithin(0, from, this.length);
    for (const name of STORED) this.values[name].copyWithin(0, from, this.length);
    this.length = kept;
  }

  /** Index range [start, end) of the samples of the last `seconds`, and their x range. */
  lastSeconds(seconds) {
    const end = this.length;
    const latest = end > 0 ? this.t[end - 1] : 0;
    let start = 0;
    let stop = end;
    while (start < stop) {
      const middle = (start + stop) >> 1;
      if (this.t[middle] < latest - seconds) start = middle + 1;
      else stop = middle;
    }
    return { start, end, range: [latest - seconds, latest] };
  }

  /** The last `seconds` of each channel as a min/max envelope over `slices` equal time
   *  slices: each slice keeps its lowest and highest sample, in time order, so a line
   *  through them covers the same pixels as one through every sample when a slice is a
   *  pixel or two wide, at a fraction of the drawing cost. Slices are fixed on the time
   *  axis, so the picture does not shimmer as it scrolls. */
  envelope(seconds, slices) {
    const { start, end, range } = this.lastSeconds(seconds);
    const sliceS = seconds / slices;
    const result = { range };
    for (const name of STORED) {
      const values = this.values[name];
      const x = [];
      const y = [];
      let i = start;
      while (i < end) {
        const slice = Math.floor(this.t[i] / sliceS);
        let low = i;
        let high = i;
        let j = i + 1;
        for (; j < end && Math.floor(this.t[j] / sliceS) === slice; j += 1) {
          if (values[j] < values[low]) low = j;
          if (values[j] > values[high]) high = j;
        }
        for (const k of low === high ? [low] : [Math.min(low, high), Math.max(low, high)]) {
          x.push(this.t[k]);
          y.push(values[k]);
        }
        i = j;
      }
      result[name] = { x, y };
    }
    return result;
  }
}
