// steer.js - steering by hand, each action one request through the command service:
//   click                 attract at the cell
//   drag                  irradiate a rectangle
//   shift-drag            irradiate a disc (centre where the drag began)
//   drag a stimulus       move it (its reference point follows the mouse)
//   right-click stimulus  remove it
//   wheel / alt- or middle-drag / 0   zoom / pan / fit
// The reply, or the daemon's error, goes to the log (and errors to the banner).

const CLICK_PX = 4; // a press that moves less than this (CSS pixels) is a click

// hit is the topmost stimulus containing lattice point p, or null.
export function hit(stimuli, p) {
  for (let i = stimuli.length - 1; i >= 0; i--) {
    const s = stimuli[i];
    const ex = p.x + 0.5, ey = p.y + 0.5; // edge coordinates (view.js)
    if (s.shape === "rect" && ex >= s.x && ex < s.x + s.w && ey >= s.y && ey < s.y + s.h) return s;
    if (s.shape === "disc" && Math.hypot(p.x - s.x, p.y - s.y) <= Math.max(s.r, 1.5)) return s;
    if (s.shape === "point" && Math.abs(p.x - s.x) <= 1.5 && Math.abs(p.y - s.y) <= 1.5) return s;
    if (s.shape === "polygon" && inside(s.vx, s.vy, p.x, p.y)) return s;
  }
  return null;
}

function inside(vx, vy, x, y) {
  let c = false;
  for (let i = 0, j = vx.length - 1; i < vx.length; j = i++)
    if ((vy[i] > y) !== (vy[j] > y) && x < ((vx[j] - vx[i]) * (y - vy[i])) / (vy[j] - vy[i]) + vx[i])
      c = !c;
  return c;
}

const round2 = (v) => Math.round(v * 100) / 100;

export class Steer {
  // app: {view, state, send(request, label), redraw(), weight()}
  constructor(el, app) {
    this.el = el;
    this.app = app;
    this.press = null;
    el.addEventListener("mousedown", (e) => this.#down(e));
    window.addEventListener("mousemove", (e) => this.#move(e));
    window.addEventListener("mouseup", (e) => this.#up(e));
    el.addEventListener("contextmenu", (e) => this.#context(e));
    el.addEventListener("wheel", (e) => this.#wheel(e), { passive: false });
    window.addEventListener("keydown", (e) => {
      if (e.key === "0" && e.target === document.body) {
        app.view.fit();
        app.redraw();
      }
    });
  }

  #at(e) {
    return this.app.view.clientToLattice(e.clientX, e.clientY);
  }

  #down(e) {
    if (e.button === 1 || (e.button === 0 && e.altKey)) {
      this.press = { pan: true, cx: e.clientX, cy: e.clientY };
      e.preventDefault();
      return;
    }
    if (e.button !== 0) return;
    const p = this.#at(e);
    const s = hit(this.app.state.stimuli, p);
    this.press = { cx: e.clientX, cy: e.clientY, p, shift: e.shiftKey, stim: s, moved: false };
    e.preventDefault();
  }

  #move(e) {
    const pr = this.press;
    if (!pr) return;
    if (pr.pan) {
      const k = this.app.view.flux.width / this.app.view.flux.getBoundingClientRect().width;
      this.app.view.pan((e.clientX - pr.cx) * k, (e.clientY - pr.cy) * k);
      pr.cx = e.clientX;
      pr.cy = e.clientY;
      this.app.redraw();
      return;
    }
    if (Math.hypot(e.clientX - pr.cx, e.clientY - pr.cy) >= CLICK_PX) pr.moved = true;
    if (!pr.moved) return;
    const q = this.#at(e);
    this.app.state.drag = this.#shape(pr, q);
    this.app.state.dragId = pr.stim ? pr.stim.id : null;
    this.app.redraw();
  }

  // #shape is what a drag from pr.p to q would make, in edge coordinates for drawing.
  #shape(pr, q) {
    const a = pr.p;
    if (pr.stim) {
      const s = pr.stim, dx = q.x - a.x, dy = q.y - a.y;
      if (s.shape === "rect") return { kind: "rect", x: s.x + dx, y: s.y + dy, w: s.w, h: s.h };
      if (s.shape === "disc") return { kind: "disc", x: s.x + dx, y: s.y + dy, r: s.r };
      return { kind: "disc", x: s.x + dx, y: s.y + dy, r: 1.5 };
    }
    if (pr.shift) return { kind: "disc", x: a.x, y: a.y, r: Math.hypot(q.x - a.x, q.y - a.y) };
    const x0 = Math.round(Math.min(a.x, q.x)), y0 = Math.round(Math.min(a.y, q.y));
    const x1 = Math.round(Math.max(a.x, q.x)), y1 = Math.round(Math.max(a.y, q.y));
    return { kind: "rect", x: x0, y: y0, w: Math.max(1, x1 - x0 + 1), h: Math.max(1, y1 - y0 + 1) };
  }

  #up(e) {
    const pr = this.press;
    this.press = null;
    if (!pr || pr.pan) return;
    this.app.state.drag = null;
    this.app.state.dragId = null;
    const q = this.#at(e);
    const app = this.app;
    if (!pr.moved) {
      if (!pr.stim || e.button !== 0) {
        const x = Math.round(pr.p.x), y = Math.round(pr.p.y);
        app.send({ cmd: "attract", x, y }, `attract at (${x}, ${y})`);
      }
    } else if (pr.stim) {
      const s = pr.stim, dx = q.x - pr.p.x, dy = q.y - pr.p.y;
      const ref = s.shape === "polygon" ? { x: s.vx[0], y: s.vy[0] } : { x: s.x, y: s.y };
      const x = round2(ref.x + dx), y = round2(ref.y + dy);
      app.send({ cmd: "move", stimulus: s.id, x, y }, `move ${s.id} to (${x}, ${y})`);
    } else {
      const d = this.#shape(pr, q);
      const weight = app.weight();
      if (d.kind === "rect")
        app.send({ cmd: "irradiate", shape: "rect", x: d.x, y: d.y, w: d.w, h: d.h, weight },
                 `light rect (${d.x}, ${d.y}) ${d.w}x${d.h}`);
      else
        app.send({ cmd: "irradiate", shape: "disc", x: round2(d.x), y: round2(d.y),
                   r: round2(Math.max(1, d.r)), weight },
                 `light disc at (${round2(d.x)}, ${round2(d.y)}) r ${round2(d.r)}`);
    }
    app.redraw();
  }

  #context(e) {
    e.preventDefault();
    const s = hit(this.app.state.stimuli, this.#at(e));
    if (s) this.app.send({ cmd: "remove", stimulus: s.id }, `remove ${s.id}`);
  }

  #wheel(e) {
    e.preventDefault();
    const r = this.app.view.flux.getBoundingClientRect();
    const k = this.app.view.flux.width / r.width;
    this.app.view.zoomAt((e.clientX - r.left) * k, (e.clientY - r.top) * k,
                         Math.exp(-e.deltaY * 0.0015));
    this.app.redraw();
  }
}
