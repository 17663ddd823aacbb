#!/usr/bin/python3
"""discover_test.py - several robots on one network (issue 17): three daemons with
distinct prefixes and endpoints on one LCM group, one of them with CURVE.
physarum-ctl discover lists all three with what a client needs (prefix, endpoint,
instance, lattice, auth); a controller per daemon steers its own blob to its goal, and
physarum-ctl watch --prefix shows each daemon apart while they run.

The real daemons, ZeroMQ and LCM udpm, inside a private network namespace
(netns_run.sh). Usage: discover_test.py BUILD_DIR
"""
import json
import os
import signal
import subprocess
import sys
import time
import unittest

import harness
from harness import Daemon, Keys

BUILD = sys.argv[1]
CTL = os.path.join(BUILD, "clients", "physarum-ctl")
STEER = os.path.join(BUILD, "clients", "physarum-steer")
SPOOF = os.path.join(BUILD, "tests", "adversary", "lcm_spoof")
harness.setup(os.path.join(BUILD, "server", "physarumd"))

# prefix, lattice width, particles, CURVE: told apart by all three
ROBOTS = [("R1_", 160, 600, False), ("R2_", 180, 700, False), ("R3_", 200, 800, True)]


def world(width, n):
    return {"seed": 4, "params": {"oscillatory": True, "pID": 0.05},
            "arena": {"width": width, "height": 160},
            "setup": [{"cmd": "add_blob", "x": 50, "y": 80, "n": n}],
            "run": {"mode": "running", "rate": 30}, "telemetry": {"blobs_every": 10}}


class Discovery(unittest.TestCase):
    def test_a_forged_rate_keeps_the_listing_json(self):
        # a STATUS whose steps_per_s is NaN was listed as "steps_per_s":nan, not JSON:
        # jq stopped there, losing every daemon listed after it
        spoof = subprocess.Popen([SPOOF, harness.LCM_URL, "PHYSARUM_STATUS", "nan-status",
                                  "40", "20"], stdout=subprocess.DEVNULL)
        try:
            p = subprocess.run([CTL, "discover", "--lcm-url", harness.LCM_URL,
                                "--seconds", "1"], capture_output=True, text=True, timeout=30)
        finally:
            spoof.kill()
            spoof.wait()
        self.assertEqual(p.returncode, 0, p.stderr)
        listed = [json.loads(line) for line in p.stdout.splitlines()]
        self.assertEqual([(d["prefix"], d["steps_per_s"]) for d in listed],
                         [("PHYSARUM_", None)])

    def test_three_daemons_on_one_group(self):
        keys = Keys("server", "tester", "pilot")
        daemons = {}
        try:
            for prefix, width, n, curve in ROBOTS:
                cfg = world(width, n)
                if curve:
                    cfg["curve"] = {"secret_key_file": "server.key",
                                    "allowed_keys_file": "clients.pub"}
                daemons[prefix] = Daemon(cfg, prefix=prefix,
                                         files=keys.files("tester", "pilot") if curve else None,
                                         curve=keys.curve("tester") if curve else None)
            t0 = time.time()
            p = subprocess.run([CTL, "discover", "--lcm-url", harness.LCM_URL, "--seconds", "3"],
                               capture_output=True, text=True, timeout=30)
            print(f"discover: {len(p.stdout.splitlines())} daemons in {time.time() - t0:.1f} s")
            self.assertEqual(p.returncode, 0, p.stderr)
            found = {}
            for line in p.stdout.splitlines():
                d = json.loads(line)
                found[d["prefix"]] = d
            self.assertEqual(sorted(found), [r[0] for r in ROBOTS])
            for prefix, width, n, curve in ROBOTS:
                d, status = found[prefix], daemons[prefix].call(cmd="status")
                self.assertEqual(d["endpoint"], daemons[prefix].endpoint)
                self.assertEqual(d["instance"], status["instance"])
                self.assertEqual((d["width"], d["height"]), (width, 160))
                self.assertEqual(d["auth"], "curve" if curve else "none")
                self.assertEqual((d["particles"], d["mode"]), (n, "running"))
                self.assertGreaterEqual(d["heard"], 2)

            # A controller per daemon, each found by what discover said; watch shows each.
            # The worlds ran slowly until now, so that no blob drifted into a wall meanwhile.
            steers, watches = {}, {}
            for prefix, width, n, curve in ROBOTS:
                daemons[prefix].call(cmd="rate", steps_per_s=300)
                args = [STEER, "--endpoint", found[prefix]["endpoint"], "--prefix", prefix,
                        "--lcm-url", harness.LCM_URL, "--goal", f"{width - 50},80", "--quiet",
                        "--timeout", "60"]
                if curve:
                    args += ["--server-key", keys.path["server"] + ".pub",
                             "--key", keys.path["pilot"] + ".key"]
                steers[prefix] = subprocess.Popen(args, stdout=subprocess.PIPE,
                                                  stderr=subprocess.PIPE, text=True)
                watches[prefix] = subprocess.Popen(
                    [CTL, "watch", "--prefix", prefix, "--lcm-url", harness.LCM_URL],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            time.sleep(2.5)
            for prefix, width, n, curve in ROBOTS:
                w = watches[prefix]
                w.send_signal(signal.SIGINT)
                out, _ = w.communicate(timeout=10)
                self.assertIn(f"particles {n}", out)
                for other in ROBOTS:
                    if other[0] != prefix:
                        self.assertNotIn(f"particles {other[2]}", out)
            for prefix, width, n, curve in ROBOTS:
                out, err = steers[prefix].communicate(timeout=90)
                summary = json.loads(out.strip().splitlines()[-1])
                self.assertEqual(steers[prefix].returncode, 0, (prefix, summary, err[-500:]))
                b = max(daemons[prefix].call(cmd="blobs")["blobs"], key=lambda x: x["count"])
                self.assertGreater(b["cx"], width - 75, (prefix, b))  # the daemon's own view
                print(f"{prefix}: arrived after {summary['steps']} steps")
        finally:
            for d in daemons.values():
                d.stop()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
