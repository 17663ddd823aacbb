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
physarum-snap's --log is attacked the same way, and with hostile lcm-logger logs; so are
the files of physarum-web's page directory (--page), which anyone may ask for.
"""
import json
import os
import struct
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
SNAP = os.path.join(BUILD, "clients", "physarum-snap")
WEB = os.path.join(BUILD, "clients", "web", "physarum-web")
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


LOG_MAGIC = 0xEDA1DA01


def log_event(num, channel, data, data_len=None):
    """One lcm-logger event (big-endian header), its data length as given when data_len."""
    return struct.pack(">IqqII", LOG_MAGIC, num, 0, len(channel),
                       len(data) if data_len is None else data_len) + channel + data


def flux_frame(step, w=8, h=8):
    """A valid physarum.flux_frame_t, encoded by lcm-gen's class (BUILD/msgs/python)."""
    sys.path.insert(0, os.path.join(BUILD, "msgs", "python"))
    from physarum.flux_frame_t import flux_frame_t
    f = flux_frame_t()
    f.utime, f.step, f.kind = 1000 + step, step, 0
    f.crop_x0 = f.crop_y0 = 0
    f.crop_width, f.crop_height, f.downsample, f.width, f.height = w, h, 1, w, h
    f.scale, f.auto_scale, f.size, f.data = 1.0, False, w * h, bytes(range(w * h))
    return f.encode()


class SnapLog(unittest.TestCase):
    """physarum-snap --log: liblcm's reader crashed on a 51-byte log whose event claims
    2^31 - 1 bytes (calloc(datalen + 1) wraps; fread writes to NULL: SIGSEGV), blocked for
    ever on a FIFO and searched /dev/zero for ever. Each hostile log must end within
    QUICK_S, without a signal, with status 3 naming a file that is no log, or 1 (no
    frame) saying what it skipped; valid events around damage are still used."""

    def snap(self, log, *more):
        t = time.monotonic()
        with tempfile.TemporaryDirectory() as out:
            try:
                p = subprocess.run([SNAP, "frame", "--no-overlay", "--log", log, "--out",
                                    os.path.join(out, "x.png"), *more],
                                   capture_output=True, text=True, timeout=10)
            except subprocess.TimeoutExpired:
                self.fail(f"physarum-snap --log {log}: no end within 10 s")
        took = time.monotonic() - t
        self.assertGreaterEqual(p.returncode, 0, f"killed by signal {-p.returncode}: {p.stderr}")
        self.assertLess(took, QUICK_S, p.stderr)
        return p

    def test_files_that_are_no_log(self):
        h = Hostile()
        try:
            for kind in KINDS:
                with self.subTest(kind=kind):
                    path = h.replace("run.lcmlog", kind)
                    p = self.snap(path)
                    self.assertEqual(p.returncode, 3, p.stderr)
                    self.assertIn(path, p.stderr)
                    self.assertIn("not a regular file", p.stderr)
        finally:
            h.close()

    def test_hostile_logs(self):
        chan = b"PHYSARUM_FLUX"
        cases = {
            "huge_length": log_event(0, chan, b"x" * 10, data_len=0x7FFFFFFF),
            "negative_length": log_event(0, chan, b"x" * 10, data_len=0xFFFFFFFF),
            "cut_header": log_event(0, chan, b"")[:14],
            "zero_channel": struct.pack(">IqqII", LOG_MAGIC, 0, 0, 0, 4) + b"abcd",
            "channel_too_long": log_event(0, b"A" * 5000, b""),
        }
        with tempfile.TemporaryDirectory() as d:
            for name, data in cases.items():
                with self.subTest(log=name):
                    path = os.path.join(d, name)
                    with open(path, "wb") as f:
                        f.write(data)
                    p = self.snap(path)
                    self.assertEqual(p.returncode, 1, p.stderr)  # no frame in it
                    self.assertIn("never came", p.stderr)
            # A sparse 2 GiB event: skipped over, not read whole.
            path = os.path.join(d, "sparse")
            with open(path, "wb") as f:
                f.write(log_event(0, chan, b"", data_len=0x7FFFFFF0))
                f.truncate(0x7FFFFFF0 + 64)
            p = self.snap(path)
            self.assertEqual(p.returncode, 1, p.stderr)
            self.assertIn("skipped", p.stderr)

    def test_valid_events_around_damage_are_used(self):
        frame = flux_frame(3)
        chan = b"PHYSARUM_FLUX"
        data = (log_event(0, chan, flux_frame(1))
                + struct.pack(">IqqII", LOG_MAGIC, 1, 0, len(chan), 0xFFFFFFFF) + chan
                + log_event(2, chan + b"\0x", flux_frame(2))  # a NUL inside the channel
                + log_event(3, chan, frame))
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "mixed.lcmlog")
            with open(path, "wb") as f:
                f.write(data)
            p = self.snap(path)
            self.assertEqual(p.returncode, 0, p.stderr)
            self.assertEqual(json.loads(p.stdout)["steps"], [3])
            self.assertIn("2 damaged or oversized events skipped", p.stderr)
            with open(path, "ab") as f:  # a last event cut short: the frames before count
                f.write(log_event(4, chan, flux_frame(4))[:-5])
            p = self.snap(path)
            self.assertEqual(p.returncode, 0, p.stderr)
            self.assertEqual(json.loads(p.stdout)["steps"], [3])
            self.assertIn("ends inside an event", p.stderr)


class WebPage(unittest.TestCase):
    """physarum-web serves its --page directory on the one thread that serves everything:
    a FIFO there (or a link to one or to a device), asked for by anyone, without a token,
    blocked the bridge for ever: no page and no frames for any browser. Each must be
    refused (404) within QUICK_S, and the page served after it."""

    def get(self, port, path):
        import http.client
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=QUICK_S)
        try:
            c.request("GET", path)
            r = c.getresponse()
            return r.status, r.read()
        except OSError as e:  # socket.timeout included
            return None, str(e).encode()
        finally:
            c.close()

    def test_only_regular_files_are_served(self):
        import shutil
        h = Hostile()
        page = os.path.join(h.dir, "page")
        shutil.copytree(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                     "clients", "web", "page"), page)
        port = 8187
        web = subprocess.Popen([WEB, "--page", page, "--listen", f"127.0.0.1:{port}"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            for _ in range(3):  # the serving line, the URL, the Foxglove line
                self.assertTrue(web.stdout.readline(), "physarum-web did not start")
            for kind in KINDS:
                with self.subTest(kind=kind):
                    name = "x.js"
                    p = os.path.join(page, name)
                    if os.path.isdir(p) and not os.path.islink(p):
                        os.rmdir(p)
                    h.dir, saved = page, h.dir
                    try:
                        h.replace(name, kind)
                    finally:
                        h.dir = saved
                    if kind == "dev_zero":
                        os.symlink("/dev/zero", p)
                    t = time.monotonic()
                    status, body = self.get(port, "/" + name)
                    self.assertLess(time.monotonic() - t, QUICK_S)
                    self.assertEqual(status, 404, body)
                    status, body = self.get(port, "/index.html")
                    self.assertEqual(status, 200, body)
        finally:
            web.terminate()
            web.communicate(timeout=10)
            h.close()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
