#!/usr/bin/python3
"""spy_test.py - physarum-spy: lcm-spy with our types and plugins.

Without a display it says so in one line; under Xvfb lcm-spy finds both plugins. Needs no
network: spy runs on memq://. Usage: spy_test.py BUILD_DIR SOURCE_DIR [TestName ...]
"""
import os
import shutil
import signal
import subprocess
import sys
import time
import unittest

BUILD, SOURCE = sys.argv[1:3]
SPY = os.path.join(SOURCE, "clients", "physarum-spy")
ENV = dict(os.environ, PHYSARUM_TYPES_JAR=os.path.join(BUILD, "msgs", "physarum_types.jar"),
           PHYSARUM_SPY_JAR=os.path.join(BUILD, "clients", "physarum_spy.jar"))


class NoDisplay(unittest.TestCase):
    def run_spy(self, display):
        env = dict(ENV)
        env.pop("DISPLAY", None)
        if display is not None:
            env["DISPLAY"] = display
        return subprocess.run([SPY, "-l", "memq://"], env=env, capture_output=True, text=True,
                              timeout=60)

    def check_one_line(self, p, text):
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertEqual(p.stdout, "")
        lines = p.stderr.splitlines()
        self.assertEqual(len(lines), 1, p.stderr)  # one line, no stack trace
        self.assertTrue(lines[0].startswith("physarum-spy: "), p.stderr)
        self.assertIn(text, lines[0])
        self.assertIn("xvfb-run", lines[0])

    def test_display_unset(self):
        self.check_one_line(self.run_spy(None), "no display")

    def test_display_that_cannot_open(self):
        # Checked by the JVM (physarum.spy.Launch), not the script: X display 97 does not exist.
        self.check_one_line(self.run_spy(":97"), "cannot open display :97")


class UnderXvfb(unittest.TestCase):
    def test_finds_both_plugins(self):
        self.assertIsNotNone(shutil.which("xvfb-run"), "xvfb-run missing (.ci/setup installs xvfb)")
        p = subprocess.Popen(["xvfb-run", "-a", SPY, "-l", "memq://"], env=ENV, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        out, deadline = [], time.time() + 60
        try:
            while time.time() < deadline:
                line = p.stdout.readline()
                if not line:
                    break
                out.append(line)
                if "FluxSpyPlugin" in "".join(out) and "BlobsSpyPlugin" in "".join(out):
                    break
        finally:
            os.killpg(p.pid, signal.SIGTERM)  # xvfb-run takes its Xvfb down with it
            p.wait(20)
        text = "".join(out)
        self.assertIn("Found 2 plugins", text)
        self.assertIn("physarum.spy.FluxSpyPlugin", text)
        self.assertIn("physarum.spy.BlobsSpyPlugin", text)
        self.assertNotIn("Exception", text)


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[3:], verbosity=2)
