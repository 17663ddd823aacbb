"""conftest.py - what the package's tests share: where the build is, and real daemons.

ctest runs these (tests/CMakeLists.txt, python.*) inside a private network namespace
(tests/integration/netns_run.sh) with PHYSARUM_BUILD and PHYSARUM_SOURCE set and the
package and its generated classes on PYTHONPATH. By hand, from the top of the tree:

    PHYSARUM_BUILD=build PYTHONPATH=clients/python:build/msgs/python \\
        tests/integration/netns_run.sh /usr/bin/python3 -m pytest clients/python/tests
"""
import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.abspath(os.environ.get("PHYSARUM_SOURCE", os.path.join(HERE, "..", "..", "..")))
BUILD = os.path.abspath(os.environ.get("PHYSARUM_BUILD", os.path.join(SOURCE, "build")))
sys.path.insert(0, os.path.join(SOURCE, "tests", "integration"))
import harness  # noqa: E402

PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
TOOLS = {"cmd_table": os.path.join(BUILD, "tests", "daemon", "cmd_table"),
         "lcm_spoof": os.path.join(BUILD, "tests", "adversary", "lcm_spoof"),
         "lcm_verdict": os.path.join(BUILD, "tests", "adversary", "lcm_verdict"),
         "keygen": os.path.join(BUILD, "clients", "physarum-keygen")}
LCM_URL = harness.LCM_URL
# .ci/sanitize runs the suite against an AddressSanitizer build: slower, and its
# allocator aborts instead of returning NULL.
SANITIZED = os.environ.get("PHYSARUM_ADVERSARY_SANITIZED") == "1"
harness.setup(PHYSARUMD)

# A small world that steps fast: 800 oscillating particles on 120 x 120, in lockstep.
SMALL = {"seed": 1, "params": {"oscillatory": True},
         "arena": {"width": 120, "height": 120},
         "setup": [{"cmd": "add_blob", "x": 60, "y": 60, "n": 800}],
         "run": {"mode": "lockstep"},
         "telemetry": {"blobs_every": 10, "status_hz": 20, "frame_hz": 0}}


@pytest.fixture
def daemon():
    """Starts daemons (harness.Daemon) for one test and stops them after it; a daemon that
    does not exit cleanly fails the test."""
    started = []

    def start(config=SMALL, **kw):
        d = harness.Daemon(config, **kw)
        started.append(d)
        return d

    yield start
    for d in started:
        d.stop()


@pytest.fixture(scope="module")
def world():
    """One lockstep daemon of SMALL for a whole module."""
    d = harness.Daemon(SMALL, prefix="W_")
    yield d
    d.stop()
