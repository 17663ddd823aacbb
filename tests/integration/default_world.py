"""default_world.py - does the embedded default world stay a blob?

Runs physarumd on its embedded default (no --config) in lockstep at unlimited rate, steps
it STEPS steps per seed and samples the largest blob every SAMPLE steps: circularity,
bounding box, centroid. It fails if the blob smears: a sample whose circularity is under
MIN_CIRC, or whose bounding box is wider or taller than MAX_EXTENT, or whose largest blob
holds less than MIN_SHARE of the particles. It also requires that the blob still moves
(its centroid's path over the run) and that the model oscillates (the default's
`oscillatory` parameter).

usage: default_world.py PHYSARUMD [--steps N] [--seeds 1,2,3] [--sample K] [--config F]
    [--port P]
(needs no telemetry and no multicast route: the daemon runs with --no-telemetry).
"""
import argparse
import math
import sys
import time

import harness

MIN_CIRC = 0.35     # a smeared blob (a ring along the edges) measures 0.07
MAX_EXTENT = 120    # cells; the blob itself is about 60 across, a smear 200
MIN_SHARE = 0.8     # of the particles in the largest blob
MIN_PATH = 20.0     # cells the centroid travels over the run: it still moves


def largest(blobs):
    return max(blobs, key=lambda b: b["count"]) if blobs else None


def run_seed(seed, steps, sample, config=None):
    d = harness.Daemon(config=config, args=["--mode", "lockstep", "--rate", "0", "--no-telemetry",
                             "--seed", str(seed)])
    try:
        st = d.call(cmd="status")
        total = st["particles"]
        worst = {"circ": 1.0, "extent": 0, "share": 1.0}
        path, last, samples = 0.0, None, 0
        x0 = y0 = 1 << 30
        x1 = y1 = -1
        start = time.time()
        for done in range(sample, steps + 1, sample):
            r = d.call(timeout=600, cmd="step", n=sample)
            assert r["ok"], r
            b = largest(r["blobs"])
            samples += 1
            if b is None:
                worst["share"] = 0.0
                continue
            worst["circ"] = min(worst["circ"], b["circularity"])
            worst["extent"] = max(worst["extent"], b["x1"] - b["x0"] + 1, b["y1"] - b["y0"] + 1)
            worst["share"] = min(worst["share"], b["count"] / total)
            x0, y0 = min(x0, b["x0"]), min(y0, b["y0"])
            x1, y1 = max(x1, b["x1"]), max(y1, b["y1"])
            if last is not None:
                path += math.hypot(b["cx"] - last[0], b["cy"] - last[1])
            last = (b["cx"], b["cy"])
        osc = d.call(cmd="get", name="oscillatory")["value"]
        return {"seed": seed, "steps": steps, "samples": samples,
                "min_circularity": round(worst["circ"], 3), "max_extent": worst["extent"],
                "min_share": round(worst["share"], 3), "reach": [x0, y0, x1, y1],
                "path": round(path, 1), "oscillatory": osc,
                "width": st["width"], "height": st["height"],
                "seconds": round(time.time() - start, 1)}
    finally:
        d.stop()


def judge(m):
    bad = []
    if m["min_circularity"] < MIN_CIRC:
        bad.append(f"circularity fell to {m['min_circularity']} (< {MIN_CIRC})")
    if m["max_extent"] > MAX_EXTENT:
        bad.append(f"bounding box reached {m['max_extent']} cells (> {MAX_EXTENT})")
    if m["min_share"] < MIN_SHARE:
        bad.append(f"largest blob held only {m['min_share']} of the particles")
    if m["path"] < MIN_PATH:
        bad.append(f"centroid moved only {m['path']} cells: the blob does not move")
    if not m["oscillatory"]:
        bad.append("the default world is not oscillatory")
    return bad


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("physarumd")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--sample", type=int, default=500)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--config", help="judge this config instead of the embedded default")
    ap.add_argument("--port", type=int, default=7710, help="daemons listen from PORT+1 on")
    a = ap.parse_args()
    harness._port[0] = a.port
    config = open(a.config).read() if a.config else None
    harness.setup(a.physarumd)
    failed = False
    for seed in (int(s) for s in a.seeds.split(",")):
        m = run_seed(seed, a.steps, a.sample, config)
        bad = judge(m)
        print(("FAIL " if bad else "ok   ") + str(m), flush=True)
        for b in bad:
            print("     " + b)
        failed |= bool(bad)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
