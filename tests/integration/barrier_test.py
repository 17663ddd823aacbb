#!/usr/bin/python3
"""barrier_test.py - the shared lockstep barrier (msgs/PROTOCOL.md "The barrier"): two
controllers that step together reach the same final state hash in every run, whatever
their relative speeds (randomised delays, either joining first); late joiners; members
dropped for silence and for a closed connection, with an EVENTS event; the refusals; and
the round trip, measured.

The real daemon over real ZeroMQ and LCM udpm, inside a private network namespace
(netns_run.sh). Usage: barrier_test.py BUILD_DIR [TestCase.test_name ...]
"""
import os
import random
import sys
import threading
import time
import unittest

import harness
from harness import Client, Daemon

BUILD = sys.argv[1]
harness.setup(os.path.join(BUILD, "server", "physarumd"), os.path.join(BUILD, "tests", "lcm_tap"))

WORLD = {"seed": 11, "params": {"oscillatory": True}, "arena": {"width": 96, "height": 96},
         "setup": [{"cmd": "add_blob", "x": 48, "y": 48, "n": 600}],
         "run": {"mode": "lockstep"},
         "commands": {"max_step": 2000000, "barrier_timeout_s": 1, "max_barrier_members": 4}}


def ok(reply):
    assert reply["ok"], reply
    return reply


class Member(threading.Thread):
    """A controller in the barrier: each round it asks for n steps with commands worked out
    from the last reply alone (a light behind the blob, moved; a short-lived attractant
    ahead, new each round; a parameter set its own way), after a random delay of up to
    15 ms."""

    def __init__(self, endpoint, name, n, rounds, rng, side):
        super().__init__()
        self.c = Client(endpoint, name)
        self.n, self.rounds, self.rng, self.side = n, rounds, rng, side
        self.error = None
        self.light = None

    def commands(self, blobs):
        b = max(blobs, key=lambda x: x["count"])
        x, y = b["cx"] - 12 * self.side, b["cy"]
        # Each sets the rotation angle its own way: where both do in one round, the state
        # depends on which applies last (by name: beta).
        cmds = [{"cmd": "attract", "x": b["cx"] + 14 * self.side, "y": b["cy"] + 3,
                 "expires": 3 * self.n},
                {"cmd": "set", "name": "RA", "value": 45 + 5 * self.side}]
        if self.light is None:
            cmds.append({"cmd": "irradiate", "shape": "disc", "x": x, "y": y, "r": 8,
                         "weight": 0.3})
        else:
            cmds.append({"cmd": "move", "stimulus": self.light, "x": x, "y": y})
        return cmds

    def run(self):
        try:
            ok(self.c.call(cmd="barrier_join", quorum=2))
            blobs, cmds = None, []
            for _ in range(self.rounds):
                time.sleep(self.rng.uniform(0, 0.015))
                r = ok(self.c.call(cmd="barrier_step", n=self.n, commands=cmds, timeout=30))
                for res in r["results"]:
                    assert res["ok"], res
                if self.light is None and len(r["results"]) == 3:
                    self.light = r["results"][2]["stimulus"]
                blobs = r["blobs"]
                cmds = self.commands(blobs)
            ok(self.c.call(cmd="barrier_leave"))
        except Exception as e:  # reported by the test
            self.error = e
        finally:
            self.c.close()


class Determinism(unittest.TestCase):
    def one_run(self, seed, beta_first):
        d = Daemon(WORLD)
        try:
            rng = random.Random(seed)
            # 7 and 5 steps a request: the rounds of the two interleave, and both end at
            # step 210.
            a = Member(d.endpoint, "alpha", 7, 30, random.Random(rng.random()), 1)
            b = Member(d.endpoint, "beta", 5, 42, random.Random(rng.random()), -1)
            first, second = (b, a) if beta_first else (a, b)
            first.start()
            time.sleep(rng.uniform(0, 0.05))
            second.start()
            a.join(60), b.join(60)
            self.assertIsNone(a.error)
            self.assertIsNone(b.error)
            st = d.call(cmd="status", hash=True)
            listed = sorted((s["stimulus"], s["owner"]) for s in d.call(cmd="list")["stimuli"])
            base = listed[0][0] if listed else 0  # ids start from a base drawn per instance
            return st["step"], st["state_hash"], [(i - base, o) for i, o in listed]
        finally:
            d.stop()

    def test_same_hash_whatever_the_timing(self):
        runs = [self.one_run(seed, beta_first=seed % 2 == 1) for seed in (1, 2, 3, 4)]
        print("barrier runs:", [(s, h) for s, h, _ in runs])
        self.assertEqual(runs[0][0], 210)
        for r in runs[1:]:
            self.assertEqual(r, runs[0])


