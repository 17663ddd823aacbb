#!/usr/bin/python3
"""persist_bench.py - the daemon's steps/s with persistence against without, printed as
JSON lines (not a test).

The world of daemon_bench.py (paper scale: 9,380 particles on 256x256, oscillatory, pID
0.05), 500 lockstep warm-up steps, then 15,000 steps flat out with default telemetry,
with no data directory, with the journal at fsync everysec, and at always; each with a
snapshot every 5,000 steps (three during the window, far more often than the default).
The three alternate three times, so that all see the same machine weather; a client
sends a command (move) ten times a second throughout, so that the journal has commands
to write besides markers and analyses.

    tests/integration/netns_run.sh /usr/bin/python3 tests/bench/persist_bench.py \\
        build/server/physarumd [DATA_PARENT]
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import msgpack
import zmq

PHYSARUMD = sys.argv[1]
PARENT = sys.argv[2] if len(sys.argv) > 2 else None
ENDPOINT = "tcp://127.0.0.1:7751"
PAPER = {
    "seed": 1,
    "params": {"oscillatory": True, "pID": 0.05},
    "arena": {"width": 256, "height": 256},
    "setup": [{"cmd": "place", "n": 9380, "where": "shape", "shape": "disc", "x": 128, "y": 128,
               "r": math.sqrt(2.0 * 9380 / math.pi) + 1}],
    "run": {"mode": "paused", "rate": 0},
}
WARM, STEPS = 500, 15000


def call(sock, **req):
    sock.send(msgpack.packb(req))
    if not sock.poll(20000):
        raise TimeoutError(req)
    return msgpack.unpackb(sock.recv())


def run(tmp, policy):
    cfg = json.loads(json.dumps(PAPER))
    data = None
    if policy:
        data = tempfile.mkdtemp(dir=PARENT or tmp)
        cfg["persistence"] = {"dir": data, "fsync": policy, "snapshot_every_steps": 5000}
    path = os.path.join(tmp, "paper-%s.json" % (policy or "none"))
    with open(path, "w") as f:
        json.dump(cfg, f)
    d = subprocess.Popen([PHYSARUMD, "--config", path, "--endpoint", ENDPOINT],
                         stderr=subprocess.DEVNULL)
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.connect(ENDPOINT)
    call(s, cmd="step", n=WARM)
    sid = call(s, cmd="attract", x=20, y=20)["stimulus"]
    t0 = time.time()
    call(s, cmd="resume")
    k = 0
    while True:
        st = call(s, cmd="status")
        if st["step"] >= WARM + STEPS:
            break
        k += 1
        call(s, cmd="move", stimulus=sid, x=20 + k % 50, y=20)
        time.sleep(0.1)
    rate = (st["step"] - WARM) / (time.time() - t0)
    gens = st.get("generation", 0)
    s.close(0)
    ctx.term()
    d.terminate()
    d.wait()
    if data:
        shutil.rmtree(data, ignore_errors=True)
    return rate, gens


def main():
    rates = {None: [], "everysec": [], "always": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(3):
            for policy in rates:
                rates[policy].append(run(tmp, policy)[0])
    none, every, always = (sorted(rates[p]) for p in (None, "everysec", "always"))
    print(json.dumps({"bench": "daemon_persistence_paper_scale", "steps": STEPS,
                      "none_steps_per_s": [round(r) for r in rates[None]],
                      "everysec_steps_per_s": [round(r) for r in rates["everysec"]],
                      "always_steps_per_s": [round(r) for r in rates["always"]],
                      "everysec_ratio_best": round(every[-1] / none[-1], 3),
                      "everysec_ratio_median": round(every[1] / none[1], 3),
                      "always_ratio_best": round(always[-1] / none[-1], 3),
                      "always_ratio_median": round(always[1] / none[1], 3)}), flush=True)


if __name__ == "__main__":
    main()
