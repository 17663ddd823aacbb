#!/usr/bin/python3
"""multi_test.py - several controllers in one world (issue 17): physarum-steer's own
names, its cleanup on exit and on signals, following its blob through a fusion, --avoid
against an obstacle blob, and two and four controllers each driving its own blob of one
world to its own goal, free-running and in barrier lockstep (deterministic).

The real daemon, real ZeroMQ and LCM udpm, inside a private network namespace
(netns_run.sh). Usage: multi_test.py BUILD_DIR [TestCase.test_name ...]
"""
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import unittest
import warnings

import harness

warnings.simplefilter("ignore", ResourceWarning)
BUILD = sys.argv[1]
STEER = os.path.join(BUILD, "clients", "physarum-steer")
harness.setup(os.path.join(BUILD, "server", "physarumd"))
PREFIX = "M_"

# Four blobs of 700 particles in two lanes of a 240 x 180 lattice, each to be driven
# 70 to 80 cells along its lane: the front blob of a lane away from the one behind it,
# which follows into the room it left (about 500 steps each).
BLOBS4 = [(40, 45), (125, 45), (40, 135), (125, 135)]
GOALS4 = [(110, 45), (205, 45), (110, 135), (205, 135)]


def config(blobs, mode="lockstep", rate=300, n=700, seed=3, telemetry=True):
    return {"seed": seed, "params": {"oscillatory": True, "pID": 0.05},
            "arena": {"width": 240, "height": 180},
            "setup": [{"cmd": "add_blob", "x": x, "y": y, "n": k}
                      for x, y, k in [(b[0], b[1], b[2] if len(b) > 2 else n) for b in blobs]],
            "run": {"mode": mode, "rate": rate},
            "telemetry": {"enabled": telemetry, "blobs_every": 10}}


def nearest(blobs, x, y):
    return min(blobs, key=lambda b: (b["cx"] - x) ** 2 + (b["cy"] - y) ** 2)


def start_steer(d, *args, live=False):
    cmd = [STEER, "--endpoint", d.endpoint, "--quiet"] + list(args)
    if live:
        cmd += ["--prefix", PREFIX, "--lcm-url", harness.LCM_URL]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(p, timeout=120):
    out, err = p.communicate(timeout=timeout)
    lines = out.strip().splitlines()
    return p.returncode, (json.loads(lines[-1]) if lines else {}), err


def fused(blobs, ids):
    """The controlled blobs that are gone, or that absorbed another controlled one."""
    by_id = {b["id"]: b for b in blobs}
    return [i for i in ids if i not in by_id or set(by_id[i]["absorbed"]) & set(ids)]


class Together(unittest.TestCase):
    """Each controller drives its own blob to its own goal; with --avoid no two fuse."""

    def run_world(self, n, live, names=None, extra=()):
        cfg = config(BLOBS4[:n], mode="running" if live else "lockstep")
        d = harness.Daemon(cfg, prefix=PREFIX)
        try:
            if live:
                time.sleep(0.3)
                blobs = d.call(cmd="blobs")["blobs"]
            else:
                blobs = d.call(cmd="step", n=100)["blobs"]
            self.assertEqual(len(blobs), n, blobs)
            ids = [nearest(blobs, x, y)["id"] for x, y in BLOBS4[:n]]
            t0 = time.time()
            procs = []
            for k in range(n):
                args = ["--blob", str(ids[k]), "--goal", "%d,%d" % GOALS4[k], "--avoid",
                        "--max-steps", "4000", "--on-fusion", "stop"] + list(extra)
                if names:
                    args += ["--name", names[k]]
                if live:
                    args += ["--timeout", "60"]
                else:
                    args += ["--barrier", "--quorum", str(n)]
                procs.append(start_steer(d, *args, live=live))
            results = [finish(p) for p in procs]
            seconds = time.time() - t0
            for k, (rc, summary, err) in enumerate(results):
                self.assertEqual(rc, 0, (k, summary, err[-800:]))
                self.assertEqual(summary["result"], "arrived")
            after = d.call(cmd="blobs")["blobs"]
            self.assertEqual(fused(after, ids), [], after)  # no two controlled blobs fused
            self.assertEqual(d.call(cmd="list")["stimuli"], [])  # each removed its own
            status = d.call(cmd="status", hash=True)
            print(f"{n} controllers, {'free-running' if live else 'barrier'}: arrived after "
                  f"{[s['steps'] for _, s, _ in results]} steps in {seconds:.1f} s")
            return results, status
        finally:
            d.stop()

    def test_two_free_running_default_names(self):
        # The bug of issue 17: both used the identity "steer", and the second never heard
        # a reply. Default names are steer-HOST-PID: distinct, and the owners of stimuli.
        results, _ = self.run_world(2, live=True)
        names = [s["name"] for _, s, _ in results]
        self.assertNotEqual(names[0], names[1])
        for name in names:
            self.assertRegex(name, r"^steer-[A-Za-z0-9._-]+-[0-9]+$")

    def test_four_free_running(self):
        self.run_world(4, live=True)

    def test_four_in_barrier_lockstep_are_deterministic(self):
        names = ["lane1-back", "lane1-front", "lane2-back", "lane2-front"]
        runs = [self.run_world(4, live=False, names=names) for _ in range(2)]
        steps = [[s["steps"] for _, s, _ in results] for results, _ in runs]
        self.assertEqual(steps[0], steps[1])
        self.assertEqual(runs[0][1]["state_hash"], runs[1][1]["state_hash"])
        self.assertEqual(runs[0][1]["step"], runs[1][1]["step"])


