#!/usr/bin/python3
"""churn_test.py - peers that come and go: what the daemon keeps of each must not grow
with the number of peers ever seen, in memory or in its log.

The real physarumd over real TCP, inside a private network namespace (netns_run.sh).
Each peer is a raw ZMTP DEALER under a name of its own that makes one request, reads
its reply and leaves. Judged:
  - the log: a line each departing peer causes (its stimuli released, its barrier
    membership dropped) is paced (server/daemon/log.h: 20 at once, then one a second),
    and the lines written and the counts of those left out add up to every peer;
  - the client table: past its 4,096 records, more names do not grow the daemon.
Usage: churn_test.py BUILD_DIR [TestName ...]
"""
import os
import re
import sys
import threading
import time
import unittest
import warnings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
import msgpack  # noqa: E402

import harness  # noqa: E402
from harness import Daemon  # noqa: E402
import adv  # noqa: E402
from adv import RawPeer, rss_kib  # noqa: E402

warnings.simplefilter("ignore", ResourceWarning)

BUILD = sys.argv[1]
harness.setup(os.path.join(BUILD, "server", "physarumd"), os.path.join(BUILD, "tests", "lcm_tap"))
BURST = 20  # LOG_PACE_BURST

WORLD = {
    "seed": 3,
    "arena": {"width": 100, "height": 100},
    "setup": [{"cmd": "add_blob", "x": 50, "y": 50, "n": 500}],
    "run": {"mode": "running", "rate": 50},
    "telemetry": {"frame_hz": 1},
}


def churn(endpoint, n, body_of, threads=3, first=0):
    """n peers, churn-FIRST ... churn-(FIRST+n-1), each one request; returns the replies'
    ok flags."""
    oks = [None] * n

    def run(k):
        for i in range(k, n, threads):
            p = RawPeer(endpoint, name=b"churn-%d" % (first + i))
            try:
                oks[i] = msgpack.unpackb(p.ask(msgpack.packb(body_of(i))), raw=False)["ok"]
            finally:
                p.close()

    ths = [threading.Thread(target=run, args=(k,)) for k in range(threads)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    return oks


def accounted(log, pattern, what):
    """(lines written, lines accounted for): each written line of pattern, plus the counts
    of those left out, said with a later line or by a flush."""
    written = said = 0
    for line in log.splitlines():
        if re.search(pattern, line):
            written += 1
            m = re.search(r"and (\d+) such lines not logged", line)
            said += int(m.group(1)) if m else 0
        m = re.search(r"(\d+) lines of " + re.escape(what) + " not logged", line)
        if m:
            said += int(m.group(1))
    return written, written + said


class Departures(unittest.TestCase):
    """Lines each departing peer causes come paced, and every departure is accounted."""

    def check_paced(self, d, n, pattern, what, seconds):
        time.sleep(2.5)  # the releases are read with the disconnects; the flush comes each second
        written, total = accounted(d.log_text(), pattern, what)
        print(f"{n} peers left in {seconds:.1f} s: {written} lines of {what} written, "
              f"{total} accounted for", flush=True)
        self.assertLessEqual(written, BURST + seconds + 4, d.log_text()[-1500:])
        self.assertEqual(total, n, d.log_text()[-1500:])

    def test_released_stimuli(self):
        cfg = dict(WORLD, commands={"release_on_disconnect": True})
        d = Daemon(cfg)
        try:
            n, t0 = 2000, time.time()
            oks = churn(d.endpoint, n, lambda i: {"cmd": "attract", "x": 10 + i % 80,
                                                  "y": 10 + i % 80, "radius": 2, "id": i})
            seconds = time.time() - t0
            self.assertTrue(all(oks))
            deadline = time.time() + 10
            while d.call(cmd="status")["stimuli_released"] < n and time.time() < deadline:
                time.sleep(0.1)
            self.assertEqual(d.call(cmd="status")["stimuli_released"], n)
            self.check_paced(d, n, r"released 1 stimuli of client churn-", "released stimuli",
                             seconds)
        finally:
            d.stop()

    def test_dropped_barrier_members(self):
        d = Daemon(dict(WORLD, run={"mode": "lockstep"}))
        try:
            n, t0 = 1000, time.time()
            oks = churn(d.endpoint, n, lambda i: {"cmd": "barrier_join", "quorum": 1, "id": i})
            seconds = time.time() - t0
            self.assertTrue(all(oks))
            self.check_paced(d, n, r"barrier: dropped churn-", "barrier members dropped", seconds)
            self.assertEqual(d.call(cmd="status").get("barrier_members", 0), 0)
        finally:
            d.stop()


class ClientTable(unittest.TestCase):
    """Names past the 4,096 records the daemon keeps do not grow it."""

    def test_names_past_the_table(self):
        d = Daemon(WORLD)
        try:
            status = lambda i: {"cmd": "status", "id": i}  # noqa: E731
            self.assertTrue(all(churn(d.endpoint, 5000, status)))
            full = rss_kib(d.proc.pid)
            self.assertTrue(all(churn(d.endpoint, 5000, status, first=5000)))
            grown = rss_kib(d.proc.pid) - full
            print(f"5,000 more names past a full table: {grown} KiB", flush=True)
            if not adv.SANITIZED:  # ASan's quarantine keeps what is freed: 11.4 MB here
                self.assertLess(grown, 1024)
            self.assertEqual(d.log_text().count("WARN"), 0, d.log_text()[-1500:])
        finally:
            d.stop()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2)
