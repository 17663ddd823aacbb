// controls.js - run control (pause, resume, step N, reset with a seed, the rate) and a
// slider and an input for every parameter. Names, ranges, units and current values all
// come from the daemon (`get` with "describe": msgs/PROTOCOL.md "Parameters"); nothing
// about a parameter is written here.

const $ = (id) => document.getElementById(id);

export function runControls(app) {
  $("pause").onclick = () => app.send({ cmd: "pause" }, "pause");
  $("resume").onclick = () => app.send({ cmd: "resume" }, "resume");
  $("step").onclick = () => {
    const n = Number($("step-n").value);
    app.send({ cmd: "step", n }, `step ${n}`);
  };
  $("reset").onclick = () => {
    const seed = Number($("reset-seed").value);
    app.send({ cmd: "reset", seed }, `reset seed ${seed}`).then((r) => {
      if (r && r.ok) app.onReset();
    });
  };
  $("rate").onclick = () => {
    const v = Number($("rate-v").value);
    app.send({ cmd: "rate", steps_per_s: v }, `rate ${v}`);
  };
}

// A wide range is better moved along in decades: a slider over [0, 1e6] is useless
// near the values that matter.
const LOG_SPAN = 1000;

function sliderMap(info) {
  const lo = info.min, hi = info.max;
  if (hi - lo > LOG_SPAN && hi > 0) {
    const a = Math.log10(Math.max(lo, hi / 1e6, 1e-3)), b = Math.log10(hi);
    return {
      steps: 1000,
      toValue: (k) => (k === 0 ? lo : 10 ** (a + ((b - a) * k) / 1000)),
      toSlider: (v) => (v <= 10 ** a ? 0 : Math.round(((Math.log10(v) - a) / (b - a)) * 1000)),
    };
  }
  return {
    steps: 1000,
    toValue: (k) => lo + ((hi - lo) * k) / 1000,
    toSlider: (v) => Math.round(((v - lo) / (hi - lo)) * 1000),
  };
}

const tidy = (v) => Number(v.toPrecision(6));

export class Params {
  constructor(el, app) {
    this.el = el;
    this.app = app;
    this.rows = new Map(); // name -> {info, input, slider, box, busy}
  }

  // load asks the daemon for every parameter, its value and its range.
  async load() {
    const r = await this.app.send({ cmd: "get", describe: true }, null);
    if (!r || !r.ok || !r.info) return;
    this.el.textContent = "";
    this.rows.clear();
    for (const [name, info] of Object.entries(r.info)) this.#row(name, info, r.params[name]);
  }

  // refresh shows the daemon's current values (another client may have set them).
  async refresh() {
    if (!this.rows.size) return this.load();
    let r;
    try {
      r = await this.app.client.call({ cmd: "get" });
    } catch {
      return;
    }
    if (r && r.ok) for (const [name, v] of Object.entries(r.params)) this.#show(name, v);
  }

  #show(name, v) {
    const row = this.rows.get(name);
    if (!row || row.busy || document.activeElement === row.input) return;
    if (row.info.type === "boolean") row.box.checked = !!v;
    else {
      row.input.value = String(tidy(v));
      row.slider.value = String(row.map.toSlider(v));
    }
    row.value = v;
  }

  #row(name, info, value) {
    const div = document.createElement("div");
    div.className = "param";
    div.title = info.help;
    const label = document.createElement("span");
    label.className = "name";
    label.textContent = name;
    const row = { info, value, busy: false };
    if (info.type === "boolean") {
      const box = document.createElement("input");
      box.type = "checkbox";
      box.dataset.param = name;
      box.checked = !!value;
      box.onchange = () => this.#set(name, box.checked);
      div.append(label, box, document.createElement("span"));
      row.box = box;
    } else {
      row.map = sliderMap(info);
      const slider = document.createElement("input");
      slider.type = "range";
      slider.min = "0";
      slider.max = String(row.map.steps);
      slider.step = "1";
      slider.dataset.param = name;
      const input = document.createElement("input");
      input.type = "number";
      input.step = "any";
      input.min = String(info.min);
      input.max = String(info.max);
      input.dataset.param = name;
      slider.oninput = () => {
        input.value = String(tidy(row.map.toValue(Number(slider.value))));
        this.#throttled(name, Number(input.value));
      };
      slider.onchange = () => this.#set(name, Number(input.value));
      input.onchange = () => this.#set(name, Number(input.value));
      const range = document.createElement("span");
      range.className = "range";
      range.textContent = `${info.min_open ? "(" : "["}${info.min}, ${info.max}] ${info.unit === "1" ? "" : info.unit} · ${info.help}`;
      div.append(label, slider, input, range);
      row.slider = slider;
      row.input = input;
    }
    this.rows.set(name, row);
    this.el.append(div);
    if (info.type !== "boolean") this.#show(name, value);
  }

  // While a slider moves, at most ten requests a second; the last value always goes.
  #throttled(name, v) {
    const row = this.rows.get(name);
    row.pending = v;
    if (row.timer) return;
    row.timer = setTimeout(() => {
      row.timer = null;
      this.#set(name, row.pending);
    }, 100);
  }

  async #set(name, v) {
    const row = this.rows.get(name);
    row.busy = true;
    const r = await this.app.send({ cmd: "set", name, value: v }, `set ${name} ${v}`);
    row.busy = false;
    if (r && r.ok) row.value = v;
    else this.#show(name, row.value); // refused: back to the daemon's value
  }
}
