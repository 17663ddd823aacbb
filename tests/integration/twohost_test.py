#!/usr/bin/python3
"""twohost_test.py - more than one host (issue 17): "host A" and "host B" are two network
namespaces joined by a veth pair (10.77.0.1/24 and 10.77.0.2/24), with multicast routed
over it, made inside the test's own private network namespace, so no interface of the
machine is involved and no traffic goes anywhere but between A and B. The daemon runs on
A with CURVE, its command endpoint bound to A's veth address, its telemetry on udpm with
ttl=1; discover, watch, the controller and lcm-logger run on B; physarum-snap makes a
montage from B's log.

Run as root inside tests/integration/netns_run.sh, in a mount namespace of its own (ip
netns keeps its namespaces under /run/netns, which the test mounts privately):
    netns_run.sh unshare -m --propagation private python3 twohost_test.py BUILD_DIR
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import unittest

import harness
from harness import Keys

BUILD = sys.argv[1]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
CTL = os.path.join(BUILD, "clients", "physarum-ctl")
STEER = os.path.join(BUILD, "clients", "physarum-steer")
SNAP = os.path.join(BUILD, "clients", "physarum-snap")
harness.setup(PHYSARUMD)

A_ADDR, B_ADDR = "10.77.0.1", "10.77.0.2"
ENDPOINT = f"tcp://{A_ADDR}:7740"
URL = "udpm://239.255.76.67:7667?ttl=1"  # ttl=0 would keep it on host A
PREFIX = "HOSTA_"
EVERY = 50  # frame_every: exact frames for the montage


def ip(*args):
    p = subprocess.run(["ip"] + list(args), capture_output=True, text=True)
    assert p.returncode == 0, (args, p.stderr)
    return p.stdout


def on(host, *cmd):
    return ["ip", "netns", "exec", host] + list(cmd)


def make_hosts():
    """Hosts A and B inside this test's namespace, and the link between them."""
    os.makedirs("/run/netns", exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "tmpfs", "/run/netns"], check=True)
    for h in ("A", "B"):
        ip("netns", "add", h)
    ip("link", "add", "veth-a", "type", "veth", "peer", "name", "veth-b")
    for h, dev, addr in (("A", "veth-a", A_ADDR), ("B", "veth-b", B_ADDR)):
        ip("link", "set", dev, "netns", h)
        ip("-n", h, "addr", "add", addr + "/24", "dev", dev)
        ip("-n", h, "link", "set", "lo", "up")
        ip("-n", h, "link", "set", dev, "up")
        ip("-n", h, "route", "add", "224.0.0.0/4", "dev", dev)


def config(curve):
    cfg = {"seed": 6, "params": {"oscillatory": True, "pID": 0.05},
           "arena": {"width": 200, "height": 160},
           "setup": [{"cmd": "add_blob", "x": 50, "y": 80, "n": 800}],
           "run": {"mode": "running", "rate": 30},  # 300 once steering starts
           "telemetry": {"lcm_url": URL, "prefix": PREFIX, "blobs_every": 10, "frame_hz": 2,
                         "frame_every": EVERY},
           "commands": {"endpoint": ENDPOINT}}
    if curve:
        cfg["curve"] = {"secret_key_file": "server.key", "allowed_keys_file": "clients.pub"}
    return cfg


