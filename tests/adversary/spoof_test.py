#!/usr/bin/python3
"""spoof_test.py - issue 10, "Clients must not trust a datagram": hostile telemetry,
published with LCM's real udpm transport (lcm_spoof) on the channels of a real daemon,
against the real physarum-ctl watch, physarum-steer (free-running), physarum-snap (live),
physarum-web and the Python package's Telemetry. Judged: every client stays alive;
thousands of truncated messages grow none of them by more than RSS_BOUND; steer does not
arrive on a spoofed descriptor at its goal (the daemon, asked over the command channel,
denies it); ctl watch prints no raw control characters of the network's. The fragments
phase sends raw datagrams that liblcm 1.3.1 itself mishandles before any code of ours
runs (a fragment offset that wraps at 2^32: SIGSEGV in every receiver without the filter
of clients/lib/phc_udpm.c and physarum/guard.py), then requires that watch and the Python
receiver still hear the daemon.

Run inside a private network namespace (netns_run.sh). Usage:
    spoof_test.py BUILD_DIR [--clients DIR] [--python DIR]
                  [--phases crash,leak,nan,arrival,escape,fragments]
--clients takes the programs from another build and --python the Python package from
another tree (to show the test fails on old clients); --phases runs only some attacks
(each old failure alone).
"""
import argparse
import json
import os
import re
import signal
import socket
import struct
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
STEER_S = 26       # steer's time budget: it outlives every attack (about 16 s of them)
CONFIG = {"seed": 3, "params": {"oscillatory": True},
          "arena": {"width": 200, "height": 200},
          "setup": [{"cmd": "add_blob", "x": 50, "y": 100, "n": 1500}],
          "run": {"mode": "running", "rate": 10},
          "telemetry": {"enabled": True, "blobs_every": 2, "frame_hz": 5, "status_hz": 5}}
# The daemon's own redraw sequence in ctl watch: the only escapes its output may hold.
REDRAW = re.compile(rb"\x1b\[\d+A\x1b\[J")
RAW_CONTROL = re.compile(rb"[\x00-\x08\x0b-\x1f\x7f-\x9f]")
GROUP = ("239.255.76.67", 7667)  # harness.LCM_URL's
PYTHON_DIR = os.path.join(HERE, "..", "..", "clients", "python")
# The Python receiver: counts the BLOBS it is given, printing the count twice a second.
PY_RECEIVER = """
import sys, time
sys.path[:0] = [sys.argv[1], sys.argv[2]]
import physarum
t = physarum.Telemetry(prefix=sys.argv[3], channels=("BLOBS",))
t.start()
while True:
    print(t.stats["decoded"], flush=True)
    t.drain()
    time.sleep(0.5)
"""


def fragment(seq, size, offset, no, count, payload):
    """An LC03 datagram: the fragment header, then payload (fragment 0's begins with the
    channel and its NUL)."""
    return struct.pack(">IIIIHH", 0x4C433033, seq, size, offset, no, count) + payload


def hostile_fragments():
    """Datagrams liblcm 1.3.1 mishandles, each sequence on a channel the clients hear."""
    ch = (PREFIX + "BLOBS").encode()
    first = fragment(7, 100, 0, 0, 2, ch + b"\0" + b"x" * 50)
    return [
        # the offset wraps: 0xfffffff0 + 50 passes its check as 34
        first, fragment(7, 100, 0xFFFFFFF0, 1, 2, b"y" * 50),
        # a fragment shorter than its header: its size wraps to 2^32 - 4
        fragment(8, 100, 0, 0, 2, ch + b"\0" + b"x" * 50),
        struct.pack(">IIII", 0x4C433033, 8, 100, 50),
        # fragment 0 at an offset, its channel not ended within the datagram
        fragment(9, 100, 90, 0, 2, ch),
        # a whole message whose channel does not end within the datagram
        struct.pack(">II", 0x4C433032, 10) + ch,
        # a fragmented message claiming 200 MB (liblcm would hold it until it completes)
        fragment(11, 200 << 20, 0, 0, 3500, ch + b"\0" + b"z" * 60000),
    ]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def send_raw(datagrams):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    for d in datagrams:
        s.sendto(d, GROUP)
        time.sleep(0.01)
    s.close()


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

    def __init__(self, bindir, build, python_dir, daemon, tmp):
        self.watch_out = open(os.path.join(tmp, "watch.out"), "wb+")
        self.py_out = open(os.path.join(tmp, "python.out"), "w+")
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
            "web": subprocess.Popen([os.path.join(bindir, "web", "physarum-web"), "--listen",
                                     "127.0.0.1:%d" % free_port(), "--endpoint",
                                     daemon.endpoint, "--prefix", PREFIX],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
            "python": subprocess.Popen([sys.executable, "-c", PY_RECEIVER, python_dir,
                                        os.path.join(build, "msgs", "python"), PREFIX],
                                       stdout=self.py_out, stderr=subprocess.STDOUT, text=True),
        }

    def heard(self):
        """What watch has printed, and the Python receiver's BLOBS so far."""
        self.watch_out.flush()
        self.py_out.seek(0)
        counts = [int(x) for x in self.py_out.read().split() if x.isdigit()]
        return os.path.getsize(self.watch_out.name), counts[-1] if counts else 0

    def rss(self):
        return {n: rss_kib(p.pid) for n, p in self.procs.items() if p.poll() is None}

    def dead(self, but=()):
        """Clients that are no longer running (with how they ended)."""
        return {n: p.returncode for n, p in self.procs.items()
                if n not in but and p.poll() is not None}

    def stop(self):
        for name in ("ctl watch", "snap", "web", "python"):
            p = self.procs[name]
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def run(build, bindir, python_dir, phases):
    harness.setup(os.path.join(build, "server", "physarumd"))
    sanitized = SANITIZED or asan_linked(os.path.join(bindir, "physarum-ctl"))
    rss_bound_kib = (64 if sanitized else 8) * 1024
    spoof, problems = Spoof(build), []
    d = harness.Daemon(CONFIG, prefix=PREFIX)
    tmp = tempfile.TemporaryDirectory()
    c = Clients(bindir, build, python_dir, d, tmp.name)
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
        if "fragments" in phases:
            before = c.heard()
            send_raw(hostile_fragments())
            time.sleep(1.5)
            if alive("hostile fragments"):
                after = c.heard()
                print(f"heard before/after the fragments (watch bytes, Python BLOBS): "
                      f"{before} -> {after}")
                if after[0] <= before[0] or after[1] <= before[1]:
                    problems.append(f"deaf after hostile fragments: {before} -> {after}")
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
    ap.add_argument("--python", default=PYTHON_DIR,
                    help="the directory holding the physarum package (default clients/python)")
    ap.add_argument("--phases", default="crash,leak,nan,arrival,escape,fragments")
    a = ap.parse_args()
    problems = run(a.build, a.clients or os.path.join(a.build, "clients"), a.python,
                   set(a.phases.split(",")))
    for p in problems:
        print("FAIL:", p)
    print("spoof_test:", "FAILED" if problems else "ok")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
