#!/usr/bin/python3
"""python_bench.py - the Python package's figures (clients/python), printed as JSON lines
(not a test; README "The Python package" quotes them).

1. Command round trip of physarum.Client: p50, p99 and max over 2,000 `status` requests,
   one at a time, with the daemon (the embedded default world) idle in lockstep and
   free-running at its default 200 steps/s.
2. BLOBS decoding: how many messages a second physarum.decode checks and decodes, for
   real datagrams of the daemon (captured with liblcm: the default world's one blob) and
   for one of 20 blobs; and end to end, physarum.Telemetry receiving over udpm what
   lcm_spoof publishes (valid BLOBS of one blob), as fast as it can and paced at 5,000 a
   second: how many arrive decoded, and at what rate.

Run inside a private network namespace, from the top of the tree:
    tests/integration/netns_run.sh /usr/bin/python3 tests/bench/python_bench.py build
"""
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
BUILD = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else "build")
sys.path[:0] = [os.path.join(HERE, "..", "..", "clients", "python"),
                os.path.join(BUILD, "msgs", "python"), os.path.join(HERE, "..", "integration")]
import harness  # noqa: E402
import physarum  # noqa: E402
from physarum.lcm import Lcm  # noqa: E402

harness.setup(os.path.join(BUILD, "server", "physarumd"))


def pct(sorted_values, p):
    return sorted_values[min(len(sorted_values) - 1, int(p * len(sorted_values)))]


def rtt(mode_args, label, n=2000):
    d = harness.Daemon(None, args=mode_args, prefix="B_")
    try:
        with physarum.Client(d.endpoint, name="bench") as c:
            for _ in range(100):  # warm
                c.status()
            t = []
            for _ in range(n):
                t0 = time.perf_counter()
                c.status()
                t.append(time.perf_counter() - t0)
        t.sort()
        print(json.dumps({"bench": "rtt", "daemon": label, "requests": n,
                          "p50_ms": round(pct(t, 0.50) * 1e3, 3),
                          "p99_ms": round(pct(t, 0.99) * 1e3, 3),
                          "max_ms": round(t[-1] * 1e3, 3)}))
    finally:
        d.stop()


def capture_blobs():
    """A real BLOBS datagram of the running default world, taken with liblcm alone."""
    d = harness.Daemon(None, args=("--rate", "500"), prefix="B_")
    got = []
    lcm = Lcm(harness.LCM_URL)
    lcm.subscribe("B_BLOBS", lambda ch, data, t: got.append(data))
    deadline = time.monotonic() + 5
    while not got and time.monotonic() < deadline:
        lcm.handle(0.1)
    lcm.close()
    d.stop()
    return got[0]


def decode_rate(data, label, seconds=2.0):
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(200):
            physarum.decode("blobs_t", data)
        n += 200
    dt = time.perf_counter() - t0
    print(json.dumps({"bench": "decode", "message": label, "bytes": len(data),
                      "per_s": round(n / dt), "us_each": round(dt / n * 1e6, 2)}))


def many_blobs(k):
    bs = physarum.blobs_t()
    for i in range(k):
        b = physarum.blob_t()
        b.id, b.count, b.area, b.cx, b.cy = i + 1, 100, 80, 10.0 + i, 20.0
        b.absorbed, b.nabsorbed = [], 0
        bs.blobs.append(b)
    bs.nblobs, bs.particles, bs.strays = k, 100 * k, 0
    return bs.encode()


def end_to_end(count, rate):
    """count BLOBS at rate a second (0: as fast as lcm_spoof can) into a Telemetry."""
    tele = physarum.Telemetry(harness.LCM_URL, prefix="E2E_", channels=("BLOBS",),
                              queue=16, lcm_queue=100000)
    tele.start()
    spoof = os.path.join(BUILD, "tests", "adversary", "lcm_spoof")
    t0 = time.perf_counter()
    p = subprocess.run([spoof, harness.LCM_URL, "E2E_BLOBS", "goal", str(count), str(rate),
                        "100", "100"], capture_output=True, text=True, check=True)
    sent_s = time.perf_counter() - t0
    last, still = -1, time.perf_counter()
    while time.perf_counter() - still < 0.5:  # until nothing more arrives
        if tele.stats["decoded"] != last:
            last, still = tele.stats["decoded"], time.perf_counter()
        time.sleep(0.01)
    dt = still - t0
    tele.close()
    print(json.dumps({"bench": "telemetry", "rate_asked": rate,
                      "sent": json.loads(p.stdout)["sent"],
                      "send_s": round(sent_s, 3), "decoded": tele.stats["decoded"],
                      "skipped": tele.stats["skipped"], "seconds": round(dt, 3),
                      "decoded_per_s": round(tele.stats["decoded"] / dt)}))


def main():
    print(json.dumps({"bench": "machine", "load_average": os.getloadavg(),
                      "cpus": os.cpu_count()}))
    rtt(("--mode", "lockstep"), "idle, lockstep")
    rtt(("--mode", "running"), "free-running at 200 steps/s")
    decode_rate(capture_blobs(), "the daemon's BLOBS (default world, 1 blob)")
    decode_rate(many_blobs(20), "20 blobs")
    end_to_end(20000, 0)
    end_to_end(10000, 5000)


if __name__ == "__main__":
    main()