class Rules(unittest.TestCase):
    def setUp(self):
        self.d = Daemon(WORLD)
        self.a = Client(self.d.endpoint, "alpha")
        self.b = Client(self.d.endpoint, "beta")

    def tearDown(self):
        self.a.close()
        self.b.close()
        self.d.stop()

    def refused(self, client, error, field="", **req):
        r = client.call(**req)
        self.assertFalse(r["ok"], r)
        self.assertEqual((r["error"], r["field"]), (error, field), r)
        return r

    def test_refusals(self):
        self.refused(self.a, "bad_state", cmd="barrier_step", n=1)  # not a member
        self.refused(self.a, "bad_state", cmd="barrier_leave")
        self.refused(self.a, "out_of_range", "quorum", cmd="barrier_join", quorum=5)
        ok(self.a.call(cmd="barrier_join"))
        r = self.refused(self.d.client, "bad_state", cmd="step", n=1)  # the members step it
        self.assertIn("barrier_join", r["message"])
        self.refused(self.a, "invalid_argument", "commands", cmd="barrier_step",
                     commands=[{"cmd": "list"}, {"cmd": "step", "n": 3}])
        self.refused(self.a, "unknown_name", "commands", cmd="barrier_step",
                     commands=[{"cmd": "atract", "x": 1, "y": 1}])
        self.refused(self.a, "wrong_type", "commands", cmd="barrier_step", commands={"cmd": "x"})
        # a command's name refused says why: its type, its length, a NUL byte
        self.refused(self.a, "missing_field", "commands", cmd="barrier_step", commands=[{}])
        self.refused(self.a, "wrong_type", "commands", cmd="barrier_step", commands=[{"cmd": 7}])
        self.refused(self.a, "out_of_range", "commands", cmd="barrier_step",
                     commands=[{"cmd": "l" * 40}])
        self.refused(self.a, "invalid_argument", "commands", cmd="barrier_step",
                     commands=[{"cmd": "li\x00st"}])
        self.refused(self.a, "limit_exceeded", "commands", cmd="barrier_step",
                     commands=[{"cmd": "list"}] * 65)
        # one request in at a time
        ok(self.b.call(cmd="barrier_join"))
        self.a.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 3}))
        self.refused(self.a, "limit_exceeded", cmd="barrier_step", n=1)
        ok(self.b.call(cmd="barrier_step", n=3))
        self.assertEqual(self.a.recv()["step"], 3)
        # a command that fails inside the batch is reported in its place; the rest apply
        self.a.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 1, "commands": [
            {"cmd": "remove", "stimulus": 1, "id": "first"}, {"cmd": "attract", "x": 5, "y": 5}]}))
        ok(self.b.call(cmd="barrier_step", n=1))
        r = ok(self.a.recv())
        self.assertEqual([x["ok"] for x in r["results"]], [False, True])
        self.assertEqual((r["results"][0]["error"], r["results"][0]["id"]), ("not_found", "first"))
        self.assertEqual(r["members"], ["alpha", "beta"])
        # running: no barrier steps; the members stay
        ok(self.d.call(cmd="resume"))
        self.refused(self.a, "bad_state", cmd="barrier_step", n=1)
        self.assertEqual(self.d.call(cmd="status")["barrier_members"], 2)

    def test_members_cap(self):
        names = ["m1", "m2", "m3", "m4"]
        clients = [Client(self.d.endpoint, n) for n in names]
        try:
            for c in clients:
                ok(c.call(cmd="barrier_join"))
            r = self.refused(self.a, "limit_exceeded", cmd="barrier_join")
            self.assertIn("max_barrier_members", r["message"])
        finally:
            for c in clients:
                c.close()

    def test_late_joiner(self):
        """A member that joins mid-request takes part from the next step: the others wait
        for it, then step with it."""
        ok(self.a.call(cmd="barrier_join"))
        self.a.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 2000000}))
        time.sleep(0.2)
        r = ok(self.b.call(cmd="barrier_join"))
        self.assertEqual((r["members"], r["started"]), (["alpha", "beta"], True))
        s0 = self.d.call(cmd="status")["step"]
        time.sleep(0.3)
        self.assertEqual(self.d.call(cmd="status")["step"], s0)  # alpha waits for beta
        self.assertEqual(ok(self.b.call(cmd="barrier_step", n=3))["step"], s0 + 3)
        time.sleep(0.2)
        self.assertEqual(self.d.call(cmd="status")["step"], s0 + 3)
        self.a.send_raw(harness.msgpack.packb({"cmd": "barrier_leave"}))
        replies = [self.a.recv(), self.a.recv()]
        step_reply = next(x for x in replies if "steps_done" in x)
        self.assertEqual((step_reply["error"], step_reply["steps_done"]), ("interrupted", s0 + 3))
        self.assertIn("left the barrier", step_reply["message"])


