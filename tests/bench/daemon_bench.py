#!/usr/bin/python3
"""daemon_bench.py - physarumd's own figures, printed as JSON lines (not a test).

1. Steps/s of the daemon at paper scale (9,380 particles on 256x256, SA90 RA45 SO15,
   oscillatory, pID 0.05) running flat out with default telemetry, against the bare
   core (core_bench a) on the same machine.
2. Command round trips while it runs flat out, with 16 clients sending at once:
   p50, p99 and max.
3. The round trips of a lone client while it runs flat out: one status request every
   20 ms, then every 12 ms (between two, the loop steps without polling its sockets:
   server/daemon/wake.h), 500 of each: p50, p90, p99 and max.

4. With --million: the daemon at 10^6 particles on 2048x2048 (core_bench c's world),
   flat out with default telemetry (a blob analysis every 10 steps, at most 30 a
   second), with run.analysis_thread "never" (each analysis, about 50 ms, on the
   stepping thread) and "auto" (on a thread of its own, on a copy): steps/s and BLOBS
   messages/s received over LCM, each for 20 s, the two alternated twice. Needs lcm_tap
   (tests/integration/lcm_tap.c), found beside the other programs or given by
   --lcm-tap.

With --threads N and --scheduler S (default 1 and serial) the daemon runs with
run.threads N and run.scheduler S, and the bare core with the same (core_bench --threads
N --scheduler S): the ratio is the daemon's cost on that configuration. Both choose by
their own timings whether a step uses the threads (run.split_cells "auto"); --split puts
the threads to work on every step in both (run.split_cells 0, core_bench --split).

Run inside a private network namespace, as ctest does for the tests:
    tests/integration/netns_run.sh /usr/bin/python3 tests/bench/daemon_bench.py \\
        build/server/physarumd build/tests/bench/core_bench build/tests/bench/rtt_bench \\
        [--threads N] [--scheduler serial|strips] [--split]
"""
import argparse
import json
import math
import os
import subprocess
import tempfile
import threading
import time

import msgpack
import zmq

ap = argparse.ArgumentParser()
ap.add_argument("physarumd")
ap.add_argument("core_bench")
ap.add_argument("rtt_bench")
ap.add_argument("--threads", type=int, default=1)
ap.add_argument("--scheduler", default="serial")
ap.add_argument("--split", action="store_true")
ap.add_argument("--million", action="store_true")
ap.add_argument("--lcm-tap")
A = ap.parse_args()
PHYSARUMD, CORE_BENCH, RTT_BENCH = A.physarumd, A.core_bench, A.rtt_bench
ENDPOINT = "tcp://127.0.0.1:7750"
# The same world as core_bench's scenario (a): same seed, same disc, same placement, so
# the daemon steps through exactly the states the bare core does (the hashes agree).
PAPER = {
    "seed": 1,
    "params": {"oscillatory": True, "pID": 0.05},
    "arena": {"width": 256, "height": 256},
    "setup": [{"cmd": "place", "n": 9380, "where": "shape", "shape": "disc", "x": 128, "y": 128,
               "r": math.sqrt(2.0 * 9380 / math.pi) + 1}],
    "run": {"mode": "paused", "rate": 0, "threads": A.threads, "scheduler": A.scheduler,
            "split_cells": 0 if A.split else "auto"},
}
# core_bench c's world, for --million.
MILLION = {
    "seed": 1,
    "params": {"oscillatory": True, "pID": 0.05},
    "arena": {"width": 2048, "height": 2048},
    "setup": [{"cmd": "place", "n": 1000000, "where": "shape", "shape": "disc", "x": 1024,
               "y": 1024, "r": math.sqrt(2.0 * 1000000 / math.pi) + 1}],
    "run": {"mode": "running", "rate": 0, "threads": A.threads, "scheduler": A.scheduler},
}
WARM, STEPS = 500, 15000  # core_bench a: 500 warm-up steps, then 15 windows of 1,000


def call(sock, timeout=10, **req):
    sock.send(msgpack.packb(req))
    if not sock.poll(timeout * 1000):
        raise TimeoutError(req)
    return msgpack.unpackb(sock.recv())


def daemon_run(path):
    """Steps WARM in lockstep, then free-runs STEPS steps flat out with default
    telemetry; returns (steps/s over those steps, the daemon, its socket)."""
    d = subprocess.Popen([PHYSARUMD, "--config", path, "--endpoint", ENDPOINT],
                         stderr=subprocess.DEVNULL)
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.connect(ENDPOINT)
    call(s, cmd="step", n=WARM)
    t0 = time.time()
    call(s, cmd="resume")
    while True:
        st = call(s, cmd="status")
        if st["step"] >= WARM + STEPS:
            break
        time.sleep(0.02)
    rate = (st["step"] - WARM) / (time.time() - t0)
    return rate, d, s, ctx


