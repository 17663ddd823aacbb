#!/usr/bin/python3
"""spoof_test.py - issue 10, "Clients must not trust a datagram": hostile telemetry,
published with LCM's real udpm transport (lcm_spoof) on the channels of a real daemon,
against the real physarum-ctl watch, physarum-steer (free-running) and physarum-snap
(live). Judged: every client stays alive; thousands of truncated messages grow none of
them by more than RSS_BOUND; steer does not arrive on a spoofed descriptor at its goal
(the daemon, asked over the command channel, denies it); ctl watch prints no raw control
characters of the network's.

Run inside a private network namespace (netns_run.sh). Usage:
    spoof_test.py BUILD_DIR [--clients DIR] [--phases crash,leak,nan,arrival,escape]
--clients takes the three programs from another build (to show the test fails on old
clients); --phases runs only some attacks (each old failure alone).
"""
import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "integration"))
sys.path.insert(0, HERE)
import harness  # noqa: E402
from adv import MIB, SANITIZED, rss_kib  # noqa: E402

PREFIX = "S_"
GOAL = (170, 100)  # 120 cells from the blob: pushed, it moves up to 0.25 cells a step,
# and the daemon runs only about 200 steps during the test (10 steps/s)
STEER_S = 16       # steer's time budget: it outlives every attack
CONFIG = {"seed": 3, "params": {"oscillatory": True},
          "arena": {"width": 200, "height": 200},
          "setup": [{"cmd": "add_blob", "x": 50, "y": 100, "n": 1500}],
          "run": {"mode": "running", "rate": 10},
          "telemetry": {"enabled": True, "blobs_every": 2, "frame_hz": 5, "status_hz": 5}}