class Drops(unittest.TestCase):
    def test_silent_and_closed_members_are_dropped(self):
        d = Daemon(WORLD, prefix="B_")
        tap = harness.Tap(prefix="B_", seconds=30)
        a, b, c = (Client(d.endpoint, n) for n in ("alpha", "beta", "gamma"))
        try:
            for x in (a, b, c):
                ok(x.call(cmd="barrier_join"))
            t0 = time.time()
            # gamma stays silent; beta asks, then closes its connection
            a.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 4}))
            b.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 4}))
            time.sleep(0.2)
            b.close()
            r = ok(a.recv(timeout=5))
            waited = time.time() - t0
            self.assertEqual(r["members"], ["alpha"])
            self.assertGreaterEqual(waited, 1.0)  # commands.barrier_timeout_s
            self.assertLess(waited, 3.0)
            drops = {m["client"]: m for m in tap.messages("EVENTS") if m["command"] == "barrier_drop"}
            for _ in range(50):
                if len(drops) == 2:
                    break
                time.sleep(0.05)
                drops = {m["client"]: m for m in tap.messages("EVENTS")
                         if m["command"] == "barrier_drop"}
            self.assertEqual(drops["beta"]["message"], "its connection closed")
            self.assertIn("silent for 1.", drops["gamma"]["message"])
            self.assertIn("barrier_timeout_s", drops["gamma"]["message"])
            print(f"a silent member dropped after {waited:.2f} s")
        finally:
            a.close()
            c.close()
            tap.stop()
            d.stop()

    def test_silent_members_cannot_hold_it_before_the_quorum_nor_full(self):
        """A member that joined with a quorum no one else gave, and never asks, held the
        others before the first round for ever (the timeout counted only once the barrier
        had started); members that never ask, as many as max_barrier_members, kept every
        other client from stepping (step: bad_state; join: limit_exceeded) for ever. Both
        are held up now, and their silent members dropped after barrier_timeout_s."""
        d = Daemon(WORLD, prefix="B_")
        hostile = Client(d.endpoint, "hostile")
        a, b = Client(d.endpoint, "alpha"), Client(d.endpoint, "beta")
        try:
            self.assertEqual(ok(hostile.call(cmd="barrier_join", quorum=4))["quorum"], 4)
            for x in (a, b):
                ok(x.call(cmd="barrier_join", quorum=2))
            t0 = time.time()
            for x in (a, b):
                x.send_raw(harness.msgpack.packb({"cmd": "barrier_step", "n": 2}))
            r = ok(a.recv(timeout=5))
            waited = time.time() - t0
            self.assertEqual((r["members"], r["step"]), (["alpha", "beta"], 2))
            self.assertGreaterEqual(waited, 1.0)  # commands.barrier_timeout_s
            self.assertLess(waited, 3.0)
            ok(b.recv(timeout=5))
            for x in (a, b):
                ok(x.call(cmd="barrier_leave"))
            silent = [Client(d.endpoint, f"m{i}") for i in range(4)]  # max_barrier_members
            for x in silent:
                ok(x.call(cmd="barrier_join"))
            s0 = d.call(cmd="status")["step"]
            r = a.call(cmd="step", n=1)
            self.assertEqual((r["ok"], r["error"]), (False, "bad_state"))
            r = a.call(cmd="barrier_join")
            self.assertEqual((r["ok"], r["error"]), (False, "limit_exceeded"))
            t0 = time.time()
            while time.time() - t0 < 5 and not a.call(cmd="step", n=1)["ok"]:
                time.sleep(0.1)
            waited = time.time() - t0
            self.assertEqual(d.call(cmd="status")["step"], s0 + 1)
            self.assertEqual(d.call(cmd="status")["barrier_members"], 0)
            self.assertLess(waited, 3.0)
            for x in silent:
                x.close()
            print(f"silent members dropped after {waited:.2f} s of refusals")
        finally:
            for x in (hostile, a, b):
                x.close()
            d.stop()


class RoundTrip(unittest.TestCase):
    def test_round_trip(self):
        """Two members, one step a request, no commands: how long a round takes."""
        d = Daemon(WORLD)
        try:
            rounds = 300
            members = [Client(d.endpoint, n) for n in ("alpha", "beta")]
            for m in members:
                ok(m.call(cmd="barrier_join", quorum=2))
            times = []

            def loop(m):
                for _ in range(rounds):
                    t = time.perf_counter()
                    ok(m.call(cmd="barrier_step", n=1))
                    times.append(time.perf_counter() - t)

            threads = [threading.Thread(target=loop, args=(m,)) for m in members]
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join(60)
            wall = time.perf_counter() - t0
            for m in members:
                m.close()
            times.sort()
            self.assertEqual(d.call(cmd="status")["step"], rounds)
            print(f"barrier round trip, 2 members, n=1, 96 x 96 with 600 particles: "
                  f"{wall / rounds * 1000:.2f} ms a round, median reply "
                  f"{times[len(times) // 2] * 1000:.2f} ms, 99th percentile "
                  f"{times[int(len(times) * 0.99)] * 1000:.2f} ms")
        finally:
            d.stop()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
