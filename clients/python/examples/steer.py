#!/usr/bin/python3
"""steer.py - drive the blob to a goal from live telemetry, free-running (the physarum
package: Telemetry for BLOBS, Client for the light or attractant). Push: a light square
behind the blob, away from the goal; pull: an attractant ahead of it. Arrival seen on
BLOBS is confirmed with blobs() over the command channel (telemetry can be forged).

usage: steer.py [--endpoint E] [--prefix P] [--goal X,Y] [--strategy push|pull]
                [--tolerance T] [--budget STEPS] [--wait SECONDS]
Prints one JSON line; exit 0 on arrival, 1 when the budget of steps is spent.
"""
import argparse, json, math, sys  # noqa: E401

import physarum


def largest(blobs):
    return max(blobs, key=lambda b: b["count"] if isinstance(b, dict) else b.count)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", default=physarum.DEFAULT_ENDPOINT)
    ap.add_argument("--lcm-url", default=physarum.DEFAULT_URL)
    ap.add_argument("--prefix", default="PHYSARUM_")
    ap.add_argument("--goal", default="180,120")
    ap.add_argument("--strategy", choices=("push", "pull"), default="push")
    ap.add_argument("--tolerance", type=float, default=8)
    ap.add_argument("--budget", type=int, default=1500)
    ap.add_argument("--wait", type=float, default=5, help="seconds without BLOBS to give up")
    a = ap.parse_args()
    gx, gy = map(float, a.goal.split(","))
    c = physarum.Client(a.endpoint, name="steer.py")
    tele = physarum.Telemetry(a.lcm_url, prefix=a.prefix, channels=("BLOBS",))
    start, sid, placed = c.status()["step"], None, None
    result = {"result": f"no {a.prefix}BLOBS for {a.wait:g} s (is the daemon running free?)"}
    for m in tele.messages(timeout=a.wait):
        if m.step - start > a.budget and c.status()["step"] - start > a.budget:
            result = {"result": "budget spent", "steps": m.step - start}
            break
        b = largest(m.msg.blobs)
        dx, dy = gx - b.cx, gy - b.cy
        d, r = math.hypot(dx, dy) or 1.0, math.sqrt(b.area / math.pi)
        if d <= a.tolerance:
            now = largest(c.blobs()["blobs"])  # believe it only from the daemon
            if math.hypot(gx - now["cx"], gy - now["cy"]) <= a.tolerance:
                result = {"result": "arrived", "steps": c.status()["step"] - start,
                          "at": [round(now["cx"], 1), round(now["cy"], 1)]}
                break
        if a.strategy == "push":  # a 2-radius square 1.5 radii behind the blob
            x, y = b.cx - dx / d * 1.5 * r - r, b.cy - dy / d * 1.5 * r - r
        else:                     # an attractant 6 cells beyond its leading edge
            x, y = b.cx + dx / d * (r + 6), b.cy + dy / d * (r + 6)
        if sid is None:
            sid = (c.irradiate_rect(x, y, 2 * r, 2 * r, weight=0.3) if a.strategy == "push"
                   else c.attract(x, y, value=10))["stimulus"]
            placed = (x, y)
        elif math.hypot(x - placed[0], y - placed[1]) >= 1:  # move it by whole cells
            placed = c.move(sid, x, y) and (x, y)
    if sid is not None:
        c.remove(sid)  # or the free-running blob is pushed on past the goal
    print(json.dumps(dict(result, goal=[gx, gy], strategy=a.strategy)))
    return 0 if result["result"] == "arrived" else 1


if __name__ == "__main__":
    sys.exit(main())
