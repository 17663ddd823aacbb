#!/usr/bin/python3
"""sweep.py - one experiment over many seeds, in lockstep: how many steps a blob takes to
leave a light against the light's weight. For each seed and weight the world is reset,
run 50 steps, and lit from the blob's centroid leftwards (a light over its left half and
everything beyond); the blob flees right, and the count stops when its bounding box lies
wholly outside the light. Deterministic: the same arguments print the same table.

usage: sweep.py [--endpoint E] [--seeds N] [--weights 0.2,0.5,0.8] [--max-steps S] [--json]
Run it against a daemon of the embedded default world (physarumd --mode lockstep).
"""
import argparse
import json
import statistics
import sys

import physarum


def largest(reply):
    return max(reply["blobs"], key=lambda b: b["count"])


def steps_to_leave(c, seed, weight, max_steps):
    c.reset(seed=seed)
    edge = largest(c.step(50))["cx"]
    height = c.status()["height"]
    c.irradiate_rect(-1, -1, edge + 1, height + 2, weight=weight)  # every cell left of it
    r = c.run(max_steps, every=10, callback=lambda rep: largest(rep)["x0"] >= edge)
    return r["steps"] if r["stopped"] else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", default=physarum.DEFAULT_ENDPOINT)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--weights", default="0.2,0.5,0.8")
    ap.add_argument("--max-steps", type=int, default=2000)
    ap.add_argument("--json", action="store_true", help="print the results as JSON too")
    a = ap.parse_args()
    weights = [float(w) for w in a.weights.split(",")]
    with physarum.Client(a.endpoint, name="sweep.py", timeout=60) as c:
        table = {w: [steps_to_leave(c, s, w, a.max_steps) for s in range(1, a.seeds + 1)]
                 for w in weights}
    print("steps to leave a light (light from the centroid leftwards; - : not within "
          f"{a.max_steps})")
    print("seed  " + "".join(f"w={w:<8g}" for w in weights))
    for i in range(a.seeds):
        print(f"{i + 1:<6}" + "".join(f"{table[w][i] or '-':<10}" for w in weights))
    print("mean  " + "".join(f"{_mean(table[w]):<10}" for w in weights))
    if a.json:
        print(json.dumps({str(w): v for w, v in table.items()}))
    return 0


def _mean(values):
    done = [v for v in values if v is not None]
    if not done:
        return "-"
    sd = statistics.stdev(done) if len(done) > 1 else 0.0
    return f"{statistics.mean(done):.0f}±{sd:.0f}"


if __name__ == "__main__":
    sys.exit(main())
