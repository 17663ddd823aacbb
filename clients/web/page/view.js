// view.js - the lattice on screen: the flux frame in the paper's style (dark trail on
// white, every cell a crisp block: no smoothing), zoom and pan, and the overlays
// (walls, lights, attractants, blob outlines, centroids with ids, trajectories).
//
// Coordinates: a lattice cell (x, y) has its centre at (x, y) (msgs/PROTOCOL.md), so it
// covers [x - 0.5, x + 0.5). The view maps lattice coordinates to canvas pixels by a
// scale and an offset; "fit" shows the whole lattice, centred, as large as fits.

// A palette maps a flux pixel (0 = no trail, 255 = the frame's scale) to RGB.
function gradient(stops) {
  const lut = new Uint8ClampedArray(256 * 3);
  for (let i = 0; i < 256; i++) {
    const t = i / 255;
    let k = 0;
    while (k < stops.length - 2 && t > stops[k + 1][0]) k++;
    const [t0, c0] = stops[k], [t1, c1] = stops[k + 1];
    const f = t1 > t0 ? Math.min(1, Math.max(0, (t - t0) / (t1 - t0))) : 0;
    for (let j = 0; j < 3; j++) lut[i * 3 + j] = c0[j] + (c1[j] - c0[j]) * f;
  }
  return lut;
}

export const PALETTES = {
  paper: gradient([[0, [255, 255, 255]], [1, [0, 0, 0]]]),       // the paper's figures
  grey: gradient([[0, [0, 0, 0]], [1, [255, 255, 255]]]),
  heat: gradient([[0, [255, 255, 255]], [0.3, [250, 200, 60]], [0.65, [220, 60, 20]], [1, [70, 0, 0]]]),
  ocean: gradient([[0, [250, 252, 255]], [0.4, [90, 170, 200]], [0.8, [20, 60, 130]], [1, [5, 15, 40]]]),
};

export class View {
  constructor(fluxCanvas, overlayCanvas) {
    this.flux = fluxCanvas;
    this.over = overlayCanvas;
    this.fctx = fluxCanvas.getContext("2d");
    this.octx = overlayCanvas.getContext("2d");
    this.lattice = { w: 0, h: 0 };
    this.scale = 1; // canvas pixels per cell
    this.ox = 0;    // canvas pixel of lattice coordinate -0.5 (the left edge of cell 0)
    this.oy = 0;
    this.fitted = true;
    this.palette = "paper";
    this.stretch = true; // contrast: the 99th percentile of the trail as full darkness
    this.frame = null;   // {img: canvas, x0, y0, ds, w, h}
    this.walls = null;   // likewise
    this.show = { outlines: true, centroids: true, trails: true, lights: true, food: true, walls: true };
    this.resize();
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    for (const c of [this.flux, this.over]) {
      c.width = Math.max(1, Math.round(c.clientWidth * dpr));
      c.height = Math.max(1, Math.round(c.clientHeight * dpr));
    }
    if (this.fitted) this.fit();
  }

  setLattice(w, h) {
    if (w === this.lattice.w && h === this.lattice.h) return;
    this.lattice = { w, h };
    this.fit();
  }

  fit() {
    const { w, h } = this.lattice;
    if (!w || !h) return;
    this.scale = Math.min(this.flux.width / w, this.flux.height / h);
    this.ox = (this.flux.width - w * this.scale) / 2;
    this.oy = (this.flux.height - h * this.scale) / 2;
    this.fitted = true;
  }

  // zoomAt scales by factor around canvas pixel (px, py).
  zoomAt(px, py, factor) {
    const s = Math.min(64, Math.max(0.2, this.scale * factor));
    const f = s / this.scale;
    this.ox = px - (px - this.ox) * f;
    this.oy = py - (py - this.oy) * f;
    this.scale = s;
    this.fitted = false;
  }

  pan(dx, dy) {
    this.ox += dx;
    this.oy += dy;
    this.fitted = false;
  }

