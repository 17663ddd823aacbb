#!/usr/bin/python3
"""clients_test.py - physarum-ctl and physarum-steer against the real daemon.

Run inside a private network namespace (netns_run.sh). Usage:
    clients_test.py BUILD_DIR SOURCE_DIR [TestName ...]
"""
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
import unittest
import warnings
import zlib

warnings.simplefilter("ignore", ResourceWarning)

BUILD, SOURCE = sys.argv[1:3]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
CTL = os.path.join(BUILD, "clients", "physarum-ctl")
STEER = os.path.join(BUILD, "clients", "physarum-steer")
_port = [7800]


class Daemon:
    def __init__(self, config, prefix="C_"):
        _port[0] += 1
        self.endpoint = f"tcp://127.0.0.1:{_port[0]}"
        self.tmp = tempfile.TemporaryDirectory()
        if isinstance(config, dict):
            path = os.path.join(self.tmp.name, "c.json")
            with open(path, "w") as f:
                json.dump(config, f)
        else:
            path = config
        self.log = open(os.path.join(self.tmp.name, "log"), "w+")
        self.proc = subprocess.Popen([PHYSARUMD, "--config", path, "--endpoint", self.endpoint,
                                      "--prefix", prefix], stderr=self.log)
        for _ in range(100):
            if self.ctl("status", timeout=0.5)[0] == 0:
                return
        raise RuntimeError("daemon did not start")

    def ctl(self, *args, timeout=10):
        p = subprocess.run([CTL, "--endpoint", self.endpoint, "--timeout", str(timeout)] + list(args),
                           capture_output=True, text=True, timeout=timeout + 20)
        reply = json.loads(p.stdout) if p.stdout.strip() else None
        return p.returncode, reply, p.stderr

    def ok(self, *args):
        rc, reply, err = self.ctl(*args)
        assert rc == 0 and reply["ok"], (args, rc, reply, err)
        return reply

    def steer(self, *args):
        p = subprocess.run([STEER, "--endpoint", self.endpoint, "--quiet"] + list(args),
                           capture_output=True, text=True, timeout=600)
        return p.returncode, json.loads(p.stdout.strip().splitlines()[-1])

    def largest(self):
        return max(self.ok("blobs")["blobs"], key=lambda b: b["count"])

    def stop(self):
        """A daemon must shut down cleanly (under LeakSanitizer: without leaks)."""
        self.proc.send_signal(signal.SIGTERM)
        rc = self.proc.wait(10)
        self.log.seek(0)
        text = self.log.read()
        self.log.close()
        self.tmp.cleanup()
        if rc != 0:
            raise RuntimeError(f"the daemon exited with {rc}: {text[-3000:]}")


OPEN = {"seed": 2, "params": {"oscillatory": True, "pID": 0.05},
        "arena": {"width": 200, "height": 200},
        "setup": [{"cmd": "add_blob", "x": 50, "y": 100, "n": 1500}],
        "run": {"mode": "lockstep"}, "telemetry": {"enabled": False}}


