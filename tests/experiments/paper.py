#!/usr/bin/python3
"""paper.py - the paper's experiments, reproduced through the public protocol and measured.

Each experiment of paper.md (summarised at the end of MODEL.md) sets up a world from a
config under configs/paper/, drives it only with protocol commands (lockstep steps,
stimuli, and for guided ones physarum-steer) and measures its behaviour with numbers that
a threshold judges on every seed.

    paper.py BUILD_DIR SOURCE_DIR [--full] [--seeds N] [--first-seed S] [--only 3a,6] [--report DIR]

--quick (the default) runs every figure at a reduced scale for the normal test suite;
--full runs the paper's scale. --report writes DIR/REPORT.md and a PNG montage per figure
made by physarum-snap: moments of the measured seed-1 run, chosen by its state (shown()),
labelled with their steps and captioned in the report. Each figure also has a `picture`
check (PICTURES): its montage's last panel meets the metrics' conditions, judged on that
panel's own blob descriptors. Run inside a private network namespace (netns_run.sh).
The last line is "N passed, N failed".

Environment: PAPER_SCHEDULER (e.g. serial or strips) sets every world's config's
run.scheduler, and PAPER_THREADS its run.threads (run_options()): schedulers.py runs the
suite under two motor-stage schedulers and compares them. Unset, every config is as it
was before them.

Besides the checked metrics, some are reported only (no check judges them) so that runs
can be compared: the blob's drift speed (Fig 3c's p01_speed, p05_speed; Fig 4's speed),
the oscillation period (Fig 3b's osc_period) and the vacancy-domain count (Fig 3a's
vacancy_domains, Fig 3b's base_vacancy_domains and osc_vacancy_domains: see
vacancy_domains()).
"""
import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import msgpack
import zmq

A = None  # parsed arguments
_port = [7900]
CONFIGS = {}      # figure -> the configs its seed-1 run used, for --write-configs
CURRENT = [None]  # the figure being run on seed 1, or None
LAST_STEP = {}    # figure -> the last step of its recorded run
FORKS = {}        # (config text, step) -> a snapshot of a world of that config at that step
FORK_DIR = tempfile.TemporaryDirectory(prefix="paper-forks-")
FORKED = {"worlds": 0, "steps": 0, "seconds": 0.0}  # runs started from a snapshot: their
# steps not run again, and what running them took where they were run
MOMENTS = {}      # figure -> [(step, caption, state)]: the panels of its seed-1 montage
CAPTIONS = {}     # figure -> [(step asked, step drawn, caption)], for the report
# A change of the stimuli reaches STIMULI within 0.1 s (the daemon's STIMULI_GAP_S): a
# recorded run waits longer after each, so that a montage's overlay is of its panel's step.
STIMULUS_CMDS = {"attract", "irradiate", "move", "change", "remove", "clear"}
STIMULI_GAP = 0.15


# ---- talking to the daemon -------------------------------------------------------------

def run_options(config):
    """config with the motor-stage scheduler options of the environment (PAPER_SCHEDULER,
    PAPER_THREADS) in its run section, for comparing schedulers on the whole suite. A copy:
    the caller's config (the key of a fork, the configs --write-configs writes) stays as
    it is; unset, the copy is identical to it."""
    config = json.loads(json.dumps(config))
    if os.environ.get("PAPER_SCHEDULER"):
        config.setdefault("run", {})["scheduler"] = os.environ["PAPER_SCHEDULER"]
    if os.environ.get("PAPER_THREADS"):
        config.setdefault("run", {})["threads"] = int(os.environ["PAPER_THREADS"])
    return config


class World:
    """One physarumd in lockstep, on a config dict; every change goes through the protocol.
    main: the figure's measured run, whose moments its montage shows (a control run or a
    baseline is not)."""

    def __init__(self, config, record=None, main=True, keep=False, restore=None):
        """keep: with a data directory, so that save can keep a fork point; restore: start
        from that snapshot (physarumd --restore) instead of the config's setup."""
        if CURRENT[0]:
            CONFIGS.setdefault(CURRENT[0], []).append(json.loads(json.dumps(config)))
        self.record = record
        self.main = main and CURRENT[0] is not None
        _port[0] += 1
        self.endpoint = f"tcp://127.0.0.1:{_port[0]}"
        self.tmp = tempfile.TemporaryDirectory()
        path = os.path.join(self.tmp.name, "config.json")
        with open(path, "w") as f:
            json.dump(run_options(config), f)
        self.logger = None
        if record:
            self.logger = subprocess.Popen(["lcm-logger", "-q", "-f", record, "-c", "P_.*"])
            time.sleep(0.3)
        args = [os.path.join(A.build, "server", "physarumd"), "--config", path, "--endpoint",
                self.endpoint, "--prefix", "P_", "--mode", "lockstep"]
        if not record:
            args.append("--no-telemetry")
        if keep:
            args += ["--data-dir", os.path.join(self.tmp.name, "data")]
        if restore:
            args += ["--restore", restore]
        self.errlog = open(os.path.join(self.tmp.name, "daemon.log"), "w+")
        self.proc = subprocess.Popen(args, stderr=self.errlog)
        self.sock = zmq.Context.instance().socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(self.endpoint)
        self.step_no, self.blobs = 0, []
        if restore:
            self.step_no, self.blobs = self.call(cmd="status")["step"], self.call(cmd="blobs")["blobs"]

    def call(self, **req):
        self.sock.send(msgpack.packb(req))
        waited = 0
        while not self.sock.poll(200):
            waited += 0.2
            if self.proc.poll() is not None or waited > 600:
                self.errlog.seek(0)
                raise RuntimeError(f"no reply to {req}; daemon log: {self.errlog.read()[-2000:]}")
        r = msgpack.unpackb(self.sock.recv())
        if not r["ok"]:
            raise RuntimeError(f"{req} refused: {r['message']}")
        if self.logger and req["cmd"] in STIMULUS_CMDS:
            time.sleep(STIMULI_GAP)  # the overlay of the next frames shows the change
        return r

    def step(self, n):
        r = self.call(cmd="step", n=n)
        self.step_no, self.blobs = r["step"], r["blobs"]
        if self.logger:
            time.sleep(0.06)  # let a frame or two go out at this step
        return r["blobs"]

    def steer(self, *args):
        p = subprocess.run([os.path.join(A.build, "clients", "physarum-steer"), "--endpoint",
                            self.endpoint, "--lockstep", "--quiet"] + list(args),
                           capture_output=True, text=True, timeout=1800)
        self.step_no = self.call(cmd="status")["step"]
        if self.logger:  # its last light removed: in STIMULI before the next frames
            time.sleep(STIMULI_GAP)
        return p.returncode, json.loads(p.stdout.strip().splitlines()[-1])

    def frame(self, downsample=1, scale=None, kind=None, crop=None):
        """A frame's rows; kind and crop (x0, y0, w, h) as the protocol's, default the
        whole lattice's flux."""
        req = dict(cmd="frame", downsample=downsample)
        if scale:
            req["scale"] = scale
        if kind:
            req["kind"] = kind
        if crop:
            req.update(zip(("x0", "y0", "w", "h"), crop))
        r = self.call(**req)
        w = r["width"]
        d = r["data"]
        return [d[y * w:(y + 1) * w] for y in range(r["height"])]

    def close(self):
        self.proc.send_signal(signal.SIGTERM)
        rc = self.proc.wait(20)
        if rc != 0:  # a clean shutdown is part of every run (under LeakSanitizer: no leaks)
            raise RuntimeError(f"physarumd exited with {rc}")
        if self.logger:
            time.sleep(0.3)
            self.logger.send_signal(signal.SIGINT)
            self.logger.wait(20)
        self.sock.close()
        self.tmp.cleanup()