class Cleanup(unittest.TestCase):
    """--cleanup (the default) removes the controller's stimuli however it ends."""

    def setUp(self):
        self.d = harness.Daemon(config([(60, 90)], mode="running", rate=200), prefix=PREFIX)

    def tearDown(self):
        self.d.stop()

    def owned(self, name):
        return [s for s in self.d.call(cmd="list")["stimuli"] if s["owner"] == name]

    def wait_owned(self, name, timeout=10):
        deadline = time.time() + timeout
        while not self.owned(name):
            self.assertLess(time.time(), deadline, f"{name} never placed a stimulus")
            time.sleep(0.05)

    def test_signals(self):
        for sig, rc in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
            p = start_steer(self.d, "--goal", "200,90", "--name", "sig", live=True)
            self.wait_owned("sig")
            p.send_signal(sig)
            code, summary, err = finish(p, 30)
            self.assertEqual((code, summary["result"]), (rc, "interrupted"), err)
            self.assertEqual(self.owned("sig"), [])
        # --no-cleanup leaves them, as before
        p = start_steer(self.d, "--goal", "200,90", "--name", "keep", "--no-cleanup", live=True)
        self.wait_owned("keep")
        p.send_signal(signal.SIGINT)
        self.assertEqual(finish(p, 30)[0], 130)
        self.assertEqual(len(self.owned("keep")), 1)

    def test_interrupted_in_a_long_step(self):
        # Interrupted while its step request runs: the cleanup's replies are told from
        # the step's, which comes later (replies are matched by id).
        self.d.call(cmd="lockstep")
        p = start_steer(self.d, "--lockstep", "--every", "100000", "--goal", "200,90",
                        "--name", "slow")
        deadline = time.time() + 10
        while self.d.call(cmd="status")["queued_steps"] == 0:
            self.assertLess(time.time(), deadline)
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        code, summary, err = finish(p, 30)
        self.assertEqual((code, summary["result"]), (130, "interrupted"), err)
        self.assertEqual(self.owned("slow"), [])


