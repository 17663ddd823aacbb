"""world_test.py - the world's one owner, end to end (issue 19's bugs 1 to 3): queued
lockstep steps against another client's resume and reset, a reset whose setup fails, and
the settings the config and the telemetry command share.

usage: world_test.py BUILD_DIR   (inside tests/integration/netns_run.sh)
"""
import os
import subprocess
import sys
import tempfile
import time
import unittest
import warnings

import harness
from harness import Client, Daemon

warnings.simplefilter("ignore", ResourceWarning)
BUILD = sys.argv[1]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
harness.setup(PHYSARUMD)

# Long step requests: at 96x96 with 800 particles a step takes tens of microseconds, so
# 2,000,000 steps keep a request queued for far longer than the test waits.
LOCKSTEP = {"seed": 5, "arena": {"width": 96, "height": 96},
            "setup": [{"cmd": "add_blob", "x": 48, "y": 48, "n": 800}],
            "run": {"mode": "lockstep"}, "commands": {"max_step": 2000000}}


def pgm(w, h, start):
    """A plain (P2) PGM, all free, with a mid-grey start square when start is true."""
    rows = []
    for y in range(h):
        rows.append(" ".join("128" if start and 20 <= x < 40 and 20 <= y < 40 else "255"
                             for x in range(w)))
    return "P2\n%d %d\n255\n%s\n" % (w, h, "\n".join(rows))


class QueuedSteps(unittest.TestCase):
    def setUp(self):
        self.d = Daemon(LOCKSTEP)
        self.a = Client(self.d.endpoint, "stepper")

    def tearDown(self):
        self.a.close()
        self.d.stop()

    def start_long_step(self):
        self.a.send_raw(harness.msgpack.packb({"cmd": "step", "n": 2000000, "id": 7}))
        deadline = time.time() + 5
        while self.d.call(cmd="status")["queued_steps"] != 1:
            self.assertLess(time.time(), deadline, "the step request was never queued")
            time.sleep(0.02)

    def test_resume_answers_a_queued_step(self):
        self.start_long_step()
        self.assertTrue(self.d.call(cmd="resume")["ok"])
        t0 = time.time()
        r = self.a.recv(timeout=3.0)  # before: no reply until a later pause
        self.assertLess(time.time() - t0, 1.0)
        self.assertFalse(r["ok"])
        self.assertEqual(r["error"], "interrupted")
        self.assertEqual(r["id"], 7)
        self.assertIn("resume", r["message"])
        self.assertGreater(r["steps_done"], 0)
        self.assertLess(r["steps_done"], 2000000)
        st = self.d.call(cmd="status")
        self.assertEqual((st["mode"], st["queued_steps"]), ("running", 0))
        # Paused again, the model stays where it is: no steps left over to run on top.
        step = self.d.call(cmd="pause")["step"]
        time.sleep(0.3)
        self.assertEqual(self.d.call(cmd="status")["step"], step)

    def test_pause_keeps_a_queued_step(self):
        self.start_long_step()
        self.assertTrue(self.d.call(cmd="pause")["ok"])
        time.sleep(0.2)
        self.assertEqual(self.d.call(cmd="status")["queued_steps"], 1)
        with self.assertRaises(TimeoutError):
            self.a.recv(timeout=0.2)

    def test_reset_answers_a_queued_step(self):
        self.start_long_step()
        r = self.d.call(cmd="reset", seed=11)
        self.assertTrue(r["ok"], r)
        got = self.a.recv(timeout=3.0)  # before: stepped the new world on and on
        self.assertEqual(got["error"], "interrupted")
        self.assertIn("reset", got["message"])
        time.sleep(0.2)
        st = self.d.call(cmd="status")
        self.assertEqual((st["step"], st["queued_steps"], st["seed"]), (0, 0, 11))


class FailedReset(unittest.TestCase):
    def test_a_failed_reset_keeps_the_seed_and_names_the_cause(self):
        # The setup places particles in the image's start region. Replace the image by
        # one without a start region: the next reset is refused, naming the image, whose
        # walls are no longer the config's (a journaled reset would replay on others).
        config = {"seed": 3, "arena": {"image": "arena.pgm"},
                  "setup": [{"cmd": "place", "n": 300, "where": "start"}],
                  "run": {"mode": "paused"}}
        d = Daemon(config, files={"arena.pgm": pgm(64, 64, True)})
        try:
            before = d.call(cmd="status", hash=True)
            self.assertEqual(before["seed"], 3)
            with open(os.path.join(d.tmp.name, "arena.pgm"), "w") as f:
                f.write(pgm(64, 64, False))
            r = d.call(cmd="reset", seed=5)
            self.assertFalse(r["ok"])
            self.assertNotEqual(r["error"], "bad_state", r)  # the cause, not "bad_state"
            self.assertIn("arena.pgm has changed", r["message"])
            after = d.call(cmd="status", hash=True)
            self.assertEqual(after["seed"], 3)  # before: 5
            self.assertEqual(after["state_hash"], before["state_hash"])
            self.assertEqual(after["particles"], 300)
        finally:
            d.stop()


class Settings(unittest.TestCase):
    def check_config(self, text):
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            f.write(text)
        try:
            return subprocess.run([PHYSARUMD, "--check-config", f.name],
                                  capture_output=True, text=True, timeout=30)
        finally:
            os.unlink(f.name)

    def test_config_accepts_what_the_command_accepts(self):
        limits = '"commands": {"max_frame_bytes": 16777216}'
        r = self.check_config('{%s, "telemetry": {"frame_max_bytes": 8388608}}' % limits)
        self.assertEqual(r.returncode, 0, r.stderr)  # before: refused (at most 4194304)
        d = Daemon('{%s}' % limits)
        try:
            self.assertTrue(d.call(cmd="telemetry", frame_max_bytes=8388608)["ok"])
            r = d.call(cmd="telemetry", frame_max_bytes=67108865)
            self.assertEqual((r["ok"], r["error"], r["field"]),
                             (False, "out_of_range", "frame_max_bytes"))
        finally:
            d.stop()

    def test_one_bound_for_the_seed(self):
        d = Daemon(LOCKSTEP)
        try:
            r = d.call(cmd="reset", seed=2 ** 53 + 1)  # before: accepted
            self.assertEqual((r["ok"], r["error"], r["field"]), (False, "out_of_range", "seed"))
            self.assertTrue(d.call(cmd="reset", seed=2 ** 53)["ok"])
        finally:
            d.stop()
        with tempfile.NamedTemporaryFile("w", suffix=".json") as f:
            f.write("{}")
            f.flush()
            for seed, code in ((2 ** 53, 0), (2 ** 53 + 1, 2)):
                r = subprocess.run([PHYSARUMD, "--seed", str(seed), "--check-config", f.name],
                                   capture_output=True, text=True, timeout=30)
                self.assertEqual(r.returncode, code, r.stderr)


if __name__ == "__main__":
    unittest.main(argv=sys.argv[:1], verbosity=2)
