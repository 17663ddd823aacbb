// plots.js - small live time series drawn by hand on canvases: the last two minutes of
// each quantity, its current value and its range.

const SPAN_MS = 120000;

export class Plot {
  constructor(parent, title, unit, color) {
    this.unit = unit;
    this.color = color;
    this.points = []; // {t (ms), v}
    const box = document.createElement("div");
    box.className = "plot";
    const head = document.createElement("div");
    head.className = "title";
    const name = document.createElement("span");
    name.textContent = title;
    this.value = document.createElement("span");
    this.value.textContent = "-";
    head.append(name, this.value);
    this.canvas = document.createElement("canvas");
    box.append(head, this.canvas);
    parent.append(box);
    this.label = title;
  }

  add(v, t = Date.now()) {
    if (!Number.isFinite(v)) return;
    this.points.push({ t, v });
    while (this.points.length && this.points[0].t < t - SPAN_MS) this.points.shift();
    this.value.textContent = `${v.toPrecision(4)} ${this.unit}`;
  }

  draw() {
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    c.width = Math.round(c.clientWidth * dpr);
    c.height = Math.round(c.clientHeight * dpr);
    const ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    if (this.points.length < 2) return;
    const now = Date.now();
    let lo = Infinity, hi = -Infinity;
    for (const p of this.points) (lo = Math.min(lo, p.v)), (hi = Math.max(hi, p.v));
    if (hi - lo < 1e-9) (hi += 0.5), (lo -= 0.5);
    const x = (t) => ((t - (now - SPAN_MS)) / SPAN_MS) * c.width;
    const y = (v) => c.height - 4 * dpr - ((v - lo) / (hi - lo)) * (c.height - 16 * dpr);
    ctx.strokeStyle = this.color;
    ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    this.points.forEach((p, i) => (i ? ctx.lineTo(x(p.t), y(p.v)) : ctx.moveTo(x(p.t), y(p.v))));
    ctx.stroke();
    ctx.fillStyle = "#777";
    ctx.font = `${10 * dpr}px system-ui, sans-serif`;
    ctx.fillText(`${hi.toPrecision(3)}`, 2 * dpr, 10 * dpr);
    ctx.fillText(`${lo.toPrecision(3)}`, 2 * dpr, c.height - 2 * dpr);
  }
}
