#!/usr/bin/python3
"""files_test.py - attacks through the files physarumd is given: its config, its CURVE
key files and its arena image, each replaced by something that is not a small regular
file (a FIFO, /dev/zero, a directory, a symlink to them, a file too large), at start-up
and, for the arena, at run time.

Each must be refused quickly (under 2 s; a FIFO used to hang open() for ever) with
io_error or exit status 2 and a message naming the path; a reset that fails leaves the
state as it was while other clients are served. Secret key files others may read, and
public keys given as secret keys, are refused. The real physarumd, inside a private
network namespace (netns_run.sh). Usage:
    files_test.py BUILD_DIR [TestName ...]
"""
import json
import os
import subprocess
import sys
import tempfile
import time
import unittest
import warnings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "integration"))
import zmq  # noqa: E402

import harness  # noqa: E402
from harness import Client, Daemon  # noqa: E402

warnings.simplefilter("ignore", ResourceWarning)

BUILD = sys.argv[1]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
KEYGEN = os.path.join(BUILD, "clients", "physarum-keygen")
harness.setup(PHYSARUMD, os.path.join(BUILD, "tests", "lcm_tap"))

QUICK_S = 2.0  # the most a refusal may take
CONFIG_MAX = 4 << 20  # CFG_MAX_FILE
KEYS_MAX = 1 << 20  # KEYS_MAX_FILE
IMAGE_MAX = 64 << 20  # IMAGE_MAX_FILE

# A 32 x 32 arena: walls round the edge, free inside.
ARENA = "P2\n32 32\n255\n" + "\n".join(
    " ".join("0" if x in (0, 31) or y in (0, 31) else "255" for x in range(32))
    for y in range(32)) + "\n"
WORLD = {"seed": 2, "arena": {"image": "arena.pgm"},
         "setup": [{"cmd": "add_blob", "x": 16, "y": 16, "n": 100}],
         "run": {"mode": "lockstep"}}