# The daemon's own redraw sequence in ctl watch: the only escapes its output may hold.
REDRAW = re.compile(rb"\x1b\[\d+A\x1b\[J")
RAW_CONTROL = re.compile(rb"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def asan_linked(path):
    p = subprocess.run(["ldd", path], capture_output=True, text=True)
    return "libasan" in p.stdout


class Spoof:
    def __init__(self, build):
        self.tool = os.path.join(build, "tests", "adversary", "lcm_spoof")

    def send(self, channel, payload, count, rate, *args):
        p = subprocess.run([self.tool, harness.LCM_URL, PREFIX + channel, payload, str(count),
                            str(rate)] + [str(a) for a in args],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, (payload, p.stdout, p.stderr)
        return json.loads(p.stdout)


class Clients:
    """The three clients, started on the daemon and watched."""

    def __init__(self, bindir, daemon, tmp):
        self.watch_out = open(os.path.join(tmp, "watch.out"), "wb+")
        self.procs = {
            "ctl watch": subprocess.Popen([os.path.join(bindir, "physarum-ctl"), "watch",
                                           "--prefix", PREFIX], stdout=self.watch_out,
                                          stderr=subprocess.DEVNULL),
            "steer": subprocess.Popen([os.path.join(bindir, "physarum-steer"), "--endpoint",
                                       daemon.endpoint, "--prefix", PREFIX, "--quiet", "--goal",
                                       "%d,%d" % GOAL, "--timeout", str(STEER_S)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True),
            "snap": subprocess.Popen([os.path.join(bindir, "physarum-snap"), "montage",
                                      "--steps", "1000000000", "--prefix", PREFIX, "--out",
                                      os.path.join(tmp, "never.png"), "--timeout", "60"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        }

    def rss(self):
        return {n: rss_kib(p.pid) for n, p in self.procs.items() if p.poll() is None}

    def dead(self, but=()):
        """Clients that are no longer running (with how they ended)."""
        return {n: p.returncode for n, p in self.procs.items()
                if n not in but and p.poll() is not None}

    def stop(self):
        for name in ("ctl watch", "snap"):
            p = self.procs[name]
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def run(build, bindir, phases):
    harness.setup(os.path.join(build, "server", "physarumd"))
    sanitized = SANITIZED or asan_linked(os.path.join(bindir, "physarum-ctl"))
    rss_bound_kib = (64 if sanitized else 8) * 1024
    spoof, problems = Spoof(build), []
    d = harness.Daemon(CONFIG, prefix=PREFIX)
    tmp = tempfile.TemporaryDirectory()
    c = Clients(bindir, d, tmp.name)
    t0 = time.time()
    try:
        time.sleep(2.5)  # subscribed, steering, a few frames and blobs drawn
        assert not c.dead(), ("a client did not start", c.dead())

        def alive(after):
            # steer may end by itself only when its budget runs out
            gone = c.dead()
            if gone:
                problems.append(f"after {after}: not running: {gone}")
            return not gone

        if "crash" in phases:
            spoof.send("BLOBS", "huge-blobs", 200, 1000)
            spoof.send("STIMULI", "huge-stimuli", 200, 1000)
            spoof.send("FLUX", "huge-frame", 200, 1000)
            time.sleep(0.5)
            alive("2^31-1 counts")
        if "leak" in phases:
            before = c.rss()
            spoof.send("BLOBS", "truncated-blobs", 5000, 2500)
            spoof.send("STIMULI", "truncated-stimuli", 3000, 2500)
            time.sleep(0.5)
            after = c.rss()
            print(f"RSS before/after 8,000 truncated messages (KiB): {before} -> {after}"
                  f" (bound {rss_bound_kib} KiB growth)")
            for name, kib in after.items():
                if kib - before[name] >= rss_bound_kib:
                    problems.append(f"{name} grew by {kib - before[name]} KiB "
                                    f"(bound {rss_bound_kib}) after truncated messages")
            alive("truncated messages")
        if "nan" in phases:
            spoof.send("BLOBS", "nan-blobs", 200, 500)
            time.sleep(0.3)
            alive("NaN descriptors")
        if "arrival" in phases:
            spoof.send("BLOBS", "goal", 100, 50, *GOAL)
            time.sleep(0.3)
            if c.procs["steer"].poll() is not None:
                problems.append("steer stopped while its goal was only spoofed")
        if "escape" in phases:
            spoof.send("STATUS", "evil-status", 30, 20)
            time.sleep(0.5)  # the next real BLOBS prints the status last seen
        alive("every attack")
        print(f"attacks done after {time.time() - t0:.1f} s")
        steer = c.procs["steer"]
        out, err = steer.communicate(timeout=STEER_S + 30)
        summary = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        print("steer:", summary)
        # 1: its budget ran out (under LeakSanitizer, a leak would make it 23)
        if steer.returncode != 1 or summary.get("result") == "arrived":
            problems.append(f"steer ended {steer.returncode} {summary}: {err[-500:]}")
        if "arrival" in phases and summary.get("unconfirmed", 0) < 1:
            problems.append(f"steer never asked the daemon about the spoofed arrival: {summary}")
        b = max(d.call(cmd="blobs")["blobs"], key=lambda x: x["count"])
        print(f"the daemon's blob: ({b['cx']:.1f}, {b['cy']:.1f})")
    finally:
        c.stop()
        d.stop()
    # Interrupted, watch exits 0 and snap 1 (its frames never came); a signal's death is
    # negative, and LeakSanitizer's verdict on a leak 23.
    for name, want in (("ctl watch", 0), ("snap", 1)):
        if c.procs[name].returncode != want:
            problems.append(f"{name} exited {c.procs[name].returncode}, not {want}")
    c.watch_out.seek(0)
    text = c.watch_out.read()
    if b"blobs at step" not in text:
        problems.append("ctl watch printed no blobs")
    raw = RAW_CONTROL.findall(REDRAW.sub(b"", text))
    if raw:
        problems.append(f"ctl watch printed {len(raw)} raw control characters, e.g. {raw[:5]}")
    if "escape" in phases and b"\\x1b]0;pwned" not in text:
        problems.append("ctl watch never showed the spoofed mode, escaped")
    print(f"total {time.time() - t0:.1f} s")
    return problems


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--clients", help="the directory of the clients (default BUILD/clients)")
    ap.add_argument("--phases", default="crash,leak,nan,arrival,escape")
    a = ap.parse_args()
    problems = run(a.build, a.clients or os.path.join(a.build, "clients"),
                   set(a.phases.split(",")))
    for p in problems:
        print("FAIL:", p)
    print("spoof_test:", "FAILED" if problems else "ok")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