class Ctl(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.d = Daemon(OPEN)

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()

    def test_every_command(self):
        d = self.d
        sid = d.ok("attract", "120", "80", "--radius", "3")["stimulus"]
        lid = d.ok("irradiate", "rect", "0", "0", "60", "200", "--weight", "0.4")["stimulus"]
        d.ok("irradiate", "disc", "30", "30", "5")
        d.ok("irradiate", "polygon", "0", "0", "30", "0", "15", "20", "--expires", "100")
        d.ok("move", str(sid), "100", "90")
        d.ok("change", str(sid), "--value", "20")
        listed = {s["stimulus"]: s for s in d.ok("list")["stimuli"]}
        self.assertEqual((listed[sid]["value"], listed[sid]["geometry"][:2]), (20, [100, 90]))
        d.ok("remove", str(lid))
        self.assertEqual(d.ok("clear")["removed"], 3)
        self.assertEqual(d.ok("add-blob", "160", "160", "40")["added"], 40)
        self.assertGreater(d.ok("remove-particles", "disc", "160", "160", "12")["removed"], 20)
        d.ok("place", "5", "--where", "all")
        d.ok("add-walls", "rect", "0", "0", "10", "10")
        d.ok("clear-walls", "rect", "0", "0", "10", "10")
        d.ok("set", "pID", "0.01")
        self.assertEqual(d.ok("get", "pID")["value"], 0.01)
        d.ok("set", "oscillatory", "true")
        self.assertIs(d.ok("get")["params"]["oscillatory"], True)
        s0 = d.ok("status")["step"]
        r = d.ok("step", "30")
        self.assertEqual(r["step"], s0 + 30)
        self.assertGreaterEqual(len(r["blobs"]), 1)
        self.assertGreaterEqual(len(d.ok("blobs")["blobs"]), 1)
        d.ok("rate", "100")
        self.assertEqual(d.ok("resume")["mode"], "running")
        self.assertEqual(d.ok("pause")["mode"], "paused")
        self.assertEqual(d.ok("lockstep")["mode"], "lockstep")
        self.assertEqual(d.ok("raw", '{"cmd": "get", "name": "SO"}')["value"], 15)
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "f.pgm")
            f = d.ok("frame", "--downsample", "4", "--out", out)
            self.assertEqual((f["width"], f["height"]), (50, 50))
            self.assertNotIn("data", f)  # the pixels went to the file, not the terminal
            data = open(out, "rb").read()
            self.assertTrue(data.startswith(b"P5\n50 50\n255\n"))
            self.assertEqual(len(data), len(b"P5\n50 50\n255\n") + 2500)
            inv = os.path.join(tmp, "i.pgm")
            d.ok("frame", "--downsample", "4", "--scale", "5", "--out", out)
            d.ok("frame", "--downsample", "4", "--scale", "5", "--out", inv, "--invert")
            plain, dark = open(out, "rb").read()[13:], open(inv, "rb").read()[13:]
            self.assertEqual(bytes(255 - v for v in plain), dark)
            rc, reply, err = d.ctl("frame", "--out", os.path.join(tmp, "no", "such", "f.pgm"))
            self.assertEqual(rc, 4, err)  # not 1: the daemon did not refuse anything
            self.assertIn("No such file", err)
        self.assertEqual(d.ok("telemetry", "--frame_hz", "2", "--blobs_every", "5")["frame_hz"], 2)
        self.assertEqual(d.ok("reset", "4")["seed"], 4)

    def test_exit_codes(self):
        rc, reply, err = self.d.ctl("set", "SA", "900")
        self.assertEqual((rc, reply["error"]), (1, "out_of_range"))
        self.assertIn("SA must be in [0, 180]", err)
        rc, reply, err = self.d.ctl("remove", "9999")
        self.assertEqual((rc, reply["error"]), (1, "not_found"))
        rc, reply, err = self.d.ctl("attract", "nan", "3")
        self.assertEqual((rc, reply["field"]), (1, "x"))
        for args in (["explode"], ["attract", "1"], ["irradiate", "hexagon", "1"], ["raw", "[1]"],
                     ["step", "1", "2"]):
            rc, reply, err = self.d.ctl(*args)
            self.assertEqual(rc, 2, args)
            self.assertTrue(err.strip(), args)

    def test_raw_numbers_beyond_2_53(self):
        """raw JSON is read as doubles: 2^53 + 1 would go out as 2^53 and reset the world to
        a seed no one asked for. It is refused before anything is sent."""
        seed = self.d.ok("status")["seed"]
        for body in ('{"cmd": "reset", "seed": 9007199254740993}',
                     '{"cmd": "reset", "seed": 9.007199254740993e15}'):
            rc, reply, err = self.d.ctl("raw", body)
            self.assertEqual(rc, 2, body)
            self.assertIn("is beyond 2^53", err)
            self.assertIn("at character 26", err)
        self.assertEqual(self.d.ok("status")["seed"], seed)

    def test_raw_is_one_json_object_without_nul(self):
        """raw sends what it is given, or nothing: cJSON stops at a value's end and keeps
        \\u0000 inside C strings, so '{"cmd":"status"} {"cmd":"reset"}' went out as the
        status, and {"SO\\u0000x": 9} in a set's params set SO (physarum-web refuses
        both; so does raw now, before anything is sent)."""
        before = self.d.ok("get", "SO")["value"]
        for body, named in (('{"cmd": "status"} {"cmd": "reset"}', "bytes after its end"),
                            ('{"cmd": "status"} xyz', "bytes after its end"),
                            ('{"cmd": "set", "params": {"SO\\u0000x": 9}}', "\\u0000"),
                            ('{"cmd": "get", "name": "SO\\u0000zz"}', "\\u0000")):
            rc, reply, err = self.d.ctl("raw", body)
            self.assertEqual(rc, 2, (body, reply, err))
            self.assertIn(named, err, body)
        self.assertEqual(self.d.ok("get", "SO")["value"], before)
        self.assertEqual(self.d.ok("raw", ' {"cmd": "get", "name": "SO"}\n')["value"], before)

    def test_did_you_mean(self):
        for args, hint in ((["set", "pid", "0.01"], "did you mean 'pID'?"),
                           (["get", "OSCILATORY"], "did you mean 'oscillatory'?"),
                           (["attract", "1", "2", "--radiu", "3"], "did you mean 'radius'?")):
            rc, reply, err = self.d.ctl(*args)
            self.assertEqual((rc, reply["error"]), (1, "unknown_name"), args)
            self.assertIn(hint, err, args)
        rc, reply, err = self.d.ctl("stauts")
        self.assertEqual(rc, 2)
        self.assertIn("did you mean 'status'?", err)

    def test_bad_endpoint_fails_at_once(self):
        for ep in ("127.0.0.1:7700", "localhost:7700"):
            t = time.time()
            p = subprocess.run([CTL, "--endpoint", ep, "status"], capture_output=True, text=True,
                               timeout=20)
            self.assertEqual(p.returncode, 2, p.stderr)
            self.assertIn("bad endpoint", p.stderr)
            self.assertLess(time.time() - t, 3)

    def test_no_daemon(self):
        t = time.time()
        p = subprocess.run([CTL, "--endpoint", "tcp://127.0.0.1:7999", "--timeout", "1", "status"],
                           capture_output=True, text=True, timeout=20)
        self.assertEqual(p.returncode, 3)
        self.assertIn("no reply", p.stderr)
        self.assertLess(time.time() - t, 5)