  // Canvas pixels <-> lattice coordinates (cell centres at integers).
  toLattice(px, py) {
    return { x: (px - this.ox) / this.scale - 0.5, y: (py - this.oy) / this.scale - 0.5 };
  }
  toCanvas(x, y) {
    return { x: (x + 0.5) * this.scale + this.ox, y: (y + 0.5) * this.scale + this.oy };
  }
  // clientToLattice takes a mouse event's client coordinates.
  clientToLattice(cx, cy) {
    const r = this.flux.getBoundingClientRect();
    const k = this.flux.width / r.width;
    return this.toLattice((cx - r.left) * k, (cy - r.top) * k);
  }

  // image turns a RawImage message into pixels on an off-screen canvas, reusing into's
  // canvas and buffer when the size is the same (a frame arrives 20 times a second).
  // stretch: map the 99th percentile of the trail to full darkness instead of the
  // frame's scale (an attractant's spot otherwise takes the whole range).
  static image(msg, lut, alphaOf, into, stretch) {
    const meta = {};
    for (const kv of msg.metadata || []) meta[kv.key] = Number(kv.value);
    const bin = atob(msg.data);
    const n = msg.width * msg.height;
    if (bin.length !== n) return null;
    let f = into;
    if (!f || f.w !== msg.width || f.h !== msg.height) {
      const c = document.createElement("canvas");
      c.width = msg.width;
      c.height = msg.height;
      const ctx = c.getContext("2d");
      f = { img: c, ctx, id: ctx.createImageData(msg.width, msg.height), w: msg.width, h: msg.height };
    }
    const raw = new Uint8Array(n);
    for (let i = 0; i < n; i++) raw[i] = bin.charCodeAt(i);
    let gain = 1;
    if (stretch) {
      const hist = new Uint32Array(256);
      let nz = 0;
      for (let i = 0; i < n; i++) if (raw[i]) hist[raw[i]]++, nz++;
      let k = 255, seen = 0;
      while (k > 1 && seen + hist[k] <= nz * 0.01) seen += hist[k--];
      gain = 255 / k;
    }
    const d = f.id.data;
    for (let i = 0, j = 0; i < n; i++, j += 4) {
      const v = raw[i], o = (gain === 1 ? v : Math.min(255, Math.round(v * gain))) * 3;
      d[j] = lut[o];
      d[j + 1] = lut[o + 1];
      d[j + 2] = lut[o + 2];
      d[j + 3] = alphaOf ? alphaOf(v) : 255;
    }
    f.ctx.putImageData(f.id, 0, 0);
    return Object.assign(f, { raw, x0: meta.crop_x0 || 0, y0: meta.crop_y0 || 0,
                              ds: meta.downsample || 1, meta });
  }

  setFrame(msg) {
    this.frameMsg = msg;
    this.frame = View.image(msg, PALETTES[this.palette], null, this.frame, this.stretch) || this.frame;
    this.drawFlux();
  }

  setWalls(msg) {
    const lut = new Uint8ClampedArray(256 * 3).fill(0);
    for (let i = 0; i < 256; i++) lut.set([96, 104, 120], i * 3);
    this.walls = View.image(msg, lut, (v) => (v > 127 ? 230 : 0), null, false);
  }

  setPalette(name) {
    this.palette = name;
    if (this.frameMsg) this.setFrame(this.frameMsg);
  }