class HostA:
    """physarumd on host A."""

    def __init__(self, tmp, cfg, files=None):
        for name, text in (files or {}).items():
            path = os.path.join(tmp, name)
            with open(path, "w") as f:
                f.write(text)
            os.chmod(path, 0o600)
        path = os.path.join(tmp, "config.json")
        with open(path, "w") as f:
            json.dump(cfg, f)
        self.log = open(os.path.join(tmp, "daemon.log"), "w+")
        self.proc = subprocess.Popen(on("A", PHYSARUMD, "--config", path), stderr=self.log)
        deadline = time.time() + 10
        while "commands on" not in self.log_text():
            assert self.proc.poll() is None and time.time() < deadline, self.log_text()
            time.sleep(0.05)

    def log_text(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        rc = self.proc.wait(20)
        assert rc == 0, (rc, self.log_text()[-2000:])


class TwoHosts(unittest.TestCase):
    def test_steer_from_b_to_a_daemon_with_curve(self):
        make_hosts()
        tmp = tempfile.TemporaryDirectory()
        # Without CURVE a daemon bound to a non-loopback address warns that anyone who
        # reaches it may command the blob.
        d = HostA(tmp.name, config(curve=False))
        d.stop()
        self.assertIn(f"WARN the command endpoint {ENDPOINT} is not loopback", d.log_text())

        keys = Keys("server", "pilot", "observer")
        d = HostA(tmp.name, config(curve=True), keys.files("pilot", "observer"))
        try:
            self.assertIn("CURVE on: 2 client keys allowed", d.log_text())
            self.assertNotIn("not loopback", d.log_text())
            observer = ["--server-key", keys.path["server"] + ".pub",
                        "--key", keys.path["observer"] + ".key"]

            def ctl(*args, timeout=10):
                p = subprocess.run(on("B", CTL, "--endpoint", ENDPOINT, *observer, *args),
                                   capture_output=True, text=True, timeout=timeout + 20)
                self.assertEqual(p.returncode, 0, (args, p.stderr))
                return json.loads(p.stdout)

            status = ctl("status")
            self.assertEqual(status["auth"], "curve")
            # Without keys B is refused at the handshake.
            p = subprocess.run(on("B", CTL, "--endpoint", ENDPOINT, "--timeout", "3", "status"),
                               capture_output=True, text=True, timeout=30)
            self.assertEqual(p.returncode, 1, p.stderr)

            # B hears A's telemetry: discover and watch.
            p = subprocess.run(on("B", CTL, "discover", "--lcm-url", URL, "--seconds", "2.5"),
                               capture_output=True, text=True, timeout=30)
            self.assertEqual(p.returncode, 0, p.stderr)
            seen = [json.loads(l) for l in p.stdout.splitlines()]
            self.assertEqual([(s["prefix"], s["endpoint"], s["auth"], s["instance"])
                              for s in seen], [(PREFIX, ENDPOINT, "curve", status["instance"])])
            w = subprocess.Popen(on("B", CTL, "watch", "--lcm-url", URL, "--prefix", PREFIX),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            log = os.path.join(tmp.name, "run.lcmlog")
            logger = subprocess.Popen(on("B", "lcm-logger", "--lcm-url=" + URL, "-c",
                                         PREFIX + ".*", "-f", log),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            time.sleep(1.5)
            w.send_signal(signal.SIGINT)
            out, _ = w.communicate(timeout=10)
            self.assertIn("particles 800", out)
            # Slow until now, so that the blob did not drift into a wall meanwhile.
            self.assertEqual(ctl("rate", "300")["rate"], 300)
            start = ctl("status")["step"]

            # The controller on B, CURVE over TCP to A, descriptors by multicast from A.
            t0 = time.time()
            p = subprocess.run(on("B", STEER, "--endpoint", ENDPOINT, "--lcm-url", URL,
                                  "--prefix", PREFIX, "--goal", "150,80", "--timeout", "60",
                                  "--quiet", "--server-key", keys.path["server"] + ".pub",
                                  "--key", keys.path["pilot"] + ".key"),
                               capture_output=True, text=True, timeout=120)
            seconds = time.time() - t0
            summary = json.loads(p.stdout.strip().splitlines()[-1])
            self.assertEqual(p.returncode, 0, (summary, p.stderr[-1000:]))
            end = ctl("status")["step"]
            b = max(ctl("blobs")["blobs"], key=lambda x: x["count"])
            self.assertGreater(b["cx"], 125, b)
            print(f"two hosts: arrived after {summary['steps']} steps ({seconds:.1f} s) from "
                  f"B, over CURVE to {ENDPOINT}, telemetry on {URL}")
            time.sleep(0.5)
            if logger.poll() is not None:
                self.fail("lcm-logger on B stopped: " + logger.stderr.read())
            logger.send_signal(signal.SIGINT)
            logger.wait(10)

            # The montage, on B, from B's log: exact frames at multiples of EVERY.
            first = (start // EVERY + 1) * EVERY
            last = end // EVERY * EVERY
            steps = [first, (first + last) // 2 // EVERY * EVERY, last]
            png = os.path.join(tmp.name, "montage.png")
            p = subprocess.run(on("B", SNAP, "montage", "--log", log, "--prefix", PREFIX,
                                  "--steps", ",".join(map(str, steps)), "--out", png, "--label"),
                               capture_output=True, text=True, timeout=60)
            self.assertEqual(p.returncode, 0, p.stderr)
            self.assertEqual(open(png, "rb").read(8), b"\x89PNG\r\n\x1a\n")
            self.assertGreater(os.path.getsize(png), 1000)
            made = json.loads(p.stdout)
            self.assertEqual((made["steps"], made["off"]), (steps, [0, 0, 0]))  # exact steps
            print(f"montage of steps {steps} from the log on B: {os.path.getsize(png)} bytes")

            # Everything went over the veth pair: this namespace has nothing but lo, and
            # A's end of the link carried the traffic.
            links = ip("-o", "link", "show").splitlines()
            self.assertEqual([l.split(":")[1].strip() for l in links], ["lo"])
            stats = ip("-n", "A", "-s", "-j", "link", "show", "veth-a")
            tx = json.loads(stats)[0]["stats64"]["tx"]
            self.assertGreater(tx["packets"], 100)
            print(f"veth-a sent {tx['packets']} packets, {tx['bytes']} bytes")
        finally:
            d.stop()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
