#!/usr/bin/python3
"""controller.py - a complete minimal physarumd controller (msgs/PROTOCOL.md "Writing a
controller"): pyzmq + msgpack only. It puts the daemon in lockstep, shines a light
behind the largest blob (on the side away from the goal) and moves it as the blob moves,
until the blob is within --tolerance of the goal or --steps run out.

usage: controller.py [--endpoint tcp://127.0.0.1:7700] [--goal X,Y] [--steps N]
                     [--every K] [--weight W] [--tolerance T] [--drift]
--drift places nothing and prints how far the blob moves on its own.
Exit 0 on arrival (with --drift: always), 1 when the steps run out, 3 without a daemon.
"""
import argparse
import json
import math
import sys

import msgpack
import zmq


class Daemon:
    def __init__(self, endpoint, name=b"example-controller", timeout_s=10):
        self.sock = zmq.Context.instance().socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.ROUTING_ID, name)  # a fixed name: reproducible owners
        self.sock.connect(endpoint)
        self.timeout_ms, self.instance = int(timeout_s * 1000), None

    def call(self, **req):
        self.sock.send(msgpack.packb(req))
        if not self.sock.poll(self.timeout_ms):
            raise TimeoutError("no reply from the daemon")
        r = msgpack.unpackb(self.sock.recv())
        if self.instance and r["instance"] != self.instance:
            raise RuntimeError("the daemon restarted: our stimulus ids name nothing now")
        self.instance = r["instance"]
        if not r["ok"]:
            raise RuntimeError(f"{req['cmd']}: {r['error']} ({r['field']}): {r['message']}")
        return r


def largest(blobs):
    return max(blobs, key=lambda b: b["count"]) if blobs else None


def light_behind(blob, goal, offset, size):
    """The corner of a size x size light `offset` radii behind the blob, away from goal."""
    dx, dy = goal[0] - blob["cx"], goal[1] - blob["cy"]
    n = math.hypot(dx, dy) or 1.0
    radius = math.sqrt(blob["area"] / math.pi)
    cx, cy = blob["cx"] - dx / n * offset * radius, blob["cy"] - dy / n * offset * radius
    return cx - size * radius / 2, cy - size * radius / 2, size * radius


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", default="tcp://127.0.0.1:7700")
    ap.add_argument("--goal", default="150,100")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--every", type=int, default=20)
    ap.add_argument("--weight", type=float, default=0.3)
    ap.add_argument("--offset", type=float, default=1.5)
    ap.add_argument("--size", type=float, default=2.0)
    ap.add_argument("--tolerance", type=float, default=8.0)
    ap.add_argument("--drift", action="store_true")
    a = ap.parse_args()
    goal = tuple(float(v) for v in a.goal.split(","))
    d = Daemon(a.endpoint)
    try:
        d.call(cmd="lockstep")
        blob = largest(d.call(cmd="blobs")["blobs"])
    except (TimeoutError, RuntimeError) as e:
        print(e, file=sys.stderr)
        return 3
    start, light, steps = (blob["cx"], blob["cy"]), None, 0
    while steps < a.steps:
        if not a.drift:
            x, y, w = light_behind(blob, goal, a.offset, a.size)
            if light is None:
                light = d.call(cmd="irradiate", shape="rect", x=x, y=y, w=w, h=w,
                               weight=a.weight)["stimulus"]
            else:
                d.call(cmd="move", stimulus=light, x=x, y=y)
        r = d.call(cmd="step", n=a.every)
        steps += a.every
        blob = largest(r["blobs"]) or blob
        if not a.drift and math.hypot(goal[0] - blob["cx"], goal[1] - blob["cy"]) <= a.tolerance:
            break
    moved = math.hypot(blob["cx"] - start[0], blob["cy"] - start[1])
    left = math.hypot(goal[0] - blob["cx"], goal[1] - blob["cy"])
    print(json.dumps({"steps": steps, "start": start, "end": (blob["cx"], blob["cy"]),
                      "moved": round(moved, 2), "speed": round(moved / max(steps, 1), 5),
                      "to_goal": round(left, 2), "instance": d.instance}))
    if light is not None:
        d.call(cmd="remove", stimulus=light)
    return 0 if a.drift or left <= a.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