class Lineage(unittest.TestCase):
    """The controller follows its blob by the lineage; it says what happened."""

    BIG, SMALL = (70, 90, 1000), (150, 90, 400)

    def drive_small_into_big(self, *args):
        d = harness.Daemon(config([self.BIG, self.SMALL], telemetry=False), prefix=PREFIX)
        try:
            blobs = d.call(cmd="step", n=100)["blobs"]
            big, small = nearest(blobs, *self.BIG[:2]), nearest(blobs, *self.SMALL[:2])
            self.assertNotEqual(big["id"], small["id"])
            p = start_steer(d, "--lockstep", "--blob", str(small["id"]), "--goal",
                            "%d,%d" % (big["cx"], big["cy"]), "--tolerance", "12",
                            "--max-steps", "4000", "--name", "follower", *args)
            rc, summary, err = finish(p)
            return rc, summary, err, big["id"], small["id"]
        finally:
            d.stop()

    def test_fusion_stop(self):
        rc, summary, err, big, small = self.drive_small_into_big("--on-fusion", "stop")
        self.assertEqual((rc, summary["result"]), (4, "lost"), err)
        self.assertIn(f"blob {small} fused into blob {big}; stopping (--on-fusion stop)", err)

    def test_fusion_follow(self):
        rc, summary, err, big, small = self.drive_small_into_big()  # follow: the default
        self.assertEqual(rc, 0, err)
        self.assertIn(f"blob {small} fused into blob {big}; now following blob {big}", err)
        self.assertEqual((summary["blob"], summary["lineage"]), (big, 1))


    def test_split_then_gone(self):
        """A second member of the barrier cuts the followed blob in two with a wall, then
        removes every particle: the controller says which part broke away, then that its
        blob is gone, and stops (4)."""
        d = harness.Daemon(config([(90, 90, 1000)], telemetry=False), prefix=PREFIX)
        cutter = harness.Client(d.endpoint, "zz-cutter")
        try:
            blob = d.call(cmd="step", n=100)["blobs"][0]
            cx = round(blob["cx"])
            p = start_steer(d, "--barrier", "--quorum", "2", "--blob", str(blob["id"]),
                            "--goal", "200,90", "--name", "follower")
            self.assertTrue(cutter.call(cmd="barrier_join", quorum=2)["ok"])
            plan = {2: [{"cmd": "add_walls", "shape": "rect", "x": cx + 6, "y": 0, "w": 6,
                         "h": 180}],
                    5: [{"cmd": "remove_particles", "shape": "rect", "x": 0, "y": 0, "w": 240,
                         "h": 180}]}
            for k in range(8):
                r = cutter.call(cmd="barrier_step", n=20, commands=plan.get(k, []), timeout=30)
                self.assertTrue(r["ok"], r)
                if k == 2:  # the round the wall went up in: the controller's reply is this one
                    parts = sorted(r["blobs"], key=lambda b: -b["count"])
                    self.assertEqual(len(parts), 2, parts)
                    self.assertEqual((parts[0]["id"], parts[1]["parent"]),
                                     (blob["id"], blob["id"]))
            self.assertTrue(cutter.call(cmd="barrier_leave")["ok"])
            rc, summary, err = finish(p)
            self.assertEqual((rc, summary["result"]), (4, "lost"), err)
            self.assertIn(f"blob {blob['id']} split: blob {parts[1]['id']} "
                          f"({parts[1]['count']} particles) broke away; still following "
                          f"{blob['id']}", err)
            self.assertIn(f"blob {blob['id']} is gone: no blob absorbed it or split from it; "
                          "stopping", err)
        finally:
            cutter.close()
            d.stop()


class Avoid(unittest.TestCase):
    """--avoid at work: a controller whose straight path runs through another blob drives
    into it without, and around it with (lockstep, so each run is the same)."""

    def run_past(self, *args):
        d = harness.Daemon(config([(40, 90, 700), (120, 90, 500)], telemetry=False),
                           prefix=PREFIX)
        try:
            blobs = d.call(cmd="step", n=100)["blobs"]
            me, other = nearest(blobs, 40, 90), nearest(blobs, 120, 90)
            p = start_steer(d, "--lockstep", "--blob", str(me["id"]), "--goal", "200,90",
                            "--max-steps", "4000", "--name", "passer", *args)
            rc, summary, err = finish(p)
            self.assertEqual(rc, 0, (summary, err))
            return d.call(cmd="blobs")["blobs"], me["id"], other["id"], summary
        finally:
            d.stop()

    def test_avoid_goes_around(self):
        after, me, other, _ = self.run_past()
        self.assertEqual(len(after), 1, after)
        self.assertIn(other, after[0]["absorbed"])  # it ploughed through the other blob
        after, me, other, summary = self.run_past("--avoid")
        self.assertEqual(sorted(b["id"] for b in after), sorted([me, other]), after)
        print(f"--avoid: around the other blob in {summary['steps']} steps")


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