class Watch(unittest.TestCase):
    def test_watch_shows_blobs_and_status_until_interrupted(self):
        cfg = dict(OPEN, run={"mode": "running", "rate": 300},
                   telemetry={"enabled": True, "blobs_every": 10, "status_hz": 5})
        d = Daemon(cfg)
        try:
            w = subprocess.Popen([CTL, "watch", "--prefix", "C_"], stdout=subprocess.PIPE,
                                 text=True)
            time.sleep(2.5)
            w.send_signal(signal.SIGINT)
            out, _ = w.communicate(timeout=10)
            self.assertEqual(w.returncode, 0)
            self.assertIn("blobs at step", out)
            self.assertRegex(out, r"id 1 +centroid")
            self.assertRegex(out, r"step \d+  \d+ steps/s  running")
            self.assertIn("\033[", out)  # redrawn in place
        finally:
            d.stop()

    def test_watch_says_what_it_waits_for(self):
        w = subprocess.Popen([CTL, "watch", "--prefix", "NOBODY_"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        time.sleep(1.8)
        w.send_signal(signal.SIGINT)
        out, err = w.communicate(timeout=10)
        self.assertEqual((w.returncode, out), (0, ""))
        self.assertIn("waiting for NOBODY_STATUS and NOBODY_BLOBS on udpm://239.255.76.67", err)


    def test_prefix_is_a_name_not_a_pattern(self):
        """A daemon's prefix is any text, but the clients gave it to liblcm as a regex: '('
        did not compile (watch waited for ever) and '.' matched any character, so 'C.1..'
        showed the daemon of prefix 'C(1).'. A prefix no daemon can have is bad usage."""
        cfg = dict(OPEN, run={"mode": "running", "rate": 300},
                   telemetry={"enabled": True, "status_hz": 5})
        d = Daemon(cfg, prefix="C(1).")
        try:
            outs = {}
            for prefix in ("C(1).", "C.1.."):
                w = subprocess.Popen([CTL, "watch", "--prefix", prefix], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
                time.sleep(2)
                w.send_signal(signal.SIGINT)
                outs[prefix], _ = w.communicate(timeout=10)
                self.assertEqual(w.returncode, 0, prefix)
            self.assertRegex(outs["C(1)."], r"step \d+  \d+ steps/s  running")
            self.assertEqual(outs["C.1.."], "")
        finally:
            d.stop()
        for tool, args in ((CTL, ["watch", "--prefix", "P" * 40]),
                           (STEER, ["--goal", "1,1", "--prefix", "P" * 40]),
                           (CTL, ["watch", "--prefix", "P\nQ"])):
            p = subprocess.run([tool] + args, capture_output=True, text=True, timeout=10)
            self.assertEqual(p.returncode, 2, (tool, args, p.stderr))
            self.assertIn("prefix", p.stderr)


class Steer(unittest.TestCase):
    def test_more_waypoints_than_it_holds_are_refused(self):
        """71 waypoints were cut to 64 unsaid, and steer arrived at the 64th: not the goal
        it was given. Bad usage, before anything is sent."""
        points = ":".join(f"{k},1" for k in range(1, 72))
        p = subprocess.run([STEER, "--endpoint", "tcp://127.0.0.1:1", "--waypoints", points],
                           capture_output=True, text=True, timeout=10)
        self.assertEqual(p.returncode, 2, p.stderr)
        self.assertIn("at most 64", p.stderr)

    def test_open_arena_goal_deterministic(self):
        results = []
        for _ in range(2):
            d = Daemon(OPEN)
            try:
                d.ok("step", "300")
                rc, summary = d.steer("--lockstep", "--goal", "150,100", "--tolerance", "8",
                                      "--max-steps", "20000")
                self.assertEqual(rc, 0, summary)
                b = d.largest()  # arrival by the daemon's own descriptors
                self.assertLess(((b["cx"] - 150) ** 2 + (b["cy"] - 100) ** 2) ** 0.5, 8.5, b)
                results.append((summary["steps"], d.ok("status", "--hash", "true")["state_hash"]))
            finally:
                d.stop()
        self.assertEqual(results[0], results[1])

    def test_waypoints(self):
        d = Daemon(OPEN)
        try:
            rc, summary = d.steer("--lockstep", "--waypoints", "120,60:150,140:60,150",
                                  "--strategy", "both", "--tolerance", "10", "--max-steps", "40000")
            self.assertEqual((rc, summary["goal"]), (0, 3), summary)
            b = d.largest()
            self.assertLess(((b["cx"] - 60) ** 2 + (b["cy"] - 150) ** 2) ** 0.5, 10.5, b)
        finally:
            d.stop()

    def test_channel_fig8a(self):
        d = Daemon(os.path.join(SOURCE, "configs", "fig8a_channel.json"))
        try:
            start = d.largest() if d.ok("blobs")["blobs"] else None
            rc, summary = d.steer("--lockstep", "--goal", "230,80", "--tolerance", "10",
                                  "--max-steps", "30000")
            self.assertEqual(rc, 0, summary)
            b = d.largest()
            self.assertGreater(b["cx"], 200)           # beyond the channel (x 120..160)
            self.assertGreater(b["count"], 0.8 * 1800)  # most of the blob came through
        finally:
            d.stop()

    def test_free_running_over_lcm(self):
        cfg = dict(OPEN, run={"mode": "running", "rate": 1000},
                   telemetry={"enabled": True, "blobs_every": 10})
        d = Daemon(cfg)
        try:
            p = subprocess.run([STEER, "--endpoint", d.endpoint, "--prefix", "C_", "--quiet",
                                "--goal", "150,100", "--timeout", "60"],
                               capture_output=True, text=True, timeout=120)
            b = d.largest()
            summary = json.loads(p.stdout.strip().splitlines()[-1])
            self.assertEqual(p.returncode, 0, summary)
            self.assertLessEqual(summary["closest"], 8, summary)  # the default tolerance
            # The daemon's own view: the blob came the 100 cells from x = 50. It runs on
            # while we ask and steer leaves its light on, which pushes the blob on past the
            # goal (under sanitizers for longer): so the slack.
            self.assertGreater(b["cx"], 130, b)
            self.assertLess(((b["cx"] - 150) ** 2 + (b["cy"] - 100) ** 2) ** 0.5, 30, b)
        finally:
            d.stop()

    def test_timeout_and_usage(self):
        d = Daemon(OPEN)
        try:
            # refused before anything is placed: off the 200 x 200 lattice, or no such blob
            for args, why in ((["--goal", "230,80"], "off the daemon's 200 x 200 lattice"),
                              (["--waypoints", "50,50:120,-3"], "waypoint 2 (120, -3) is off"),
                              (["--goal", "100,100", "--blob", "999"], "there is no blob 999")):
                p = subprocess.run([STEER, "--endpoint", d.endpoint, "--lockstep"] + args,
                                   capture_output=True, text=True, timeout=60)
                self.assertEqual(p.returncode, 2, (args, p.stderr))
                self.assertIn(why, p.stderr, args)
            self.assertEqual(d.ok("list")["stimuli"], [])
            rc, summary = d.steer("--lockstep", "--goal", "190,190", "--max-steps", "100")
            self.assertEqual((rc, summary["result"]), (1, "timeout"))
            self.assertGreater(summary["closest"], 8)
        finally:
            d.stop()
        p = subprocess.run([STEER, "--goal", "nowhere"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 2)
        p = subprocess.run([STEER, "--endpoint", "tcp://127.0.0.1:7998", "--goal", "1,1"],
                           capture_output=True, text=True, timeout=120)
        self.assertEqual(p.returncode, 3)


def read_png(path):
    """Decodes an 8-bit RGB PNG with the standard library: (width, height, rows of RGB)."""
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, w = 8, b"", None
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if zlib.crc32(kind + body) != int.from_bytes(data[pos + 8 + n:pos + 12 + n], "big"):
            raise AssertionError("bad CRC in " + kind.decode())
        if kind == b"IHDR":
            w, h = int.from_bytes(body[0:4], "big"), int.from_bytes(body[4:8], "big")
            assert body[8:10] == b"\x08\x02", "expected 8-bit RGB"
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw, stride, rows, prev = zlib.decompress(idat), w * 3, [], bytearray(w * 3)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - 3] if i >= 3 else 0
            b, c = prev[i], prev[i - 3] if i >= 3 else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    return w, h, rows


SNAP = os.path.join(BUILD, "clients", "physarum-snap")


class Snap(unittest.TestCase):
    def snap(self, mode, *args):
        p = subprocess.run([SNAP, mode, "--prefix", "C_", "--timeout", "20"] + list(args),
                           capture_output=True, text=True, timeout=60)
        self.assertEqual(p.returncode, 0, p.stderr)
        return json.loads(p.stdout)

    def test_values_it_cannot_keep_are_refused(self):
        """What physarum-snap could not keep was dropped or changed unsaid: steps past 32
        (a montage of 41 came out as 32 panels, exit 0), points past 64 (the goal drawn was
        not the last given), and --scale 4294967299 cast to int (3). Each is bad usage."""
        many = ",".join(str(k) for k in range(41))
        points = ":".join(f"{k},1" for k in range(1, 71))
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "x.png")
            for args, named in ((["montage", "--steps", many], "at most 32"),
                                (["montage", "--steps", "1", "--steps", many], "at most 32"),
                                (["frame", "--step", "99999999999999999999"], "--step"),
                                (["frame", "--step", "-5"], "--step"),
                                (["trajectory", "--waypoints", points], "at most 64"),
                                (["frame", "--scale", "4294967299"], "--scale"),
                                (["frame", "--scale", ""], "--scale")):
                p = subprocess.run([SNAP] + args + ["--out", out, "--timeout", "0.1"],
                                   capture_output=True, text=True, timeout=10)
                self.assertEqual(p.returncode, 2, (args, p.stderr))
                self.assertIn(named, p.stderr, args)

    def test_frame_montage_trajectory(self):
        cfg = dict(OPEN, telemetry={"enabled": True, "frame_hz": 20, "blobs_every": 10})
        d = Daemon(cfg)
        with tempfile.TemporaryDirectory() as tmp:
            log = os.path.join(tmp, "run.lcmlog")
            logger = subprocess.Popen(["lcm-logger", "-q", "-f", log, "-c", "C_.*"])
            try:
                d.ok("step", "400")
                time.sleep(0.4)  # frames go out at 20 Hz, also while stepping is paused
                plain = os.path.join(tmp, "plain.png")
                info = self.snap("frame", "--no-overlay", "--scale", "2", "--out", plain)
                blob = d.largest()
                d.ok("irradiate", "disc", "30", "100", "12")
                d.ok("attract", "150", "150")
                for _ in range(3):
                    d.ok("step", "200")
                    time.sleep(0.3)
            finally:
                d.stop()
                time.sleep(0.3)
                logger.send_signal(signal.SIGINT)
                logger.wait(10)
            w, h, rows = read_png(plain)
            self.assertEqual((w, h, info["width"]), (400, 400, 400))
            dark = [(x, y, 255 - rows[y][3 * x]) for y in range(h) for x in range(w)
                    if rows[y][3 * x] < 255]
            mass = sum(v for _, _, v in dark)
            self.assertGreater(len(dark), 1000)  # not blank
            cx = sum(x * v for x, _, v in dark) / mass / 2
            cy = sum(y * v for _, y, v in dark) / mass / 2
            # The dark mass lies where the descriptors say the blob is.
            self.assertLess(((cx - blob["cx"]) ** 2 + (cy - blob["cy"]) ** 2) ** 0.5, 6,
                            (cx, cy, blob["cx"], blob["cy"]))
            montage = os.path.join(tmp, "m.png")
            m = self.snap("montage", "--log", log, "--steps", "400,600,800", "--out", montage)
            self.assertEqual(m["frames"], 3)
            mw, mh, mrows = read_png(montage)
            self.assertEqual((mw, mh), (3 * 600 + 2 * 4, 600))
            # Overlays: a translucent light (yellow) and a red attractant are drawn.
            colours = {tuple(r[3 * x:3 * x + 3]) for r in mrows[::7] for x in range(0, mw, 7)}
            self.assertTrue(any(r > 200 and g > 180 and b < g - 40 for r, g, b in colours))
            self.assertTrue(any(r > 150 and g < 60 and b < 60 for r, g, b in colours))
            # A recorded run replayed with lcm-logplayer into a live physarum-snap.
            replayed = os.path.join(tmp, "r.png")
            live = subprocess.Popen([SNAP, "frame", "--prefix", "C_", "--timeout", "20",
                                     "--out", replayed], stdout=subprocess.PIPE, text=True)
            time.sleep(0.5)
            subprocess.run(["lcm-logplayer", "-s", "1", log], capture_output=True, timeout=60)
            self.assertEqual(live.wait(30), 0)
            self.assertEqual(read_png(replayed)[:2], (600, 600))
            # From a log without --step, frame takes the last frame, not the first.
            last = self.snap("frame", "--log", log, "--out", os.path.join(tmp, "l.png"))
            self.assertGreaterEqual(last["steps"][0], 1000)
            # An arena image of another size is not this run's arena.
            pgm = os.path.join(tmp, "small.pgm")
            with open(pgm, "wb") as f:
                f.write(b"P5\n50 50\n255\n" + b"\xff" * 2500)
            p = subprocess.run([SNAP, "frame", "--prefix", "C_", "--log", log, "--arena", pgm, "--out",
                                os.path.join(tmp, "a.png")], capture_output=True, text=True)
            self.assertEqual(p.returncode, 2, p.stderr)
            self.assertIn("--arena is 50 x 50 cells, but the run's lattice is 200 x 200", p.stderr)
            traj = os.path.join(tmp, "t.png")
            t = self.snap("trajectory", "--log", log, "--out", traj)
            self.assertGreater(t["track_points"], 20)
            self.assertEqual(read_png(traj)[:2], (600, 600))

    def test_exact_steps_with_frame_every(self):
        # Frames only at multiples of 300 (frame_hz 0): a montage gets exactly its steps,
        # with overlays, step 0 included although no blobs precede it.
        cfg = dict(OPEN, telemetry={"enabled": True, "frame_hz": 0, "frame_every": 300,
                                    "blobs_every": 10})
        with tempfile.TemporaryDirectory() as tmp:
            log = os.path.join(tmp, "run.lcmlog")
            logger = subprocess.Popen(["lcm-logger", "-q", "-f", log, "-c", "C_.*"])
            time.sleep(0.5)
            d = Daemon(cfg)
            try:
                d.ok("step", "100")
                d.ok("reset", "2")  # back at step 0: its frame is published again
                self.assertEqual(d.ok("telemetry")["frame_every"], 300)
                d.ok("step", "450")  # frames at 300 and 600 fall inside one command
                d.ok("step", "450")
                self.assertEqual(d.ok("telemetry", "--frame_every", "0")["frame_every"], 0)
                d.ok("step", "300")  # no frame at 1200
                time.sleep(0.5)
            finally:
                d.stop()
                time.sleep(0.3)
                logger.send_signal(signal.SIGINT)
                logger.wait(10)
            m = self.snap("montage", "--log", log, "--steps", "0,300,600,900",
                          "--out", os.path.join(tmp, "m.png"))
            self.assertEqual(m["steps"], [0, 300, 600, 900])
            self.assertEqual(m["off"], [0, 0, 0, 0])
            p = subprocess.run([SNAP, "montage", "--prefix", "C_", "--log", log, "--steps",
                                "100,900", "--out", os.path.join(tmp, "o.png")],
                               capture_output=True, text=True, timeout=60)
            self.assertEqual(p.returncode, 0, p.stderr)
            self.assertEqual(json.loads(p.stdout)["off"], [200, 0])
            self.assertIn("panel 1: asked step 100, got 300 (+200 steps)", p.stderr)
            self.assertNotIn("panel 2", p.stderr)
            self.assertIn("--frame_every", p.stderr)

    def record(self, tmp, cfg, steps):
        """A log of a lockstep run: steps is a list of commands, each run in turn."""
        log = os.path.join(tmp, "run.lcmlog")
        logger = subprocess.Popen(["lcm-logger", "-q", "-f", log, "-c", "C_.*"])
        time.sleep(0.5)
        d = Daemon(cfg)
        try:
            for cmd in steps:
                d.ok(*cmd)
                time.sleep(0.2)
        finally:
            d.stop()
            time.sleep(0.3)
            logger.send_signal(signal.SIGINT)
            logger.wait(10)
        return log

    def test_labels_borders_trajectory_markers(self):
        cfg = dict(OPEN, telemetry={"enabled": True, "frame_hz": 0, "frame_every": 100,
                                    "blobs_every": 10})
        with tempfile.TemporaryDirectory() as tmp:
            log = self.record(tmp, cfg, [("irradiate", "disc", "30", "100", "15"),
                                         ("attract", "170", "100", "--radius", "4")] +
                              [("step", "100")] * 8)
            out = lambda name: os.path.join(tmp, name)
            # --label: the two pictures differ only inside the label's white box, at 2
            # units (u = (scale + 1) / 2 pixels) from the corner, 7 units high, as wide as
            # the text (4 units a glyph, less one, plus a unit each side), and the box
            # holds only the white ground and the black text.
            plain = self.snap("frame", "--log", log, "--out", out("p.png"))
            self.snap("frame", "--log", log, "--label", "--out", out("l.png"))
            self.snap("frame", "--log", log, "--label", "time", "--out", out("t.png"))
            u, text = 2, "STEP %d" % plain["steps"][0]
            box = (2 * u, 2 * u, (4 * len(text) - 1) * u + 2 * u, 7 * u)
            _, _, prow = read_png(out("p.png"))
            _, _, lrow = read_png(out("l.png"))
            diff = [(x, y) for y in range(len(prow)) for x in range(len(prow[0]) // 3)
                    if prow[y][3 * x:3 * x + 3] != lrow[y][3 * x:3 * x + 3]]
            self.assertTrue(diff)
            xs, ys = [x for x, _ in diff], [y for _, y in diff]
            self.assertGreaterEqual((min(xs), min(ys)), box[:2])
            self.assertLess(max(xs), box[0] + box[2])
            self.assertLess(max(ys), box[1] + box[3])
            inside = {tuple(lrow[y][3 * x:3 * x + 3]) for y in range(box[1], box[1] + box[3])
                      for x in range(box[0], box[0] + box[2])}
            self.assertEqual(inside, {(255, 255, 255), (0, 0, 0)})
            # The text's first dot: the S's top row is .XX, and starts a unit inside the box.
            self.assertEqual(tuple(lrow[3 * u][12 * u:12 * u + 3]), (0, 0, 0))
            self.assertEqual(tuple(lrow[3 * u][9 * u:9 * u + 3]), (255, 255, 255))
            # With time, the box is longer ("STEP N T 1.2S") and starts where it did.
            _, _, trow = read_png(out("t.png"))
            right = box[0] + box[2]
            self.assertNotEqual(trow[4 * u][3 * (right + 4 * u):3 * (right + 6 * u)],
                                prow[4 * u][3 * (right + 4 * u):3 * (right + 6 * u)])
            # Montage panels in an open arena: a grey 1-pixel frame around each, white
            # gaps between; each panel labelled with its own step.
            m = self.snap("montage", "--log", log, "--steps", "300,600", "--no-overlay",
                          "--scale", "2", "--label", "--out", out("m.png"))
            self.assertEqual(m["steps"], [300, 600])
            mw, mh, mrow = read_png(out("m.png"))
            fw, grey, white = 400, (150, 150, 150), (255, 255, 255)
            px = lambda x, y: tuple(mrow[y][3 * x:3 * x + 3])
            for y in range(0, mh, 9):
                self.assertEqual([px(x, y) for x in (0, fw - 1, fw + 4, mw - 1)], [grey] * 4)
                self.assertEqual([px(x, y) for x in range(fw, fw + 4)], [white] * 4)
            for x in list(range(0, fw, 9)) + list(range(fw + 4, mw, 9)):
                self.assertEqual((px(x, 0), px(x, mh - 1)), (grey, grey))
            # The label of panel 2 is there, at its own corner (u = 1 at scale 2).
            self.assertEqual(px(fw + 4 + 2 + 1 + 1, 2 + 1), (0, 0, 0))
            # Overlays grow with the scale: the blob's cross is u pixels thick and 8u + 1
            # long (u = 1 at scale 2, 3 at scale 5), (16u + 2 - u) * u pixels of blue.
            blue = {}
            for k in (2, 5):
                self.snap("frame", "--log", log, "--scale", str(k), "--out", out("s.png"))
                blue[k] = sum(row[i:i + 3] == b"\x00\x00\xff" for row in read_png(out("s.png"))[2]
                              for i in range(0, len(row), 3))
            self.assertGreater(blue[2], 0)
            self.assertAlmostEqual(blue[5] / blue[2], (16 * 3 + 2 - 3) * 3 / 17, delta=0.5)
            # A trajectory: a green disc at each path's start, an orange square at its end,
            # the goal and waypoints in purple, the path blue at its start and red at its end.
            t = self.snap("trajectory", "--log", log, "--waypoints", "20,20:180,20",
                          "--out", out("tr.png"))
            _, _, trow = read_png(out("tr.png"))
            tp = lambda x, y: tuple(trow[int((y + 0.5) * 3)][3 * int((x + 0.5) * 3):][:3])
            track = max(t["tracks"], key=lambda k: k["end"][2] - k["start"][2])
            (sx, sy, s0), (ex, ey, s1) = track["start"], track["end"]
            self.assertGreater(s1 - s0, 400)
            self.assertGreater(((ex - sx) ** 2 + (ey - sy) ** 2) ** 0.5, 10, track)
            self.assertEqual(tp(sx, sy), (0, 170, 0))
            self.assertEqual(tp(ex, ey), (240, 120, 0))
            self.assertEqual(tp(180, 20), (110, 0, 160))  # the goal's dot
            self.assertEqual(tuple(trow[int(20.5 * 3)][3 * (int(20.5 * 3) + 9):][:3]),
                             (110, 0, 160))  # the waypoint's ring, 5 units out
            path = [(x, y, r, b) for y, row in enumerate(trow) for x in range(len(row) // 3)
                    for r, g, b in [row[3 * x:3 * x + 3]] if g == 0 and 250 <= r + b <= 256]
            near = lambda cx, cy: [(r, b) for x, y, r, b in path
                                   if (x - (cx + 0.5) * 3) ** 2 + (y - (cy + 0.5) * 3) ** 2 < 20 ** 2]
            start, end = near(sx, sy), near(ex, ey)
            self.assertTrue(start and end)
            self.assertGreater(sum(b - r for r, b in start), 0)  # blue near the start
            self.assertGreater(sum(r - b for r, b in end), 0)  # red near the end

    def test_a_thousand_covering_polygons_are_drawn_in_bounded_time(self):
        """Anyone can publish STIMULI: 1,024 light polygons of 64 vertices, each covering
        the frame (what a daemon's max_stimuli allows), tested pixel by pixel took 0.2 s
        each on the 600 x 600 picture of a 200 x 200 frame (64 took 13.8 s); filled from
        their edges' crossings, the 1,024 take about 3 s (and draw the same pixels)."""
        sys.path[:0] = [os.path.join(SOURCE, "clients", "python"), os.path.join(BUILD, "msgs", "python")]
        import physarum
        import math
        items = []
        for i in range(1024):
            st = physarum.stimulus_t()
            st.id, st.kind, st.shape, st.owner = i + 1, "light", "polygon", "x"
            st.x = st.y = st.w = st.h = st.r = st.value = st.covered = 0.0
            st.capacity = st.remaining = 0.0
            st.is_covered, st.weight, st.placed, st.expires = False, 0.5, 0, 0
            st.nverts = 64
            st.vx = [100 + 400 * math.cos(2 * math.pi * k / 64) for k in range(64)]
            st.vy = [100 + 400 * math.sin(2 * math.pi * k / 64) for k in range(64)]
            items.append(st)
        stim = physarum.stimuli_t()
        stim.utime, stim.step, stim.count, stim.items = 1, 10, len(items), items
        f = physarum.flux_frame_t()
        f.utime, f.step, f.kind, f.crop_x0, f.crop_y0 = 2, 10, 0, 0, 0
        f.crop_width = f.crop_height = f.width = f.height = 200
        f.downsample, f.scale, f.auto_scale, f.size = 1, 1.0, True, 40000
        f.data = bytes(40000)
        b = physarum.blobs_t()
        b.utime, b.step, b.particles, b.strays, b.nblobs, b.blobs = 3, 10, 0, 0, 0, []
        with tempfile.TemporaryDirectory() as tmp:
            log = os.path.join(tmp, "stimuli.log")
            with open(log, "wb") as out:  # the LCM log format: a header, channel, data
                for n, (ch, data) in enumerate((("C_STIMULI", stim.encode()),
                                                ("C_BLOBS", b.encode()), ("C_FLUX", f.encode()))):
                    out.write(struct.pack(">IqqII", 0xEDA1DA01, n, n + 1, len(ch), len(data)))
                    out.write(ch.encode() + data)
            t = time.monotonic()
            self.snap("frame", "--log", log, "--out", os.path.join(tmp, "s.png"))
            took = time.monotonic() - t
            print(f"1,024 covering polygons drawn in {took:.1f} s")
            self.assertLess(took, 30)
            w, h, rows = read_png(os.path.join(tmp, "s.png"))
            self.assertEqual((w, h), (600, 600))
            self.assertNotEqual(bytes(rows[300][900:903]), bytes(3))  # drawn over black

    def test_bad_usage_and_missing_frames(self):
        p = subprocess.run([SNAP, "sideways"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 2)
        p = subprocess.run([SNAP, "frame", "--out", "/tmp/x.png", "--log", "/nonexistent"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 3)
        p = subprocess.run([SNAP, "frame", "--out", "/tmp/x.png", "--prefix", "NOBODY_",
                            "--timeout", "2.5"], capture_output=True, text=True, timeout=30)
        self.assertEqual(p.returncode, 1)
        self.assertIn("waiting for NOBODY_FLUX on udpm://", p.stderr)
        for out in ("/tmp/x.jpg", "/tmp/x", "/tmp/png"):
            p = subprocess.run([SNAP, "frame", "--out", out], capture_output=True, text=True)
            self.assertEqual(p.returncode, 2, out)
            self.assertIn("writes PNG only", p.stderr)


class ForgottenValues(unittest.TestCase):
    def test_an_option_is_not_the_value_of_the_one_before(self):
        """`--endpoint --timeout 5`: the next option was taken for the forgotten value
        (an endpoint named '--timeout', a PNG named '--scale'). Bad usage, naming both."""
        web = os.path.join(BUILD, "clients", "web", "physarum-web")
        for tool, args, taken in ((CTL, ["--endpoint", "--timeout", "5", "status"], "--timeout"),
                                  (STEER, ["--goal", "--lockstep"], "--lockstep"),
                                  (SNAP, ["frame", "--out", "--scale", "2"], "--scale"),
                                  (web, ["--listen", "--read-only"], "--read-only"),
                                  (PHYSARUMD, ["--seed", "--no-telemetry"], "--no-telemetry")):
            p = subprocess.run([tool] + args, capture_output=True, text=True, timeout=10)
            self.assertEqual(p.returncode, 2, (tool, args, p.stderr))
            self.assertIn("needs a value, not the", p.stderr)
            self.assertIn("'%s'" % taken, p.stderr)


class SpyTypes(unittest.TestCase):
    """The Java classes of the lcm-spy jar decode messages recorded from a live daemon."""

    def test_decode_recorded_run(self):
        jar = os.path.join(BUILD, "msgs", "physarum_types.jar")
        classes = os.path.join(BUILD, "clients", "java")
        if not os.path.exists(os.path.join(classes, "DecodeLog.class")):
            self.skipTest("no JDK at build time")
        cfg = dict(OPEN, run={"mode": "running", "rate": 500},
                   telemetry={"enabled": True, "frame_hz": 10})
        with tempfile.TemporaryDirectory() as tmp:
            log = os.path.join(tmp, "run.lcmlog")
            logger = subprocess.Popen(["lcm-logger", "-q", "-f", log, "-c", "C_.*"])
            time.sleep(0.5)
            d = Daemon(cfg)
            d.ok("attract", "100", "100")
            d.ok("irradiate", "disc", "40", "100", "10")
            time.sleep(2.5)
            d.stop()
            time.sleep(0.3)
            logger.send_signal(signal.SIGINT)
            logger.wait(10)
            p = subprocess.run(["java", "-cp", f"/usr/share/java/lcm.jar:{jar}:{classes}",
                                "DecodeLog", log, "C_"], capture_output=True, text=True,
                               timeout=60)
            # The lcm-spy plugins draw the recorded frame and blobs as they are.
            spy = os.path.join(BUILD, "clients", "physarum_spy.jar")
            r = subprocess.run(["java", "-Djava.awt.headless=true", "-cp",
                                f"/usr/share/java/lcm.jar:{jar}:{spy}:{classes}", "SpyRenderTest",
                                log, "C_"], capture_output=True, text=True, timeout=60)
        self.assertEqual(p.returncode, 0, p.stdout + p.stderr)
        counts = json.loads(p.stdout)
        for channel in ("FLUX", "BLOBS", "STIMULI", "STATUS", "EVENTS"):
            self.assertGreater(counts.get(channel, 0), 0, counts)
        self.assertEqual(counts["failures"], 0)
        self.assertGreater(counts["last_status_step"], 100)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)  # SpyRenderTest.recorded
        self.assertIn("darkest pixel", r.stdout)


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[3:], verbosity=2)