def keygen(directory, name):
    base = os.path.join(directory, name)
    p = subprocess.run([KEYGEN, base], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return base


def check_config(path, timeout=10):
    """Runs --check-config; returns (exit status, stderr, seconds)."""
    t = time.monotonic()
    try:
        p = subprocess.run([PHYSARUMD, "--check-config", path], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "(timed out)", time.monotonic() - t
    return p.returncode, p.stderr, time.monotonic() - t


class Hostile:
    """A directory with a valid world (config, arena, CURVE keys), whose files a test then
    replaces by hostile ones."""

    def __init__(self, curve=False):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name
        self.write("arena.pgm", ARENA)
        config = dict(WORLD)
        if curve:
            keygen(self.dir, "server")
            alice = keygen(self.dir, "alice")
            os.rename(alice + ".pub", os.path.join(self.dir, "clients.pub"))
            config["curve"] = {"secret_key_file": "server.key",
                               "allowed_keys_file": "clients.pub"}
        self.config = self.write("config.json", json.dumps(config))

    def path(self, name):
        return os.path.join(self.dir, name)

    def write(self, name, text, mode=0o600):
        with open(self.path(name), "w") as f:
            f.write(text)
        os.chmod(self.path(name), mode)
        return self.path(name)

    def replace(self, name, kind):
        """Puts a hostile `kind` at name; returns the path the message must name."""
        p = self.path(name)
        if os.path.lexists(p):
            os.remove(p)
        if kind == "fifo":
            os.mkfifo(p)
        elif kind == "dev_zero":
            return "/dev/zero"
        elif kind == "symlink_zero":
            os.symlink("/dev/zero", p)
        elif kind == "symlink_fifo":
            os.mkfifo(p + ".fifo")
            os.symlink(p + ".fifo", p)
        elif kind == "directory":
            os.mkdir(p)
        elif kind.startswith("oversize:"):
            with open(p, "w") as f:
                f.truncate(int(kind.split(":")[1]) + 1)  # sparse: costs no disk
        return p

    def close(self):
        self.tmp.cleanup()


KINDS = ["fifo", "symlink_fifo", "dev_zero", "symlink_zero", "directory"]


class AtStartUp(unittest.TestCase):
    """--check-config with each file hostile: exit 2 within QUICK_S, naming the path."""

    def refused(self, h, named, *expect):
        rc, err, took = check_config(h.config)
        self.assertEqual(rc, 2, err)
        self.assertLess(took, QUICK_S, err)
        self.assertIn(named, err)
        for e in expect:
            self.assertIn(e, err)
        return err

    def point(self, h, section, key, value):
        config = json.load(open(h.config))
        config[section][key] = value
        h.write("config.json", json.dumps(config))

    def test_valid_world_is_valid(self):
        h = Hostile(curve=True)
        try:
            rc, err, _ = check_config(h.config)
            self.assertEqual(rc, 0, err)
        finally:
            h.close()

    def test_config(self):
        for kind in KINDS + [f"oversize:{CONFIG_MAX}"]:
            with self.subTest(kind=kind):
                h = Hostile()
                try:
                    h.config = h.replace("config.json", kind)
                    self.refused(h, h.config, "config")
                finally:
                    h.close()

    def test_arena_image(self):
        for kind in KINDS + [f"oversize:{IMAGE_MAX}"]:
            with self.subTest(kind=kind):
                h = Hostile()
                try:
                    named = h.replace("arena.pgm", kind)
                    if kind == "dev_zero":
                        self.point(h, "arena", "image", "/dev/zero")
                    self.refused(h, named, "arena.image", "arena image")
                finally:
                    h.close()

    def test_key_files(self):
        for name, key in [("server.key", "secret_key_file"), ("clients.pub", "allowed_keys_file")]:
            for kind in KINDS + [f"oversize:{KEYS_MAX}"]:
                with self.subTest(file=name, kind=kind):
                    h = Hostile(curve=True)
                    try:
                        named = h.replace(name, kind)
                        if kind == "dev_zero":
                            self.point(h, "curve", key, "/dev/zero")
                        self.refused(h, named, "curve." + key, "key file")
                    finally:
                        h.close()

    def test_secret_key_others_may_read(self):
        h = Hostile(curve=True)
        try:
            os.chmod(h.path("server.key"), 0o644)
            self.refused(h, h.path("server.key"),
                         "mode 0644: the secret key is readable by group/others; chmod 600")
        finally:
            h.close()

    def test_public_key_as_secret(self):
        h = Hostile(curve=True)
        try:
            self.point(h, "curve", "secret_key_file", "server.pub")
            os.chmod(h.path("server.pub"), 0o600)
            self.refused(h, h.path("server.pub"), "holds a public key")
            os.replace(h.path("server.pub"), h.path("server.key"))  # the .pub under .key
            self.point(h, "curve", "secret_key_file", "server.key")
            self.refused(h, h.path("server.key"), "holds a public key", "its comment says so")
        finally:
            h.close()


class AtRunTime(unittest.TestCase):
    """The arena image replaced while the daemon runs: `reset` is refused with io_error
    naming it, at once, while another client is served and the state stays as it was;
    also when it is a valid image of other walls, which a journaled reset would replay on
    (the walls are in the config's hash, so a restart on them is another config)."""

    @classmethod
    def setUpClass(cls):
        cls.d = Daemon(WORLD, files={"arena.pgm": ARENA})
        cls.image = os.path.join(cls.d.tmp.name, "arena.pgm")
        cls.other = Client(cls.d.endpoint, "bystander", zmq.Context())

    @classmethod
    def tearDownClass(cls):
        cls.other.close()
        cls.d.stop()

    def restore(self):
        if os.path.isdir(self.image) and not os.path.islink(self.image):
            os.rmdir(self.image)
        elif os.path.lexists(self.image):
            os.remove(self.image)
        with open(self.image, "w") as f:
            f.write(ARENA)

    def hostile(self, kind):
        if os.path.lexists(self.image):
            os.remove(self.image)
        if kind == "fifo":
            os.mkfifo(self.image)
        elif kind == "symlink_zero":
            os.symlink("/dev/zero", self.image)
        elif kind == "directory":
            os.mkdir(self.image)
        elif kind == "oversize":
            with open(self.image, "w") as f:
                f.truncate(IMAGE_MAX + 1)
        elif kind == "walls":  # a valid image of other walls: a wall row across the middle
            rows = ARENA.split("\n")
            rows[3 + 16] = " ".join(["0"] * 32)
            with open(self.image, "w") as f:
                f.write("\n".join(rows))

    def test_reset_refused_while_others_are_served(self):
        self.assertTrue(self.d.call(cmd="step", n=5)["ok"])
        for kind in ["fifo", "symlink_zero", "directory", "oversize", "gone", "walls"]:
            with self.subTest(kind=kind):
                before = self.d.call(cmd="status", hash=True)
                self.hostile(kind)
                try:
                    t = time.monotonic()
                    self.d.client.send_raw(b"\x82\xa3cmd\xa5reset\xa4seed\x07")
                    # A second client's round trip, while the reset is being handled.
                    st = self.other.call(timeout=QUICK_S, cmd="status", hash=True)
                    r = self.d.client.recv(timeout=QUICK_S)
                    took = time.monotonic() - t
                    self.assertTrue(st["ok"], st)
                    self.assertFalse(r["ok"], r)
                    self.assertEqual(r["error"], "io_error", r)
                    self.assertIn(self.image, r["message"])
                    self.assertLess(took, QUICK_S)
                    after = self.d.call(cmd="status", hash=True)
                    self.assertEqual(before["state_hash"], after["state_hash"])
                    self.assertEqual((before["step"], before["seed"]),
                                     (after["step"], after["seed"]))
                finally:
                    self.restore()
        r = self.d.call(cmd="reset", seed=7)  # a regular image again: reset works
        self.assertTrue(r["ok"], r)
        self.assertEqual(self.d.call(cmd="status")["seed"], 7)


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
