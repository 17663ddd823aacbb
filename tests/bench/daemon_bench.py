#!/usr/bin/python3
"""daemon_bench.py - physarumd's own figures, printed as JSON lines (not a test).

1. Steps/s of the daemon at paper scale (9,380 particles on 256x256, SA90 RA45 SO15,
   oscillatory, pID 0.05) running flat out with default telemetry, against the bare
   core (core_bench a) on the same machine.
2. Command round trips while it runs flat out, with 16 clients sending at once:
   p50, p99 and max.

Run inside a private network namespace, as ctest does for the tests:
    tests/integration/netns_run.sh /usr/bin/python3 tests/bench/daemon_bench.py \\
        build/server/physarumd build/tests/bench/core_bench build/tests/bench/rtt_bench
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import msgpack
import zmq

PHYSARUMD, CORE_BENCH, RTT_BENCH = sys.argv[1:4]
ENDPOINT = "tcp://127.0.0.1:7750"
PAPER = {
    "seed": 1,
    "params": {"oscillatory": True, "pID": 0.05},
    "arena": {"width": 256, "height": 256},
    "setup": [{"cmd": "place", "n": 9380, "where": "shape", "shape": "disc", "x": 128, "y": 128,
               "r": 78}],
    "run": {"mode": "running", "rate": 0},
}


def call(sock, **req):
    sock.send(msgpack.packb(req))
    if not sock.poll(10000):
        raise TimeoutError(req)
    return msgpack.unpackb(sock.recv())


def measure_rate(sock, seconds):
    a = call(sock, cmd="status")
    t0 = time.time()
    time.sleep(seconds)
    b = call(sock, cmd="status")
    return (b["step"] - a["step"]) / (time.time() - t0)


def round_trips(clients, per_client):
    p = subprocess.run([RTT_BENCH, ENDPOINT, str(clients), str(per_client)], capture_output=True,
                       text=True, check=True)
    return json.loads(p.stdout)


def main():
    core = subprocess.run([CORE_BENCH, "--only", "a"], capture_output=True, text=True, check=True)
    core = json.loads(core.stdout.strip().splitlines()[-1])
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "paper.json")
        with open(path, "w") as f:
            json.dump(PAPER, f)
        d = subprocess.Popen([PHYSARUMD, "--config", path, "--endpoint", ENDPOINT],
                             stderr=subprocess.DEVNULL)
        ctx = zmq.Context()
        s = ctx.socket(zmq.DEALER)
        s.connect(ENDPOINT)
        time.sleep(1.0)
        call(s, cmd="status")
        time.sleep(2.0)  # past the initial condensation, as core_bench warms up
        rates = [measure_rate(s, 2.0) for _ in range(4)]
        print(json.dumps({"bench": "daemon_paper_scale", "daemon_steps_per_s_best": round(max(rates), 1),
                          "daemon_steps_per_s_median": round(sorted(rates)[len(rates) // 2], 1),
                          "core_steps_per_s_best": core["steps_per_s"],
                          "core_steps_per_s_median": core["steps_per_s_median"],
                          "ratio_best": round(max(rates) / core["steps_per_s"], 3),
                          "ratio_median": round(sorted(rates)[len(rates) // 2] /
                                                core["steps_per_s_median"], 3)}), flush=True)
        rt = round_trips(16, 2000)
        rt["bench"] = "daemon_round_trip_flat_out"
        print(json.dumps(rt), flush=True)
        s.close(0)
        ctx.term()
        d.terminate()
        d.wait()


if __name__ == "__main__":
    main()