  // #lattice sets ctx to draw in edge coordinates: lattice coordinate u is drawn at
  // u + 0.5, so that cell x spans [x, x + 1) and the image of cell 0 starts at 0.
  #lattice(ctx) {
    ctx.setTransform(this.scale, 0, 0, this.scale, this.ox, this.oy);
  }

  drawFlux() {
    const ctx = this.fctx;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = this.palette === "grey" ? "#000" : "#fff";
    ctx.fillRect(0, 0, this.flux.width, this.flux.height);
    const f = this.frame;
    if (!f) return;
    ctx.imageSmoothingEnabled = false; // no blur: each pixel a block of cells
    this.#lattice(ctx);
    ctx.drawImage(f.img, f.x0, f.y0, f.w * f.ds, f.h * f.ds);
  }

  // drawOverlay draws everything but the flux; state: {blobs, stimuli, trails, drag}.
  drawOverlay(state) {
    const ctx = this.octx;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, this.over.width, this.over.height);
    const { w, h } = this.lattice;
    this.#lattice(ctx);
    const px = 1 / this.scale; // one canvas pixel, in lattice units
    if (this.show.walls && this.walls) {
      const f = this.walls;
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(f.img, f.x0, f.y0, f.w * f.ds, f.h * f.ds);
    }
    ctx.strokeStyle = "#999";
    ctx.lineWidth = px;
    if (w) ctx.strokeRect(0, 0, w, h);
    for (const s of state.stimuli || []) this.#stimulus(ctx, s, px, s.id === state.dragId);
    if (this.show.trails) this.#trails(ctx, state.trails, px);
    for (const b of state.blobs || []) this.#blob(ctx, b, px);
    if (state.drag) this.#drag(ctx, state.drag, px);
  }

  // Shapes in edge coordinates: cell x spans [x, x + 1) here, so a centre is x + 0.5.
  #stimulus(ctx, s, px, dragged) {
    const light = s.kind === "light";
    if (light ? !this.show.lights : !this.show.food) return;
    ctx.fillStyle = light ? "rgba(255, 210, 0, 0.30)" : "rgba(30, 170, 60, 0.35)";
    ctx.strokeStyle = light ? "rgba(200, 150, 0, 0.9)" : "rgb(20, 130, 40)";
    ctx.lineWidth = (dragged ? 3 : 1.5) * px;
    ctx.beginPath();
    if (s.shape === "rect") {
      ctx.rect(s.x, s.y, s.w, s.h);
    } else if (s.shape === "polygon") {
      s.vx.forEach((x, i) => (i ? ctx.lineTo(x + 0.5, s.vy[i] + 0.5) : ctx.moveTo(x + 0.5, s.vy[i] + 0.5)));
      ctx.closePath();
    } else if (s.shape === "disc") {
      ctx.arc(s.x + 0.5, s.y + 0.5, Math.max(s.r, 0.5), 0, 2 * Math.PI);
    } else {
      ctx.rect(s.x - 1, s.y - 1, 3, 3); // a point: its 3x3 cells
    }
    ctx.fill();
    ctx.stroke();
  }

  #blob(ctx, b, px) {
    const cx = b.cx + 0.5, cy = b.cy + 0.5;
    ctx.strokeStyle = "rgb(25, 90, 240)";
    ctx.fillStyle = "rgb(25, 90, 240)";
    if (this.show.outlines) {
      ctx.lineWidth = 1.5 * px;
      ctx.beginPath();
      ctx.ellipse(cx, cy, Math.max(2 * b.major, px), Math.max(2 * b.minor, px),
                  (b.orientation * Math.PI) / 180, 0, 2 * Math.PI);
      ctx.stroke();
    }
    if (this.show.centroids) {
      ctx.beginPath();
      ctx.arc(cx, cy, 3 * px, 0, 2 * Math.PI);
      ctx.fill();
      ctx.font = `${12 * px}px system-ui, sans-serif`;
      ctx.fillText(String(b.id), cx + 5 * px, cy - 5 * px);
    }
  }

  #trails(ctx, trails, px) {
    if (!trails) return;
    ctx.lineWidth = 1.2 * px;
    ctx.strokeStyle = "rgba(220, 40, 120, 0.75)";
    for (const pts of trails.values()) {
      if (pts.length < 2) continue;
      ctx.beginPath();
      pts.forEach((p, i) => (i ? ctx.lineTo(p.x + 0.5, p.y + 0.5) : ctx.moveTo(p.x + 0.5, p.y + 0.5)));
      ctx.stroke();
    }
  }

  #drag(ctx, d, px) {
    ctx.setLineDash([4 * px, 3 * px]);
    ctx.lineWidth = 1.5 * px;
    ctx.strokeStyle = "rgba(200, 150, 0, 0.95)";
    ctx.fillStyle = "rgba(255, 210, 0, 0.2)";
    ctx.beginPath();
    if (d.kind === "rect") ctx.rect(d.x, d.y, d.w, d.h);
    else if (d.kind === "disc") ctx.arc(d.x + 0.5, d.y + 0.5, d.r, 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
    ctx.setLineDash([]);
  }
}