def shown(r, caption, state, step=None):
    """Marks a moment of the figure's seed-1 run (this step, or an earlier `step` at which
    this run stepped) as a panel of its montage: chosen by the run's state, with a caption
    of what it shows, and `state` (blob descriptors and numbers measured at that step) for
    the figure's picture check. The last panel is the one the check judges."""
    if r.main:
        MOMENTS.setdefault(CURRENT[0], []).append(
            (r.step_no if step is None else step, caption, state))


def largest(blobs):
    return max(blobs, key=lambda b: b["count"]) if blobs else None


def dist(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


def vacancy_domains(r, b):
    """The vacancy domains of blob b now: the connected regions (4-neighbourhood) of free,
    unoccupied cells that the blob's particles enclose. From the occupancy and walls frames
    of its bounding box grown by a cell, at full resolution (queries: they change nothing,
    and the blob analysis behind b, whose closing fills these holes, is not redone). An
    empty region that reaches the crop's border or touches a wall is outside the blob, not
    a domain; a domain may be a single cell. Returns their number."""
    st = r.call(cmd="status")
    x0, y0 = max(0, b["x0"] - 1), max(0, b["y0"] - 1)
    crop = (x0, y0, min(st["width"] - 1, b["x1"] + 1) - x0 + 1,
            min(st["height"] - 1, b["y1"] + 1) - y0 + 1)
    rows, cols = r.frame(1, kind="occupancy", crop=crop), r.frame(1, kind="walls", crop=crop)
    h, w = len(rows), len(rows[0])
    empty = [[rows[y][x] == 0 and cols[y][x] == 0 for x in range(w)] for y in range(h)]
    seen = [[False] * w for _ in range(h)]

    def region(x, y):  # flood-fills the empty region at (x, y): is it enclosed?
        stack, enclosed = [(x, y)], True
        seen[y][x] = True
        while stack:
            x, y = stack.pop()
            if x in (0, w - 1) or y in (0, h - 1):
                enclosed = False
            for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
                if 0 <= nx < w and 0 <= ny < h:
                    if cols[ny][nx]:
                        enclosed = False
                    elif empty[ny][nx] and not seen[ny][nx]:
                        seen[ny][nx] = True
                        stack.append((nx, ny))
        return enclosed

    return sum(region(x, y) for y in range(h) for x in range(w)
               if empty[y][x] and not seen[y][x])


def base_config(seed, side, n, osc=False, pid=0.05, so=15, x=None, y=None, arena=None):
    cfg = {"seed": seed, "params": {"oscillatory": osc, "pID": pid, "SO": so},
           "arena": arena or {"width": side, "height": side},
           "setup": [{"cmd": "add_blob", "x": side / 2 if x is None else x,
                      "y": side / 2 if y is None else y, "n": n}],
           "telemetry": {"blobs_every": 10, "frame_hz": 30, "frame_max_bytes": 60000}}
    return cfg


def scaled(quick, full):
    return full if A.full else quick


# ---- the experiments -------------------------------------------------------------------
# Each returns a dict of measurements for one seed; CHECKS below judges them.

def fig3a(seed, w):
    """Condensation, then an attractant held beside the blob and removed."""
    side, n = scaled((160, 3000), (256, 9380))
    r, _ = condensed(base_config(seed, side, n), scaled(400, 800), w)
    try:
        b0 = largest(r.step(10))
        drift_from = (b0["cx"], b0["cy"])
        r.step(scaled(100, 500))
        # A resting blob's eccentricity wanders by about 0.1: it is judged over 500 steps.
        pre = [largest(r.step(100)) for _ in range(5)]
        b1 = pre[-1]
        shown(r, "condensed: a round blob with regular vacancy domains", {"b": b1})
        before, drift = b1["circularity"], dist(drift_from, (b1["cx"], b1["cy"]))
        holes = vacancy_domains(r, b1)  # reported only: the condensed blob's
        edge = b1["x1"]
        sid = r.call(cmd="attract", x=min(side - 3, edge + 10), y=b1["cy"], radius=3,
                     value=scaled(100, 300))["stimulus"]
        # A larger blob takes longer to answer: the paper-scale one is held longer.
        held = []
        for _ in range(scaled(6, 20)):
            held.append((largest(r.step(100)), r.step_no))
        most, most_at = max(held, key=lambda h: h[0]["eccentricity"])
        shown(r, "deformed towards the attractant (red disc: its position)", {"b": most},
              step=most_at)
        held = [b for b, _ in held]
        r.call(cmd="remove", stimulus=sid)
        # The paper-scale blob takes 6,000 to 8,000 steps to settle back (measured).
        settle = scaled(4000, 8500)
        mid = largest(r.step(settle // 4))
        shown(r, f"attractant removed {settle // 4} steps ago: recovering", {"b": mid})
        r.step(settle - settle // 4)
        post = [largest(r.step(100)) for _ in range(5)]
        ecc_before = statistics.mean(b["eccentricity"] for b in pre)
        ecc_during = max(b["eccentricity"] for b in held)
        shown(r, "recovered: its minimal round shape again",
              {"b": post[-1], "limit": (ecc_before + ecc_during) / 2})
        # Circularity barely notices a pseudopod; the second moments do.
        return {"circularity": before, "drift": drift, "vacancy_domains": holes,
                "circ_during": min(b["circularity"] for b in held),
                "circ_after": post[-1]["circularity"],
                "ecc_before": ecc_before, "ecc_during": ecc_during,
                "ecc_after": statistics.mean(b["eccentricity"] for b in post)}
    finally:
        r.close()


def block_series(r, steps, ds):
    """Per-block flux time series of the collective (frames downsampled by ds, fixed scale)."""
    series = None
    for _ in range(steps):
        r.step(1)
        f = r.frame(ds, scale=6.0)
        flat = [v for row in f for v in row]
        if series is None:
            series = [[] for _ in flat]
        for i, v in enumerate(flat):
            series[i].append(v)
    return [s for s in series if statistics.mean(s) > 20]  # blocks inside the blob


def spectrum(series):
    """Mean power spectrum of the linearly detrended series (index k: period n/k steps),
    and their mean relative fluctuation."""
    n = len(series[0])
    ts = range(n)
    tm = (n - 1) / 2
    power = [0.0] * (n // 2)
    for s in series:
        m = statistics.mean(s)
        slope = sum((t - tm) * (v - m) for t, v in zip(ts, s)) / sum((t - tm) ** 2 for t in ts)
        x = [v - m - slope * (t - tm) for t, v in zip(ts, s)]
        for k in range(1, n // 2):
            re = sum(x[t] * math.cos(2 * math.pi * k * t / n) for t in ts)
            im = sum(x[t] * math.sin(2 * math.pi * k * t / n) for t in ts)
            power[k] += (re * re + im * im) / n
    amp = statistics.mean(statistics.pstdev(s) / max(1e-9, statistics.mean(s)) for s in series)
    return power, amp


def dominant_period(osc, base, n):
    """The period at which the oscillatory spectrum exceeds the non-oscillatory one most
    (both smoothed over three bins), over periods of 8 steps to a quarter of the window,
    and how far that excess stands above its median over the band. Against the baseline,
    because a flux series has most power at its longest periods whether it oscillates or
    not: the raw spectrum's peak is only the edge of the band."""
    band = range(4, n // 8 + 1)
    smooth = lambda p, k: (p[k - 1] + p[k] + p[k + 1]) / 3
    excess = {k: smooth(osc, k) / max(1e-12, smooth(base, k)) for k in band}
    k = max(band, key=lambda i: excess[i])
    return n / k, excess[k] / statistics.median(excess.values()), k in (band[0], band[-1])


def fig3b(seed, w):
    """Onset of oscillation: regional flux series, oscillatory pID 0.05 against baseline."""
    side, n, window = scaled((128, 2000, 512), (256, 9380, 1024))
    spectra, out = {}, {}
    for osc in (False, True):
        r, blobs = condensed(base_config(seed, side, n, osc=False), scaled(400, 800),
                             w if osc else None, main=osc)
        try:
            b = largest(blobs)
            shown(r, "non-oscillatory: regular vacancy domains", {"b": b})
            if osc:
                r.call(cmd="set", params={"oscillatory": True, "pID": 0.05})
                # onset within a few hundred steps
                shown(r, "switched to oscillatory (pID 0.05) 100 steps ago",
                      {"b": largest(r.step(100))})
                shown(r, "300 steps on: the measured window begins",
                      {"b": largest(r.step(200))})
            key = "osc" if osc else "base"
            spectra[key], out[key + "_amplitude"] = spectrum(block_series(r, window, 8))
            out[key + "_vacancy_domains"] = vacancy_domains(r, largest(r.blobs))  # reported
            shown(r, f"the end of the {window}-step window whose flux is measured",
                  {"b": largest(r.blobs), "n": n})
        finally:
            r.close()
    period, strength, at_edge = dominant_period(spectra["osc"], spectra["base"], window)
    out.update(osc_period=period, osc_strength=strength, osc_at_edge=int(at_edge))
    return out


def fig3c(seed, w):
    """Amoeboid movement: pID 0.01 against 0.05, in an arena large enough that the walls
    do not stop either within the window."""
    side, n = scaled((256, 3000), (384, 9380))
    out = {}
    for pid in (0.05, 0.01):
        r = World(base_config(seed, side, n, osc=True, pid=pid), w if pid == 0.01 else None,
                  main=pid == 0.01)
        try:
            r.step(300)
            b0 = largest(r.step(10))
            shown(r, "pID 0.01: the window's start (blue cross: its centroid)", {"b": b0})
            area, cur, k, path = [], b0, scaled(10, 20), 0.0
            for i in range(k):
                prev, cur = cur, largest(r.step(60))
                area.append(cur["area"])
                path += dist((prev["cx"], prev["cy"]), (cur["cx"], cur["cy"]))
                if i == k // 2 - 1:
                    shown(r, "half-way: the boundary surges, the blob moves", {"b": cur})
            key = "p01" if pid == 0.01 else "p05"
            shown(r, "the window's end: moved away from where it was",
                  {"b": cur, "b0": b0, "p05": out.get("p05_move", 0.0)})
            out[key + "_move"] = dist((b0["cx"], b0["cy"]), (cur["cx"], cur["cy"]))
            # Reported only: the drift speed, cells/step along the centroid's path sampled
            # every 60 steps (as Fig 4's speed, every 25); _move is the net displacement.
            out[key + "_speed"] = path / (60 * k)
            # Distortion of the boundary: how much the outline surges in and out, as the
            # blob's area changes from one sample to the next, relative to its mean. The
            # successive changes leave out the area's slow drift as the blob moves, which
            # a standard deviation counts too. (Its mean shape stays near a disc for both
            # pIDs: circularity and eccentricity do not separate them.)
            surge = statistics.mean(abs(a - b) for a, b in zip(area, area[1:]))
            out[key + "_distortion"] = surge / statistics.mean(area)
        finally:
            r.close()
    return out


def fig4(seed, w):
    """A small fragment moving persistently: straightness and speed in the open, and
    whether it reverses at the arena's boundary (turns back whole, rather than spreading
    along it).

    The boundary is a wall SO (9) cells thick, the thinnest through which no sensor of a
    particle on a free cell reaches off the lattice: a particle then perceives the
    boundary as the paper's particles do an arena image's, as a region without trail,
    and turns back to its collective. Within SO cells of the lattice's edge, MODEL.md's
    rule for a sensor off the lattice (rotate +RA, whatever the trail says) takes over
    instead: every particle there turns the same way, so the fragment runs along the edge,
    flattens and breaks up (at the bare edge, and with a 1-cell wall). A 3-cell wall
    leaves that rule 6 cells deep: the fragment turns back, but lingers (README "The
    paper's experiments" has the measurements)."""
    side, T = scaled(300, 400), 9
    # The arena image (configs/paper/arenas/fig4_SIDE.pgm): free, walled by T cells.
    image = os.path.join(A.source, "configs", "paper", "arenas", f"fig4_{side}.pgm")
    cfg = base_config(seed, side, 900, osc=False, so=T, arena={"image": image})
    free = side - 1 - T  # the last free cell

    def wall_gap(x, y):  # cells from the nearest wall's face
        return min(x - T, y - T, free - x, free - y)

    r = World(cfg, w)
    try:
        r.step(300)
        r.call(cmd="set", params={"oscillatory": True, "pID": 0.001})
        b = largest(r.step(100))
        shown(r, "a fragment of 900 particles, just switched to pID 0.001", {"b": b})
        pts = []
        for _ in range(scaled(120, 200)):
            b = largest(r.step(25))
            pts.append((b["cx"], b["cy"], b["id"], b["count"], r.step_no, b))
        ratios, speeds, first_open = [], [], None
        for i in range(len(pts) - 8):
            win = pts[i:i + 9]
            if min(wall_gap(x, y) for x, y, *_ in win) < 30:
                continue  # persistence is judged in the open
            path = sum(dist(win[k][:2], win[k + 1][:2]) for k in range(8))
            ratios.append(dist(win[0][:2], win[-1][:2]) / max(1e-9, path))
            speeds.append(path / 200)
            if first_open is None and ratios[-1] > 0.8:
                first_open = win[-1]
        if first_open:
            shown(r, "moving in a straight line in the open",
                  {"b": first_open[5]}, step=first_open[4])
        # A reversal: the whole fragment (same id, > 80 % of its particles) comes within
        # 30 cells of a wall and then leaves that band again.
        reversals, near, at_wall = 0, False, None
        for x, y, bid, count, step, b in pts:
            d = wall_gap(x, y)
            whole = count > 0.8 * 900 and bid == pts[0][2]
            if whole and d < 30:
                near = True
                at_wall = at_wall or (step, b)
            elif whole and near and d > 45:
                reversals, near = reversals + 1, False
                if reversals == 1:
                    shown(r, "at the arena's boundary (a wall SO thick), whole", {"b": at_wall[1]},
                          step=at_wall[0])
                    shown(r, "turned back whole: moving away from the wall in the open",
                          {"b": b, "id": pts[0][2], "gap": d}, step=step)
        return {"straightness": statistics.median(ratios) if ratios else 0.0,
                "speed": statistics.mean(speeds) if speeds else 0.0, "reversals": reversals,
                "open_windows": len(ratios)}
    finally:
        r.close()


def condensed(config, steps, record=None, control=False, main=True):
    """A World of config at step `steps`, and the blobs there. The same seed and config
    give the same bits at every step, and a snapshot restores them exactly, so a world
    that an earlier run of this suite already took there starts from that run's snapshot
    (physarumd --restore) instead of running the steps again. A recorded run (its montage
    starts at step 0) and the first run of a config always step from 0; the first keeps
    its snapshot for the next. control: a control run (twin); main: as for World."""
    key = (json.dumps(config, sort_keys=True), steps)
    if record is None and key in FORKS:
        path, took = FORKS[key]
        r = twin(config, restore=path) if control else World(config, main=main, restore=path)
        FORKED["worlds"] += 1
        FORKED["steps"] += steps
        FORKED["seconds"] += took
        return r, r.blobs
    keep = key not in FORKS
    r = twin(config, keep=keep) if control else World(config, record, main=main, keep=keep)
    t = time.time()
    blobs = r.step(steps)
    took = time.time() - t
    if key not in FORKS:
        name = f"fork-{len(FORKS)}"
        r.call(cmd="save", name=name)
        path = os.path.join(FORK_DIR.name, name + ".snap")
        os.replace(os.path.join(r.tmp.name, "data", "saved", name + ".snap"), path)
        FORKS[key] = (path, took)
    return r, blobs


def twin(config, **kw):
    """A World on the same config, left out of the configs written out: a control run."""
    saved, CURRENT[0] = CURRENT[0], None
    try:
        return World(config, main=False, **kw)
    finally:
        CURRENT[0] = saved


def reach(r, b, y, side):
    """How far a blob extends beyond its centroid towards +x along the row band y +- 3
    (the source's): its farthest occupied cell there, in cells."""
    x0, y0 = int(b["cx"]), max(0, int(y) - 3)
    f = r.call(cmd="frame", kind="occupancy", x0=x0, y0=y0, w=side - x0, h=7, downsample=1)
    cols = [i % f["width"] for i, v in enumerate(f["data"]) if v]
    return x0 + max(cols) - b["cx"] if cols else 0.0


def fig5(seed, w):
    """Attraction: a pseudopod towards a source near the edge, engulfing, consumption, and
    the return to its previous shape. A twin run without the source is the control: on the
    same seed it is the same blob until the source appears, and an oscillating blob's
    shape wanders by itself (at paper scale its eccentricity spans 0.3 to 0.8), so only the
    difference from the twin is the source's doing."""
    side, n = scaled((256, 3000), (400, 9380))
    # Left of centre: drawn to the source the blob travels right, and at the bare lattice
    # edge it would spread along it (see Fig 4) instead of rounding up.
    cfg = base_config(seed, side, n, osc=True, pid=0.05, x=side * scaled(0.35, 0.4))
    settle = scaled(400, 1500)  # 9,380 particles take longer to round up
    r, blobs = condensed(cfg, settle, w)
    c = None
    try:
        b = largest(blobs)
        c, _ = condensed(cfg, settle, control=True)  # the same world: forked from r's
        src = (b["x1"] + 10, b["cy"])
        r.call(cmd="attract", x=src[0], y=src[1], radius=2, value=20, covered=2.5,
               capacity=scaled(1500, 3000))
        engulfed_at, gap0, lead = None, dist(src, (b["cx"], b["cy"])), [(0.0, 0, b)]
        for i in range(scaled(300, 500)):
            b, bc = largest(r.step(10)), largest(c.step(10))
            if i == 0:
                shown(r, "the source placed beside the blob (red disc)", {"b": b})
            stims = r.call(cmd="list")["stimuli"]
            if engulfed_at is None:
                lead.append((reach(r, b, src[1], side) - reach(c, bc, src[1], side), r.step_no, b))
                if stims and stims[0]["is_covered"]:
                    engulfed_at = r.step_no
                    most = max(lead, key=lambda x: x[0])
                    if most[1]:
                        shown(r, f"pseudopod: its front {most[0]:.0f} cells further towards "
                              "the source than the twin's", {"b": most[2]}, step=most[1])
                    shown(r, "the source engulfed", {"b": b})
            if not stims:
                break
        exhausted = not stims
        after, ctrl = [], []
        for _ in range(scaled(10, 20)):
            after.append(largest(r.step(100)))
            ctrl.append(largest(c.step(100)))
        ecc_control = statistics.mean(x["eccentricity"] for x in ctrl)
        shown(r, "the source consumed: round again", {"b": after[-1], "ctrl": ecc_control,
                                                      "exhausted": exhausted})
        return {"elongation": max(x[0] for x in lead), "engulfed": engulfed_at or -1,
                "exhausted": int(exhausted), "gap0": gap0,
                "ecc_after": statistics.mean(x["eccentricity"] for x in after),
                "ecc_control": ecc_control,
                "circ_after": statistics.mean(x["circularity"] for x in after)}
    finally:
        r.close()
        if c:
            c.close()


def fig6(seed, w):
    """Repulsion: light over part of the blob drives it out."""
    side, n = scaled((160, 3000), (256, 9380))
    r = World(base_config(seed, side, n, osc=True, pid=0.05), w)
    try:
        b = largest(r.step(400))
        lit = dict(x=0, y=0, w=b["cx"], h=side)
        r.call(cmd="irradiate", shape="rect", weight=0.5, **lit)
        shown(r, "before the light: the blob at rest", {"b": b})
        frac, k = [], scaled(8, 12)
        for i in range(k):
            f = r.call(cmd="frame", kind="occupancy", x0=0, y0=0, w=max(1, int(b["cx"])), h=side,
                       downsample=1)
            inside = sum(f["data"]) / 255
            frac.append(inside / n)
            if i in (1, k // 2, k - 1):
                shown(r, ["its left half lit (yellow) 100 steps ago",
                          "moving out of the light",
                          "out of the light"][(i > 1) + (i == k - 1)],
                      {"b": largest(r.blobs), "lit": frac[-1]})
            r.step(100)
        return {"lit_start": frac[0], "lit_end": frac[-1], "lit_mid": frac[len(frac) // 2]}
    finally:
        r.close()


def fig7a(seed, w):
    """Cleavage: a band of light through a 5,000-particle blob splits it in two."""
    side, n = scaled((192, 5000), (256, 5000))
    r = World(base_config(seed, side, n, osc=True, pid=0.05), w)
    try:
        b = largest(r.step(400))
        shown(r, f"one blob of {n} particles", {"b": b})
        pid0 = b["id"]
        r.call(cmd="irradiate", shape="rect", x=b["cx"] - 7, y=0, w=14, h=side, weight=0.1)
        for i in range(scaled(30, 40)):
            blobs = [x for x in r.step(50) if x["count"] > 0.2 * n]
            if i == 1:
                shown(r, "a band of light (yellow) through its middle: it narrows",
                      {"b": largest(blobs)})
            if len(blobs) >= 2:
                break
        parts = sorted(blobs, key=lambda x: -x["count"])
        shown(r, "cleaved into two blobs", {"parts": parts, "pid0": pid0, "n": n})
        split = len(parts) >= 2
        return {"parts": len(parts), "steps": r.step_no - 400,
                "smaller_share": parts[1]["count"] / n if split else 0.0,
                "lineage": int(split and parts[1]["parent"] == pid0 and parts[0]["id"] == pid0)}
    finally:
        r.close()


def fig7b(seed, w):
    """Fusion: the smaller of two blobs is pushed by light towards the larger; they fuse."""
    side = scaled(200, 256)
    cfg = base_config(seed, side, 2500, osc=True, pid=0.05, x=side * 0.3, y=side / 2)
    cfg["setup"].append({"cmd": "add_blob", "x": side * 0.75, "y": side / 2, "n": 1200})
    r = World(cfg, w)
    try:
        blobs = sorted(r.step(300), key=lambda b: -b["count"])
        big, small = blobs[0], blobs[1]
        shown(r, "two blobs; the smaller (right) is pushed by light at its rear", {"b": small})
        rc, summary = r.steer("--blob", str(small["id"]), "--goal", f"{big['cx']},{big['cy']}",
                              "--tolerance", str(math.sqrt(big["area"] / math.pi)),
                              "--max-steps", str(scaled(8000, 12000)), "--every", "20")
        r.call(cmd="clear")
        shown(r, "brought within sensing distance; the light removed", {"b": largest(r.step(20))})
        after = r.step(280)
        merged = [b for b in after if b["count"] > 0.8 * 3700]
        shown(r, "fused into one blob", {"merged": merged, "big": big["id"], "small": small["id"]})
        return {"fused": int(bool(merged)),
                "absorbed": int(bool(merged) and small["id"] in merged[0]["absorbed"]),
                "kept_larger_id": int(bool(merged) and merged[0]["id"] == big["id"]),
                "steps": summary["steps"]}
    finally:
        r.close()


def hold_beyond(r, exit_x, h, light_x0, what, window=(600, 1000)):
    """After arrival: a light over the obstacle behind the blob (x from light_x0 to the
    exit, the paper's light at its rear, held still) for the re-forming window, sampled
    every 100 steps. Without it the blob goes back: the push leaves part of it behind
    the exit (in 8a 6 to 10 %, in 8c up to 42 % among the posts), and the rest follows
    that part back into the obstacle (README "The paper's experiments"). Returns the samples inside the window and how far
    behind the exit the blob's centroid came, in blob radii beyond it (min over the
    window: (cx - exit) / radius)."""
    r.call(cmd="irradiate", shape="rect", x=light_x0, y=0, w=exit_x - light_x0, h=h, weight=0.1)
    samples, start = [], r.step_no
    for k in range(1, window[1] // 100 + 1):
        b = largest(r.step(100))
        if k * 100 >= window[0]:
            samples.append((b, k * 100))
    clear = min((b["cx"] - exit_x) / math.sqrt(b["area"] / math.pi) for b, _ in samples)
    # The montage's re-formed panel: the window's sample of median circularity, a typical
    # moment of what the mean judges (a single sample's circularity wanders by 0.1).
    typical = sorted(samples, key=lambda s: s[0]["circularity"])[len(samples) // 2]
    shown(r, f"{typical[1]} steps on: re-formed beyond {what} (light on it behind the blob; "
          "the window's median circularity)", {"b": typical[0], "exit": exit_x},
          step=start + typical[1])
    return [b for b, _ in samples], clear


def fig8a(seed, w):
    """A 52 px blob pushed through a 30 px channel (x 120 to 160) re-forms beyond it."""
    cfg = json.load(open(os.path.join(A.source, "configs", "fig8a_channel.json")))
    cfg["seed"] = seed
    cfg["arena"]["image"] = os.path.join(A.source, "configs", "arenas", "channel.pgm")
    r = World(cfg, w)
    try:
        b = largest(r.step(200))
        shown(r, "a blob of about 52 px before the channel", {"b": b})
        before, diameter = b["circularity"], 2 * math.sqrt(b["area"] / math.pi)
        # The goal is just past the exit, so that the blob has room to re-form before it
        # wanders into the far wall.
        rc, summary = r.steer("--goal", "200,80", "--tolerance", "10", "--max-steps", "20000")
        r.call(cmd="clear")
        after_b = largest(r.step(10))
        shown(r, "pushed through (light at its rear): arrived, its tail still in the channel",
              {"b": after_b})
        samples, clear = hold_beyond(r, 160, 160, 120, "the channel")
        circ = statistics.mean(s["circularity"] for s in samples)
        return {"diameter": diameter, "arrived": int(rc == 0), "beyond": after_b["cx"],
                "circ_arrival": after_b["circularity"], "circ_reformed": circ,
                "stays": clear, "x0_min": min(s["x0"] for s in samples),
                "circ_before": before, "steps": summary["steps"]}
    finally:
        r.close()


def arena_config(seed, image, n, x, y):
    cfg = base_config(seed, 0, n, osc=True, pid=0.05, x=x, y=y,
                      arena={"image": os.path.join(A.source, "configs", "paper", "arenas", image)})
    return cfg


def push_parts(r, target, rounds, min_count):  # target(blob) -> (x, y)
    """Guides every sizeable part separately: one light behind each, towards target,
    moved as the part moves (the paper's separate guidance of the cleaved parts). Returns
    the most parts seen at once."""
    lights, most = {}, 1
    for _ in range(rounds):
        parts = [b for b in r.step(40) if b["count"] >= min_count]
        most = max(most, len(parts))
        for b in parts:
            tx, ty = target(b)
            dx, dy = tx - b["cx"], ty - b["cy"]
            d = math.hypot(dx, dy) or 1
            rad = math.sqrt(b["area"] / math.pi)
            x, y = b["cx"] - dx / d * rad, b["cy"] - dy / d * rad
            if b["id"] in lights:
                r.call(cmd="move", stimulus=lights[b["id"]], x=x, y=y)
                r.call(cmd="change", stimulus=lights[b["id"]], r=max(3.0, rad))
            else:
                lights[b["id"]] = r.call(cmd="irradiate", shape="disc", x=x, y=y,
                                         r=max(3.0, rad), weight=0.3)["stimulus"]
        gone = set(lights) - {b["id"] for b in parts}
        for bid in gone:  # absorbed or dissolved: its light goes
            r.call(cmd="remove", stimulus=lights.pop(bid))
        if parts and min(b["x0"] for b in parts) > 195:
            break
    r.call(cmd="clear")
    return most


def fig8b(seed, w):
    """As in the paper: the blob is split by light at the entrance of two channels, the two
    parts are guided separately through them, and they re-fuse near the exit.

    Arena (configs/paper/arenas/two_channels.pgm): open left and right regions, a wall
    block at x 130-189 pierced by two 24-cell channels (y 50-73 and 106-129), and a
    divider tip at x 110-129, y 80-99. The blob is pushed against the tip, a band of light
    from the left wall to the tip cleaves it, and then each part has a light of its own:
    a screen from the left wall up to just behind the part, over its half of the arena,
    advanced step by step as the part moves on, which drives the part through its channel
    and out (a light beside a part in a 24-cell channel would lie on the walls)."""
    r = World(arena_config(seed, "two_channels.pgm", 2500, 60, 90), w)
    try:
        r.step(200)
        r.steer("--goal", "98,90", "--tolerance", "6", "--max-steps", "4000")
        r.call(cmd="clear")
        band = r.call(cmd="irradiate", shape="rect", x=0, y=82, w=112, h=16, weight=0.1)
        parts, most = [], 1
        for i in range(40):
            parts = [b for b in r.step(50) if b["count"] >= 300]
            most = max(most, len(parts))
            if i == 0:
                shown(r, "pushed against the divider's tip; a band of light cleaves it",
                      {"b": largest(parts)})
            if len(parts) >= 2:
                break
        shown(r, "split in two at the entrance", {"parts": parts})
        r.call(cmd="remove", stimulus=band["stimulus"])
        halves = [(0, 90), (90, 90)]  # (y, h) of each part's screen: above and below the tip
        screens = []
        for y, h in halves:
            mine = [b for b in parts if (b["cy"] < 90) == (y == 0)]
            x = max(1.0, min(b["x0"] for b in mine) - 4.0) if mine else 1.0
            sid = r.call(cmd="irradiate", shape="rect", x=0, y=y, w=x, h=h, weight=0.1)["stimulus"]
            screens.append([sid, x])
        # Each screen advances 8 cells per 40 steps (a part's pace in its channel) and
        # stops 10 cells past the exit, so both parts leave their channels.
        ids = {b["id"] for b in parts}
        separate, fused_at = 0, None
        while min(x for _, x in screens) < 200:
            blobs = r.step(40)
            big = [b for b in blobs if b["count"] >= 300]
            most = max(most, len(big))
            in_channels = [b for b in big if 130 <= b["cx"] < 190]
            both = (len(in_channels) == 2 and min(b["cy"] for b in in_channels) < 74
                    and max(b["cy"] for b in in_channels) > 105)
            if both and not separate:
                shown(r, "guided separately: one part in each channel", {"parts": in_channels})
            separate |= both
            for b in big:  # the first blob holding both parts: where they re-fused
                if fused_at is None and b["id"] in ids and ids - {b["id"]} <= set(b["absorbed"]):
                    fused_at = b["cx"]
                    shown(r, "re-fused near the exit", {"b": b})
            for s in screens:
                s[1] = min(200.0, s[1] + 8.0)
                r.call(cmd="change", stimulus=s[0], w=s[1])
        r.step(scaled(200, 300))
        r.call(cmd="clear")
        main = largest(r.step(scaled(200, 300)))
        refused = int(len(ids) == 2 and main["id"] in ids and ids - {main["id"]} <= set(main["absorbed"]))
        shown(r, "one blob again, beyond the channels", {"b": main, "refused": refused, "n": 2500})
        return {"most_parts": most, "separate": int(separate), "beyond": main["cx"],
                "x0": main["x0"], "share": main["count"] / 2500, "refused": refused,
                "fused_at": fused_at if fused_at is not None else -1}
    finally:
        r.close()


def fig8c(seed, w):
    """A tortuous grating (posts at x 110 to 179) traversed; the blob re-forms beyond it."""
    r = World(arena_config(seed, "grating.pgm", 2000, 55, 90), w)
    try:
        b = largest(r.step(200))
        shown(r, "a blob of 2,000 particles before the grating", {"b": b})
        before = b["circularity"]
        rc, summary = r.steer("--goal", "240,90", "--tolerance", "12", "--max-steps", "30000",
                              "--strategy", "both")
        r.call(cmd="clear")
        b = largest(r.step(10))
        at_arrival = b["count"] / 2000
        shown(r, "pushed through the posts: arrived, parts still among them", {"b": b})
        # The posts may hold parts back; lit, they rejoin by mutual attraction: the share
        # is counted at the window's end, not on arrival.
        samples, clear = hold_beyond(r, 180, 180, 105, "the grating")
        circ = statistics.mean(s["circularity"] for s in samples)
        b = samples[-1]
        return {"arrived": int(rc == 0), "share": b["count"] / 2000, "at_arrival": at_arrival,
                "circ_before": before, "circ_reformed": circ, "stays": clear,
                "x0_min": min(s["x0"] for s in samples), "steps": summary["steps"]}
    finally:
        r.close()


CHECKS = {
    # figure: (title, [(metric, expectation text, predicate)]), predicates on one seed's dict
    "3a": ("condensation, deformation and recovery", fig3a, [
        ("circularity", "round blob (> 0.85)", lambda m: m["circularity"] > 0.85),
        ("drift", "stays in place (< 4 cells)", lambda m: m["drift"] < 4),
        ("ecc_during", "deformed by the attractant (eccentricity up by > 0.2, at least doubled)",
         lambda m: m["ecc_during"] > max(m["ecc_before"] + 0.2, 2 * m["ecc_before"])),
        ("ecc_after", "recovers once it is removed (eccentricity back below half the rise)",
         lambda m: m["ecc_after"] < (m["ecc_before"] + m["ecc_during"]) / 2),
        ("circ_after", "round again (> 0.9)", lambda m: m["circ_after"] > 0.9)]),
    "3b": ("onset of oscillation", fig3b, [
        ("osc_amplitude", "regional flux fluctuates (1.5x the non-oscillatory baseline)",
         lambda m: m["osc_amplitude"] > 1.5 * m["base_amplitude"]),
        ("osc_strength", "a dominant period stands out: the power over the baseline's peaks "
         "at > 1.6x its median over periods 8 to 128", lambda m: m["osc_strength"] > 1.6),
        ("osc_period", "period in steps (reported; the paper gives none): inside the band, "
         "not at its edge", lambda m: m["osc_at_edge"] == 0)]),
    "3c": ("amoeboid movement with pID 0.01", fig3c, [
        ("p01_move", "net movement (more than pID 0.05, and > 10 cells)",
         lambda m: m["p01_move"] > 10 and m["p01_move"] > m["p05_move"]),
        ("p01_distortion", "larger boundary distortion: the outline surges (the area's change "
         "between samples 60 steps apart 1.5x that of pID 0.05)",
         lambda m: m["p01_distortion"] > 1.5 * m["p05_distortion"])]),
    "4": ("a small fragment moving persistently", fig4, [
        ("straightness", "persistent direction (median net / path over 200 steps in the open > 0.8)",
         lambda m: m["straightness"] > 0.8),
        ("speed", "moves (> 0.05 cells/step)", lambda m: m["speed"] > 0.05),
        ("reversals", "reverses at the boundary (at least once)", lambda m: m["reversals"] >= 1)]),
    "5": ("attraction, engulfing and consumption", fig5, [
        ("elongation", "pseudopod: the front reaches towards the source (beyond the centroid, "
         "> 3 cells further than in the twin without a source, before engulfing)",
         lambda m: m["elongation"] > 3),
        ("engulfed", "the blob engulfs the source", lambda m: m["engulfed"] > 0),
        ("exhausted", "the source is consumed", lambda m: m["exhausted"] == 1),
        ("ecc_after", "its previous shape again once the source is consumed (mean eccentricity "
         "within 0.1 of the twin's over the next 1,000 steps, 2,000 at paper scale; "
         "circularity > 0.85)",
         lambda m: m["ecc_after"] < m["ecc_control"] + 0.1 and m["circ_after"] > 0.85)]),
    "6": ("repulsion by light", fig6, [
        ("lit_start", "setup check: half the blob lit at first (> 0.35)", lambda m: m["lit_start"] > 0.35),
        ("lit_end", "driven out of the light (< 0.1)", lambda m: m["lit_end"] < 0.1)]),
    "7a": ("cleavage by a band of light", fig7a, [
        ("parts", "two blobs", lambda m: m["parts"] >= 2),
        ("smaller_share", "each a sizeable share (> 0.2)", lambda m: m["smaller_share"] > 0.2),
        ("lineage", "the split is in the lineage", lambda m: m["lineage"] == 1)]),
    "7b": ("fusion of two blobs guided together", fig7b, [
        ("fused", "one blob afterwards", lambda m: m["fused"] == 1),
        ("kept_larger_id", "it keeps the larger blob's id", lambda m: m["kept_larger_id"] == 1),
        ("absorbed", "the lineage records the absorbed blob", lambda m: m["absorbed"] == 1)]),
    "8a": ("a 52 px blob through a 30 px channel", fig8a, [
        ("diameter", "setup check: a blob of about 52 px (45 to 60)", lambda m: 45 <= m["diameter"] <= 60),
        ("arrived", "passes the channel (centroid beyond x = 185)",
         lambda m: m["arrived"] == 1 and m["beyond"] > 185),
        ("stays", "stays beyond it for the re-forming window: at every sample 600 to 1000 steps "
         "after arrival (every 100; light on the channel behind it), the centroid beyond the "
         "exit (x = 160) by at least half a radius, so >= 80 % of a disc lies beyond",
         lambda m: m["arrived"] == 1 and m["stays"] >= 0.5),
        ("circ_reformed", "re-forms beyond it (arrived, stays, and mean circularity over those "
         "samples > 0.8)", lambda m: m["arrived"] == 1 and m["beyond"] > 185 and m["stays"] >= 0.5
         and m["circ_reformed"] > 0.8)]),
    "8b": ("split at two channels, re-fused", fig8b, [
        ("most_parts", "split in two at the entrance", lambda m: m["most_parts"] >= 2),
        ("separate", "guided separately: one part in each channel at once",
         lambda m: m["separate"] == 1),
        ("fused_at", "re-fused near the exit (x = 190): centroid of the fused blob in 170..240",
         lambda m: 170 <= m["fused_at"] <= 240),
        ("beyond", "through: the re-fused blob beyond the channels' exit (x > 190)",
         lambda m: m["beyond"] > 190),
        ("refused", "one blob with most particles (> 0.8); the other part absorbed in its lineage",
         lambda m: m["share"] > 0.8 and m["refused"] == 1)]),
    "8c": ("a tortuous grating", fig8c, [
        ("arrived", "traversed (centroid within 12 cells of the far goal)", lambda m: m["arrived"] == 1),
        ("share", "most of the blob came through (arrived, and a share > 0.8 1,000 steps after)",
         lambda m: m["arrived"] == 1 and m["share"] > 0.8),
        ("stays", "clear of the grating for the re-forming window: at every sample 600 to 1000 "
         "steps after arrival (every 100; light on the posts behind it), the centroid beyond "
         "the last posts (x = 180) by at least half a radius",
         lambda m: m["arrived"] == 1 and m["stays"] >= 0.5),
        ("circ_reformed", "re-forms clear of it (arrived, stays, and mean circularity over those "
         "samples > 0.8)",
         lambda m: m["arrived"] == 1 and m["stays"] >= 0.5 and m["circ_reformed"] > 0.8)]),
}


def beyond(s):
    """Radii by which a panel's blob lies beyond the obstacle's exit."""
    b = s["b"]
    return (b["cx"] - s["exit"]) / math.sqrt(b["area"] / math.pi)


# figure: (what the last panel of its montage must show, predicate on that panel's state):
# the picture judged by its own blob descriptors, with the conditions of the metrics.
PICTURES = {
    "3a": ("recovered: circularity > 0.9, eccentricity below half the rise",
           lambda s: s["b"]["circularity"] > 0.9 and s["b"]["eccentricity"] < s["limit"]),
    "3b": ("the measured window's end: one blob holds >= 95 % of the particles (the spectrum "
           "is not a property of one frame; the series are this collective's)",
           lambda s: s["b"]["count"] >= 0.95 * s["n"]),
    "3c": ("moved: centroid > 10 cells from the first panel's, and further than pID 0.05's",
           lambda s: dist((s["b"]["cx"], s["b"]["cy"]), (s["b0"]["cx"], s["b0"]["cy"])) >
           max(10, s["p05"])),
    "4": ("reversed: the whole fragment (its id, > 80 % of its particles) > 45 cells from "
          "the walls after it was within 30",
          lambda s: s["b"]["id"] == s["id"] and s["b"]["count"] > 0.8 * 900 and s["gap"] > 45),
    "5": ("the source consumed (none left), circularity > 0.85, eccentricity within 0.1 of "
          "the twin's mean", lambda s: s["exhausted"] and s["b"]["circularity"] > 0.85 and
          s["b"]["eccentricity"] < s["ctrl"] + 0.1),
    "6": ("< 10 % of the particles in the lit region", lambda s: s["lit"] < 0.1),
    "7a": ("two blobs of > 20 % each; the smaller split off the original",
           lambda s: len(s["parts"]) >= 2 and s["parts"][1]["count"] > 0.2 * s["n"] and
           s["parts"][1]["parent"] == s["pid0"] and s["parts"][0]["id"] == s["pid0"]),
    "7b": ("one blob that kept the larger's id and absorbed the smaller",
           lambda s: bool(s["merged"]) and s["merged"][0]["id"] == s["big"] and
           s["small"] in s["merged"][0]["absorbed"]),
    "8a": ("beyond the exit by at least half a radius, circularity > 0.8",
           lambda s: beyond(s) >= 0.5 and s["b"]["circularity"] > 0.8),
    "8b": ("one blob beyond the exit (x > 190) with > 80 % of the particles, the other "
           "part absorbed", lambda s: s["b"]["cx"] > 190 and s["b"]["count"] > 0.8 * s["n"]
           and s["refused"] == 1),
    "8c": ("beyond the last posts by at least half a radius, circularity > 0.8, > 80 % of "
           "the particles", lambda s: beyond(s) >= 0.5 and s["b"]["circularity"] > 0.8 and
           s["b"]["count"] > 0.8 * 2000),
}


# ---- the suite and its report ----------------------------------------------------------

def write_configs(fig):
    """Writes the configs of a figure's seed-1 run under configs/paper/, with arena paths
    relative to the config file, so that they run on their own with physarumd --config."""
    out = os.path.join(A.source, "configs", "paper")
    for i, cfg in enumerate(CONFIGS.get(fig, [])):
        image = cfg.get("arena", {}).get("image")
        if image:
            cfg["arena"]["image"] = os.path.relpath(image, out)
        name = f"fig{fig}.json" if i == 0 else f"fig{fig}_{i + 1}.json"
        with open(os.path.join(out, name), "w") as f:
            json.dump(cfg, f, indent=2)
            f.write("\n")


def panels(fig):
    """The figure's montage moments, in step order, one per step."""
    out = {}
    for step, caption, state in MOMENTS.get(fig, []):
        out[step] = (step, caption, state)
    return [out[s] for s in sorted(out)]


def picture_ok(fig):
    """The figure's picture check: the last panel's state meets the metric's conditions."""
    moments = panels(fig)
    try:
        return bool(moments) and bool(PICTURES[fig][1](moments[-1][2]))
    except (KeyError, IndexError, TypeError, ZeroDivisionError):
        return False  # a broken model can leave a panel without what the check reads


def montage(fig, log, steps, out):
    """Draws the panels (physarum-snap, each labelled with its step) and returns the steps
    of the frames it drew, or None if it failed."""
    snap = os.path.join(A.build, "clients", "physarum-snap")
    image = (CONFIGS.get(fig) or [{}])[0].get("arena", {}).get("image")
    walls = ["--arena", image] if image and os.path.isabs(image) else []
    p = subprocess.run([snap, "montage", "--log", log, "--prefix", "P_", "--scale", "1",
                        "--label", "--steps", ",".join(str(s) for s in steps), "--out", out]
                       + walls, capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        print(f"fig {fig}: physarum-snap failed: {p.stderr.strip()}", flush=True)
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])["steps"]


def mean_spread(vals):
    """Mean and population standard deviation of a check's values; NaN for none (every
    seed's experiment failed) or a NaN among them, which statistics.pstdev does not take
    (Python 3.11 raises AttributeError: the suite crashed there instead of failing)."""
    if not vals or any(math.isnan(v) for v in vals):
        return math.nan, math.nan
    return statistics.mean(vals), statistics.pstdev(vals)


def main():
    global A
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("source")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=1,
                    help="run seeds S to S + N - 1 (the montages are of seed S): the checks' "
                         "thresholds were set on runs of seeds from 1, so later seeds test "
                         "them on runs they were not set on")
    ap.add_argument("--only", default="")
    ap.add_argument("--report", default="")
    ap.add_argument("--write-configs", action="store_true")
    ap.add_argument("--known-failures", default="",
                    help="FIG.METRIC,...: checks known not to reproduce yet (README); the run "
                         "then fails only on other failures")
    A = ap.parse_args()
    A.source, A.build = os.path.abspath(A.source), os.path.abspath(A.build)
    figs = [f for f in CHECKS if not A.only or f in A.only.split(",")]
    rows, passed, failed, unexpected = [], 0, 0, []
    known = set(x for x in A.known_failures.split(",") if x)
    for fig in figs:
        title, fn, checks = CHECKS[fig]
        results = []
        for seed in range(A.first_seed, A.first_seed + A.seeds):
            log = None
            if A.report and seed == A.first_seed:
                os.makedirs(A.report, exist_ok=True)
                log = os.path.join(A.report, f"fig{fig}.lcmlog")
            t = time.time()
            CURRENT[0] = fig if seed == A.first_seed else None
            try:
                m = fn(seed, log)
            except Exception as e:  # a broken model can leave nothing to measure
                m = None
                print(f"fig {fig} seed {seed}: the experiment failed: {e!r}", flush=True)
            CURRENT[0] = None
            results.append(m)
            if m is not None:
                print(f"fig {fig} seed {seed} ({time.time() - t:.1f} s): " +
                      ", ".join(f"{k} {v:.3g}" for k, v in m.items()), flush=True)
        for metric, expect, pred in checks:
            ok = all(m is not None and pred(m) for m in results)
            mean, sd = mean_spread([m[metric] for m in results if m is not None])
            rows.append((fig, title, metric, expect, mean, sd, ok))
            passed, failed = passed + ok, failed + (not ok)
            if not ok and f"{fig}.{metric}" not in known:
                unexpected.append(f"{fig}.{metric}")
            print(f"{'PASS' if ok else 'FAIL'} fig {fig} {metric}: {expect}: "
                  f"{mean:.3g} +- {sd:.2g}", flush=True)
        # The picture: the montage's panels are moments of the seed-1 run, chosen by its
        # state; its last panel must show what the metrics say.
        moments, drawn = panels(fig), None
        if A.report:
            log = os.path.join(A.report, f"fig{fig}.lcmlog")
            if moments:
                drawn = montage(fig, log, [m[0] for m in moments],
                                os.path.join(A.report, f"fig{fig}.png"))
            os.remove(log)
        ok = results[0] is not None and picture_ok(fig)
        if A.report:  # and the picture drawn is of that panel's very step
            ok = ok and drawn is not None and drawn[-1] == moments[-1][0]
        expect = f"the montage's last panel (seed {A.first_seed}) shows it: " + PICTURES[fig][0]
        rows.append((fig, title, "picture", expect, float(ok), 0.0, ok))
        passed, failed = passed + ok, failed + (not ok)
        if not ok and f"{fig}.picture" not in known:
            unexpected.append(f"{fig}.picture")
        print(f"{'PASS' if ok else 'FAIL'} fig {fig} picture: {expect}: {int(ok)}", flush=True)
        CAPTIONS[fig] = [(m[0], d, m[1]) for m, d in zip(moments, drawn or [None] * len(moments))]
        if A.write_configs:
            write_configs(fig)
    if A.report:
        with open(os.path.join(A.report, "REPORT.md"), "w") as f:
            f.write(f"# The paper's experiments, measured ({'full' if A.full else 'reduced'} scale, "
                    f"{A.seeds} seeds)\n\n| figure | metric | paper's expectation | measured "
                    f"(mean +- spread) | result |\n|---|---|---|---|---|\n")
            for fig, title, metric, expect, mean, sd, ok in rows:
                f.write(f"| {fig}: {title} | {metric} | {expect} | {mean:.3g} +- {sd:.2g} | "
                        f"{'pass' if ok else 'FAIL'} |\n")
            f.write("\nEach check runs every seed; a metric passes when every seed passes.\n\n")
            if known:
                f.write("Known not to reproduce at this scale (the README says why): " +
                        ", ".join(sorted(known)) + ".\n\n")
            f.write("Each montage shows moments of the seed-1 run that was measured, chosen by "
                    "its state (physarum-snap, each panel labelled with its step); the "
                    "`picture` check holds its last panel to the metrics' conditions.\n\n")
            for x in figs:
                f.write(f"**Fig {x}** ({CHECKS[x][0]}), seed {A.first_seed}:\n\n![fig {x}](fig{x}.png)\n\n")
                for i, (step, got, caption) in enumerate(CAPTIONS.get(x, []), 1):
                    at = f"step {step}" if got in (None, step) else f"step {got} (asked {step})"
                    f.write(f"{i}. {at}: {caption}\n")
                f.write("\n")
    print(f"forks: {FORKED['worlds']} runs started from another run's snapshot, "
          f"{FORKED['steps']} steps not run again ({FORKED['seconds']:.1f} s where they ran)")
    if known:
        print("known failures: " + ", ".join(sorted(known)))
        now_ok = sorted(k for k in known if k not in {f"{r[0]}.{r[2]}" for r in rows if not r[6]}
                        and any(f"{r[0]}.{r[2]}" == k for r in rows))
        if now_ok:
            print("known failures that now pass (remove them from the list): " + ", ".join(now_ok))
        print("unexpected failures: " + (", ".join(unexpected) or "none"))
        return 0 if not unexpected else 1
    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