def round_trips(clients, per_client):
    p = subprocess.run([RTT_BENCH, ENDPOINT, str(clients), str(per_client)], capture_output=True,
                       text=True, check=True)
    return json.loads(p.stdout)


def core_run():
    p = subprocess.run([CORE_BENCH, "--only", "a", "--threads", str(A.threads), "--scheduler",
                        A.scheduler] + (["--split"] if A.split else []),
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])["steps_per_s_overall"]


def lone_client(sock, period, n=500):
    """Round trips (ms) of one status request every period seconds."""
    rtt = []
    for _ in range(n):
        time.sleep(period)
        t = time.perf_counter()
        call(sock, cmd="status")
        rtt.append((time.perf_counter() - t) * 1000)
    rtt.sort()
    return {"bench": "daemon_lone_client", "period_ms": period * 1000, "requests": n,
            "p50_ms": round(rtt[n // 2], 3), "p90_ms": round(rtt[n * 9 // 10], 3),
            "p99_ms": round(rtt[n * 99 // 100], 3), "max_ms": round(rtt[-1], 3)}


def million_run(path, analysis, seconds=20, warm=3):
    """(steps/s, BLOBS/s) of the 10^6 world free-running with run.analysis_thread set."""
    with open(path, "w") as f:
        json.dump(dict(MILLION, run=dict(MILLION["run"], analysis_thread=analysis)), f)
    tap_path = A.lcm_tap or os.path.join(os.path.dirname(os.path.dirname(RTT_BENCH)),
                                         "lcm_tap")
    tap = subprocess.Popen([tap_path, "udpm://239.255.76.67:7667?ttl=0", "PHYSARUM_",
                            str(seconds + warm + 60)], stdout=subprocess.PIPE, text=True)
    assert "(ready)" in tap.stdout.readline()
    got = []

    def read():
        for line in tap.stdout:
            if '"PHYSARUM_BLOBS"' in line:
                got.append(time.time())

    threading.Thread(target=read, daemon=True).start()
    d = subprocess.Popen([PHYSARUMD, "--config", path, "--endpoint", ENDPOINT],
                         stderr=subprocess.DEVNULL)
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.connect(ENDPOINT)
    call(s, cmd="status", timeout=60)
    time.sleep(warm)
    s0, t0 = call(s, cmd="status")["step"], time.time()
    time.sleep(seconds)
    s1, t1 = call(s, cmd="status")["step"], time.time()
    s.close(0), ctx.term(), d.terminate(), d.wait(), tap.terminate(), tap.wait()
    blobs = sum(1 for t in got if t0 <= t <= t1)
    return (s1 - s0) / (t1 - t0), blobs / (t1 - t0)


def million():
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "million.json")
        out = {"never": [], "auto": []}
        for _ in range(2):
            for analysis in ("never", "auto"):
                out[analysis].append(million_run(path, analysis))
        for analysis, runs in out.items():
            print(json.dumps({"bench": "daemon_million", "threads": A.threads,
                              "scheduler": A.scheduler, "analysis_thread": analysis,
                              "steps_per_s": [round(r[0], 2) for r in runs],
                              "blobs_per_s": [round(r[1], 2) for r in runs]}), flush=True)


def main():
    if A.million:
        return million()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "paper.json")
        with open(path, "w") as f:
            json.dump(PAPER, f)
        core, daemon = [], []
        for _ in range(3):  # alternate, so both see the same machine weather
            core.append(core_run())
            rate, d, s, ctx = daemon_run(path)
            daemon.append(rate)
            if len(daemon) < 3:
                s.close(0), ctx.term(), d.terminate(), d.wait()
        print(json.dumps({"bench": "daemon_paper_scale", "steps": STEPS, "threads": A.threads,
                          "scheduler": A.scheduler, "split": A.split,
                          "core_steps_per_s": [round(c, 1) for c in core],
                          "daemon_steps_per_s": [round(r, 1) for r in daemon],
                          "ratio_best": round(max(daemon) / max(core), 3),
                          "ratio_median": round(sorted(daemon)[1] / sorted(core)[1], 3)}),
              flush=True)
        rt = round_trips(16, 2000)
        rt["bench"] = "daemon_round_trip_flat_out"
        rt["threads"], rt["scheduler"], rt["split"] = A.threads, A.scheduler, A.split
        st = call(s, cmd="status")
        rt["step_threads"] = st["step_threads"]
        rt["step_ns"] = [st["step_ns_1_thread"], st["step_ns_threads"]]
        print(json.dumps(rt), flush=True)
        for period in (0.020, 0.012):
            print(json.dumps(lone_client(s, period)), flush=True)
        s.close(0)
        ctx.term()
        d.terminate()
        d.wait()


if __name__ == "__main__":
    main()
