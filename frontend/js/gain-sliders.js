// Gain sliders with numeric entry for one controller, built from its ranges
// (GET /api/controllers: {gain: {default, min, max}}). A moved slider or an entered number
// is handed to onChange(name, value); values shown follow the live gains unless the
// operator is editing that gain.

const SLIDER_STEPS = 500;

/** A labelled select for a gain that is one of a few `names` (GET /api/controllers'
 *  `choices`, the first the default), showing `value` (missing: the default); `title` and
 *  `text` (a name's shown text) default to the names themselves. */
export function choiceField(name, names, value, { title = name, text = (n) => n } = {}) {
  const label = document.createElement("label");
  label.className = "field";
  label.textContent = title;
  const select = document.createElement("select");
  select.dataset.gain = name;
  fillChoices(select, names, value, text);
  label.append(select);
  return label;
}

/** `select` offers `names` (the first marked the default) and shows `value` or the default. */
export function fillChoices(select, names, value, text = (n) => n) {
  select.replaceChildren(
    ...names.map((n, i) => new Option(i === 0 ? `${text(n)} (default)` : text(n), n)),
  );
  select.value = names.includes(value) ? value : names[0];
}

/** A gain's name as text nodes with a line-break opportunity after each "_": a long name
 *  (`viscous_a_per_rad_s`) wraps at its words beside the slider instead of being cut. */
function breakable(name) {
  return name.split(/(?<=_)/).flatMap((part, i) => (i ? [document.createElement("wbr"), part] : [part]));
}

function roundForDisplay(value) {
  return Number.parseFloat(Number(value).toPrecision(4));
}

export class GainSliders {
  constructor(container, onChange) {
    this.container = container;
    this.onChange = onChange;
    this.rows = new Map();
  }

  /** Builds one row per gain of `ranges`, showing `values` (missing: the default). */
  build(ranges, values) {
    this.container.replaceChildren();
    this.rows.clear();
    for (const [name, range] of Object.entries(ranges)) {
      const row = document.createElement("div");
      row.className = "gain";
      row.dataset.gain = name;
      row.innerHTML = `
        <span class="gain-name"></span>
        <input type="range" aria-label="${name} slider">
        <input type="number" step="any" aria-label="${name}">
        <span class="gain-range"></span>`;
      const [label, slider, number, rangeText] = row.children;
      label.append(...breakable(name));
      label.title = name;
      for (const input of [slider, number]) {
        input.min = range.min;
        input.max = range.max;
      }
      slider.step = (range.max - range.min) / SLIDER_STEPS;
      rangeText.textContent = `${range.min} … ${range.max} (default ${range.default})`;
      slider.addEventListener("input", () => {
        number.value = roundForDisplay(slider.value);
        this.onChange(name, Number(slider.value));
      });
      number.addEventListener("change", () => {
        const value = Number(number.value);
        if (number.value === "" || !(value >= range.min && value <= range.max)) {
          number.setCustomValidity(`${name} must be in ${range.min} … ${range.max}`);
          number.reportValidity();
          return;
        }
        number.setCustomValidity("");
        slider.value = value;
        this.onChange(name, value);
      });
      this.rows.set(name, { slider, number, range });
      this.container.append(row);
    }
    this.show(values, { force: true });
  }

  /** The values the number boxes show, by gain name. */
  values() {
    return Object.fromEntries(
      [...this.rows].map(([name, { number }]) => [name, Number(number.value)]),
    );
  }

  /** Disables (or enables) every slider and box: in recovery no gain may change. */
  setDisabled(disabled) {
    for (const { slider, number } of this.rows.values()) {
      slider.disabled = disabled;
      number.disabled = disabled;
    }
  }

  /** Shows live gain values; a gain whose inputs have focus is left as the operator has it. */
  show(values, { force = false } = {}) {
    for (const [name, { slider, number, range }] of this.rows) {
      const value = values?.[name] ?? range.default;
      if (value === null) continue;
      if (!force && (document.activeElement === slider || document.activeElement === number)) {
        continue;
      }
      slider.value = value;
      number.value = roundForDisplay(value);
    }
  }
}
