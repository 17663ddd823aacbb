#!/usr/bin/python3
"""daemon_test.py - the real physarumd over real ZeroMQ and real LCM udpm.

Run inside a private network namespace (netns_run.sh): the daemons bind loopback only
and LCM multicasts on the namespace's loopback. Usage:
    daemon_test.py PHYSARUMD LCM_TAP SOURCE_DIR [TestName ...]
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import unittest

import warnings

import msgpack
import zmq

import harness
from harness import LCM_URL, Client, Daemon, Tap, next_endpoint

warnings.simplefilter("ignore", ResourceWarning)

PHYSARUMD, LCM_TAP, SOURCE = sys.argv[1:4]
harness.setup(PHYSARUMD, LCM_TAP)
LOCKSTEP = {
    "seed": 3,
    "params": {"oscillatory": True, "pID": 0.02},
    "arena": {"width": 128, "height": 128},
    "setup": [{"cmd": "add_blob", "x": 64, "y": 64, "n": 1500}],
    "run": {"mode": "lockstep"},
    "telemetry": {"blobs_every": 5, "frame_hz": 20},
}


class Commands(unittest.TestCase):
    """Every command, its reply, and its effect as seen in the telemetry."""

    @classmethod
    def setUpClass(cls):
        cls.tap = Tap()
        cls.d = Daemon(LOCKSTEP)

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()
        cls.tap.stop()

    def ok(self, **req):
        r = self.d.call(**req)
        self.assertTrue(r["ok"], r)
        return r

    def test_stimuli_commands(self):
        mark = self.tap.mark()
        a = self.ok(cmd="attract", x=100, y=64, radius=3, value=12, id=7)
        self.assertEqual(a["id"], 7)
        sid = a["stimulus"]
        m = self.tap.wait_for("STIMULI", lambda m: any(i["id"] == sid for i in m["items"]),
                              since=mark)
        item = next(i for i in m["items"] if i["id"] == sid)
        self.assertEqual((item["kind"], item["shape"], item["x"], item["owner"]),
                         ("attract", "disc", 100, "tester"))
        self.ok(cmd="move", stimulus=sid, x=90, y=60)
        self.tap.wait_for("STIMULI", lambda m: any(i["id"] == sid and i["x"] == 90 for i in m["items"]))
        self.ok(cmd="change", stimulus=sid, value=20)
        self.tap.wait_for("STIMULI", lambda m: any(i["id"] == sid and i["value"] == 20 for i in m["items"]))
        lid = self.ok(cmd="irradiate", shape="polygon", points=[[0, 0], [40, 0], [20, 30]],
                      weight=0.3)["stimulus"]
        listed = self.ok(cmd="list")["stimuli"]
        self.assertIn(lid, [s["stimulus"] for s in listed])
        self.ok(cmd="remove", stimulus=lid)
        self.tap.wait_for("STIMULI", lambda m: lid not in [i["id"] for i in m["items"]])
        self.ok(cmd="irradiate", shape="disc", x=10, y=10, r=5)
        self.assertGreaterEqual(self.ok(cmd="clear")["removed"], 2)
        self.assertEqual(self.ok(cmd="list")["stimuli"], [])
        ev = self.tap.wait_for("EVENTS", lambda m: m["command"] == "attract")
        self.assertEqual((ev["client"], ev["result"]), ("tester", "ok"))
        self.assertIn('"radius":3', ev["args"])

    def test_population_commands(self):
        n0 = self.ok(cmd="status")["particles"]
        self.assertEqual(self.ok(cmd="add_blob", x=20, y=20, n=100)["particles"], n0 + 100)
        removed = self.ok(cmd="remove_particles", shape="disc", x=20, y=20, r=15)["removed"]
        self.assertGreater(removed, 50)
        self.ok(cmd="place", n=10, where="shape", shape="rect", x=110, y=110, w=10, h=10)
        walls = self.ok(cmd="add_walls", shape="rect", x=105, y=105, w=20, h=20)
        self.assertGreaterEqual(walls["removed"], 10)
        self.ok(cmd="clear_walls", shape="rect", x=105, y=105, w=20, h=20)
        self.ok(cmd="step", n=1)
        particles = self.ok(cmd="status")["particles"]
        self.tap.wait_for("STATUS", lambda m: m["particles"] == particles)

    def test_parameters(self):
        self.ok(cmd="set", name="pID", value=0.03)
        self.assertEqual(self.ok(cmd="get", name="pID")["value"], 0.03)
        self.ok(cmd="set", params={"SO": 9, "oscillatory": False})
        p = self.ok(cmd="get")["params"]
        self.assertEqual((p["SO"], p["oscillatory"]), (9, False))
        self.ok(cmd="set", params={"SO": 15, "oscillatory": True, "pID": 0.02})
        r = self.d.call(cmd="set", params={"SO": 20, "SA": 999})
        self.assertEqual((r["ok"], r["error"], r["field"]), (False, "out_of_range", "SA"))
        self.assertEqual(self.ok(cmd="get", name="SO")["value"], 15)  # nothing applied

    def test_run_control_and_queries(self):
        s0 = self.ok(cmd="status")["step"]
        r = self.ok(cmd="step", n=25, id="s")
        self.assertEqual((r["step"], r["id"]), (s0 + 25, "s"))
        self.assertGreaterEqual(len(r["blobs"]), 1)
        self.assertEqual(r["blobs_step"], s0 + 25)
        b = self.ok(cmd="blobs")
        self.assertEqual(b["blobs"], r["blobs"])
        f = self.ok(cmd="frame", downsample=2)
        self.assertEqual((f["width"], f["height"], len(f["data"])), (64, 64, 64 * 64))
        self.assertGreater(sum(f["data"]), 0)
        occ = self.ok(cmd="frame", kind="occupancy", x0=32, y0=32, w=64, h=64)
        self.assertEqual(len(occ["data"]), 64 * 64)
        frame = self.tap.wait_for("FLUX", lambda m: m["step"] >= s0 + 25)
        self.assertEqual((frame["width"], frame["height"]), (128, 128))
        self.assertGreater(frame["nonzero"], 100)
        self.assertEqual(self.ok(cmd="resume")["mode"], "running")
        self.tap.wait_for("STATUS", lambda m: m["mode"] == "running")
        r = self.d.call(cmd="step", n=5)
        self.assertEqual((r["ok"], r["error"]), (False, "bad_state"))
        self.ok(cmd="rate", steps_per_s=200)
        time.sleep(0.6)
        st = self.tap.wait_for("STATUS", lambda m: m["mode"] == "running" and m["steps_per_s"] > 0,
                               timeout=3)
        self.assertLess(abs(st["steps_per_s"] - 200), 60, st)
        self.assertEqual(self.ok(cmd="lockstep")["mode"], "lockstep")
        self.tap.wait_for("STATUS", lambda m: m["mode"] == "lockstep")
        blobs = self.tap.wait_for("BLOBS")
        self.assertGreaterEqual(len(blobs["blobs"]), 1)

    def test_reset(self):
        self.ok(cmd="attract", x=10, y=10)
        r = self.ok(cmd="reset", seed=11)
        self.assertEqual(r["seed"], 11)
        st = self.ok(cmd="status")
        self.assertEqual((st["step"], st["seed"], st["stimuli"], st["particles"]), (0, 11, 0, 1500))


def scripted_lockstep_run(seed, run=None):
    d = Daemon(dict(LOCKSTEP, seed=seed, run=dict(LOCKSTEP["run"], **(run or {}))))
    try:
        out = []
        for i, req in enumerate([
                dict(cmd="step", n=50),
                dict(cmd="attract", x=100, y=64, radius=2),
                dict(cmd="step", n=40),
                dict(cmd="irradiate", shape="rect", x=0, y=0, w=50, h=128, weight=0.4),
                dict(cmd="set", name="pID", value=0.01),
                dict(cmd="step", n=60)]):
            r = d.call(**req)
            assert r["ok"], r
            if req["cmd"] == "step":
                out.append((r["step"], r["state_hash"], r["blobs"]))
        return out
    finally:
        d.stop()


class Lockstep(unittest.TestCase):
    def test_same_seed_same_hashes_and_descriptors(self):
        a, b = scripted_lockstep_run(5), scripted_lockstep_run(5)
        self.assertEqual(a, b)
        c = scripted_lockstep_run(6)
        self.assertNotEqual(a[-1][1], c[-1][1])


class Threads(unittest.TestCase):
    """run.threads changes only the speed: the same seed and commands on 1, 2 or 4 threads
    give the same state hashes and blob descriptors, under either scheduler. split_cells 0
    puts the threads to work on every step (by default the step uses them where its own
    timings find them faster)."""

    def test_same_run_on_any_thread_count(self):
        for sched in ("serial", "strips"):
            runs = [scripted_lockstep_run(5, {"scheduler": sched, "threads": t, "split_cells": 0})
                    for t in (1, 2, 4)]
            self.assertEqual(runs[0], runs[1], sched)
            self.assertEqual(runs[0], runs[2], sched)
            self.assertEqual(runs[0], scripted_lockstep_run(5, {"scheduler": sched, "threads": 2}))
            if sched == "serial":  # the default scheduler is the serial one
                self.assertEqual(runs[0], scripted_lockstep_run(5))
            else:
                serial = scripted_lockstep_run(5, {"scheduler": "serial"})
                self.assertNotEqual(runs[0][-1][1], serial[-1][1])

    def test_log_says_what_steps(self):
        """By default the step times itself on one thread and on the pool and takes the
        faster (tune.h); split_cells fixes the choice instead. The startup log says which,
        and status what the last step used and what the timings were."""
        auto = "stepping on 1 or 2 threads, whichever the step measures faster"
        for run, text in (({"threads": 2}, auto),
                          ({"threads": 2, "split_cells": "auto"}, auto),
                          ({"threads": 2, "split_cells": 0}, "stepping on 2 threads, serial"),
                          ({"threads": 2, "scheduler": "strips", "split_cells": 16385},
                           "stepping on 1 thread, strips scheduler (a pool of 2 threads is "
                           "kept, for lattices of 16385 cells"),
                          ({"threads": 1}, "stepping on 1 thread, serial scheduler\n")):
            d = Daemon(dict(LOCKSTEP, seed=1, run=dict(LOCKSTEP["run"], **run)))
            try:
                # A measurement is 54 steps, after the steps of the millisecond that
                # follows a request (they run alone: tune.h TUNE_QUIET_NS).
                self.assertTrue(d.call(cmd="step", n=400)["ok"])
                st = d.call(cmd="status")
                self.assertIn(text, d.log_text(), run)
                self.assertEqual(st["threads"], run["threads"], run)
                timed = run["threads"] == 2 and run.get("split_cells", "auto") == "auto"
                self.assertEqual(st["step_ns_1_thread"] > 0, timed, (run, st))
                self.assertEqual(st["step_ns_threads"] > 0, timed, (run, st))
                self.assertIn(st["step_threads"], (1, 2) if timed else
                              (2 if run.get("split_cells") == 0 else 1,), (run, st))
            finally:
                d.stop()

    def test_bad_threads_and_scheduler(self):
        check = Config.check
        for text, key in (('{"run": {"threads": 1.5}}', "run.threads"),
                          ('{"run": {"threads": -1}}', "run.threads"),
                          ('{"run": {"threads": 65}}', "run.threads"),
                          ('{"run": {"threads": "two"}}', "run.threads"),
                          ('{"run": {"scheduler": "parallel"}}', "run.scheduler"),
                          ('{"run": {"scheduler": 1}}', "run.scheduler"),
                          ('{"run": {"split_cells": -1}}', "run.split_cells"),
                          ('{"run": {"split_cells": 2.5}}', "run.split_cells"),
                          ('{"run": {"split_cells": 1e13}}', "run.split_cells"),
                          ('{"run": {"split_cells": "all"}}', "run.split_cells"),
                          ('{"run": {"split_cells": "Auto"}}', "run.split_cells"),
                          ('{"run": {"split_cells": true}}', "run.split_cells"),
                          ('{"run": {"analysis_thread": "sometimes"}}', "run.analysis_thread"),
                          ('{"run": {"analysis_thread": "Auto"}}', "run.analysis_thread"),
                          ('{"run": {"analysis_thread": true}}', "run.analysis_thread")):
            check(self, text, key)
        for args in (["--threads", "abc"], ["--threads", "65"], ["--threads", "1.5"],
                     ["--threads"], ["--scheduler", "fast"]):
            p = subprocess.run([PHYSARUMD] + args, capture_output=True, text=True)
            self.assertEqual(p.returncode, 2, args)
            self.assertIn(args[0], p.stderr)


class ManyClients(unittest.TestCase):
    def test_sixteen_clients_each_get_their_replies(self):
        d = Daemon(dict(LOCKSTEP, run={"mode": "running", "rate": 0}))
        errors = []

        def worker(k):
            c = Client(d.endpoint, f"w{k}", zmq.Context())
            try:
                for i in range(60):
                    if i % 3 == 0:
                        r = c.call(cmd="attract", x=10 + k, y=10 + i, id=[k, i])
                        ok = r["ok"] and r["id"] == [k, i]
                    elif i % 3 == 1:
                        r = c.call(cmd="status", id=[k, i])
                        ok = r["ok"] and r["id"] == [k, i]
                    else:
                        r = c.call(cmd="attract", x=float("inf"), y=1, id=[k, i])
                        ok = (not r["ok"]) and r["id"] == [k, i] and r["field"] == "x"
                    if not ok:
                        errors.append((k, i, r))
            except Exception as e:  # noqa: BLE001 - any failure fails the test
                errors.append((k, repr(e)))
            finally:
                c.close()

        threads = [threading.Thread(target=worker, args=(k,)) for k in range(16)]
        [t.start() for t in threads]
        [t.join(60) for t in threads]
        st = d.call(cmd="status")
        d.stop()
        self.assertEqual(errors, [])
        self.assertEqual(st["stimuli"], 16 * 20)
        self.assertGreaterEqual(st["commands_rejected"], 16 * 20)


class FlatOut(unittest.TestCase):
    """A lone controller while the model runs flat out. Between its requests the loop
    steps without polling its sockets (a thread watches them: server/daemon/wake.h), and
    each request must still be seen at the next step, not at the next periodic poll
    (10 ms later, srv.c REAL_POLL_S): a lost wake-up shows as a median near 5 ms."""

    def test_lone_requests_answered_at_once(self):
        d = Daemon(dict(LOCKSTEP, run={"mode": "running", "rate": 0}))
        try:
            first = d.call(cmd="status")["step"]
            rtts = []
            for i in range(200):
                # Past the 1 ms of quiet after which the watcher is armed, and past the
                # periodic poll that follows the reply: only the watcher can see it in time.
                time.sleep(0.012)
                t = time.perf_counter()
                r = d.call(cmd="status", id=i)
                rtts.append((time.perf_counter() - t) * 1000)
                self.assertEqual(r["id"], i)
            last = r["step"]
        finally:
            d.stop()
        rtts.sort()
        median, p90 = rtts[100], rtts[180]
        self.assertGreater(last - first, 1000, "the model did not run flat out")
        self.assertLess(median, 2.5, f"round trips (ms): median {median:.2f}, p90 {p90:.2f}")
        self.assertLess(p90, 5.0, f"round trips (ms): median {median:.2f}, p90 {p90:.2f}")


BAD_INPUT = dict(LOCKSTEP, commands={"max_message_bytes": 4096})


def observable(d):
    """What a client can see of a daemon's state, but the counters and connections."""
    st = d.call(cmd="status", hash=True)
    seen = {k: st[k] for k in ("state_hash", "step", "mode", "rate", "seed", "particles",
                               "stimuli", "queued_steps")}
    seen["list"] = d.call(cmd="list")["stimuli"]
    seen["params"] = d.call(cmd="get")["params"]
    seen["telemetry"] = {k: v for k, v in d.call(cmd="telemetry").items()
                         if k not in ("step", "instance")}
    return seen


class BadInput(unittest.TestCase):
    """Each class of bad input gets an error reply, changes nothing, and the daemon goes
    on serving. The tests share one daemon, and each must leave it as it found it
    (checked after every test), so that none depends on another or on their order; the
    one that changes the state (vanished clients pause it and queue steps) has its own."""

    @classmethod
    def setUpClass(cls):
        cls.d = Daemon(BAD_INPUT)

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()

    def setUp(self):
        self.seen = observable(self.d)

    def tearDown(self):
        self.assertEqual(observable(self.d), self.seen, "the test changed the shared daemon")

    def raw(self, data):
        self.d.client.send_raw(data)
        return self.d.client.recv()

    def refused(self, code, field=None, **req):
        before = self.d.call(cmd="status", hash=True)
        r = self.d.call(**req)
        self.assertFalse(r["ok"], r)
        self.assertEqual(r["error"], code, r)
        if field is not None:
            self.assertEqual(r["field"], field, r)
        after = self.d.call(cmd="status", hash=True)
        self.assertEqual(before["state_hash"], after["state_hash"])
        return r

    def test_not_msgpack_and_trailing_bytes(self):
        self.assertEqual(self.raw(b"\xc1\xc1")["error"], "bad_format")
        self.assertEqual(self.raw(msgpack.packb({"cmd": "status"}) + b"\x00")["error"], "bad_format")
        self.assertEqual(self.raw(b"\x85")["error"], "bad_format")  # truncated map
        self.assertEqual(self.raw(b"")["error"], "bad_format")
        # Containers that claim more elements than the message holds (found by
        # fuzz_command: msgpack-c would allocate the claimed size first).
        for claim in (b"\xdf\x7f\xff\xff\xff", b"\xdd\xff\xff\xff\xff\xc0",
                      b"\x81\xa3cmd\xdb\xff\xff\xff\xf0abc"):
            self.assertEqual(self.raw(claim)["error"], "bad_format")

    def test_not_a_map_and_envelope_errors(self):
        self.assertEqual(self.raw(msgpack.packb([1, 2, 3]))["error"], "bad_format")
        self.assertEqual(self.raw(msgpack.packb({1: 2}))["error"], "bad_format")
        dup = b"\x82\xa3cmd\xa6status\xa3cmd\xa6status"
        self.assertEqual(self.raw(dup)["error"], "bad_format")
        self.refused("missing_field", "cmd", x=1)
        self.refused("unknown_name", "cmd", cmd="explode")
        self.refused("unknown_name", "radios", cmd="attract", x=1, y=1, radios=3)

    def test_missing_and_ill_typed_fields(self):
        self.refused("missing_field", "y", cmd="attract", x=10)
        self.refused("wrong_type", "x", cmd="attract", x="ten", y=10)
        self.refused("wrong_type", "n", cmd="step", n=2.5)
        self.refused("wrong_type", "value", cmd="set", name="oscillatory", value="yes")
        self.refused("wrong_type", "points", cmd="irradiate", shape="polygon", points=[[1], [2], [3]])

    def test_string_fields_say_what_is_wrong(self):
        # a string field refused names the fault: its type, its length or a NUL byte
        self.refused("wrong_type", "name", cmd="save", name=7)
        self.refused("out_of_range", "name", cmd="save", name="n" * 600)
        r = self.d.call(cmd="save", name="a\x00b")
        self.assertEqual((r["error"], r["field"]), ("invalid_argument", "name"), r)
        self.assertIn("NUL byte (at byte 1)", r["message"], r)
        self.refused("invalid_argument", "name", cmd="get", name="SA\x00x")
        self.refused("invalid_argument", "params", cmd="set", params={"S\x00A": 40})
        self.refused("out_of_range", "params", cmd="set", params={"S" * 40: 40})

    def test_nan_infinity_coordinates_sizes_counts(self):
        self.refused("out_of_range", "x", cmd="attract", x=float("nan"), y=1)
        self.refused("out_of_range", "y", cmd="attract", x=1, y=float("-inf"))
        self.refused("out_of_range", cmd="attract", x=5000, y=1)
        self.refused("out_of_range", cmd="add_blob", x=-3, y=10, n=5)
        self.refused("out_of_range", "r", cmd="irradiate", shape="disc", x=5, y=5, r=-2)
        self.refused("out_of_range", cmd="irradiate", shape="rect", x=5, y=5, w=0, h=3)
        self.refused("out_of_range", cmd="irradiate", x=5, y=5, w=3, h=3, weight=1.5)
        self.refused("out_of_range", "n", cmd="add_blob", x=5, y=5, n=10**12)
        self.refused("limit_exceeded", "n", cmd="add_blob", x=5, y=5, n=5_000_000)
        self.refused("no_space", cmd="add_blob", x=5, y=5, n=100000)
        self.refused("limit_exceeded", "n", cmd="step", n=10**9)  # above commands.max_step
        self.refused("out_of_range", "n", cmd="step", n=-1)
        self.refused("not_found", "stimulus", cmd="remove", stimulus=424242)

    def test_oversized_message(self):
        r = self.raw(msgpack.packb({"cmd": "status", "pad": "x" * 6000}))
        self.assertEqual(r["error"], "limit_exceeded")
        # Far beyond the hard cap, ZeroMQ drops the connection; the daemon goes on.
        big = Client(self.d.endpoint, "big", zmq.Context())
        big.send_raw(b"\x00" * (1 << 20))
        time.sleep(0.3)
        big.close()
        self.assertTrue(self.d.call(cmd="status")["ok"])

    def test_str_and_bin_both_accepted(self):
        req = msgpack.packb({b"cmd": b"get", b"name": b"pID"}, use_bin_type=True)
        r = self.raw(req)
        self.assertTrue(r["ok"], r)
        self.assertEqual(r["name"], "pID")

    def test_vanished_clients(self):
        d = Daemon(BAD_INPUT)  # its own: these clients pause it and queue steps
        try:
            clients = [Client(d.endpoint, None, zmq.Context()) for _ in range(5)]
            for c in clients:
                c.call(cmd="pause")
                c.send_raw(msgpack.packb({"cmd": "step", "n": 2000}))  # 10 s each at 200/s
            deadline = time.time() + 5
            while d.call(cmd="status")["queued_steps"] < 5:  # all taken, and waiting
                self.assertLess(time.time(), deadline, "the step requests were not queued")
                time.sleep(0.02)
            for c in clients:
                c.close()  # gone before the reply
            half = zmq.Context().socket(zmq.DEALER)
            half.connect(d.endpoint)
            half.send(b"x", zmq.SNDMORE)  # a multipart message never finished
            half.close(linger=0)
            # Their steps go with their connections (PROTOCOL.md "step"): nothing stays
            # queued and the model stops, short of the 10,000 steps they asked for.
            deadline = time.time() + 5
            while True:
                a = d.call(cmd="status")
                time.sleep(0.2)
                b = d.call(cmd="status")
                if b["queued_steps"] == 0 and b["step"] == a["step"]:
                    break
                self.assertLess(time.time(), deadline, f"vanished clients' steps still run: {b}")
            self.assertLess(b["step"], 10000)
            self.assertEqual(b["mode"], "paused")
            r = d.call(cmd="step", n=3)  # and a client still here is served
            self.assertTrue(r["ok"], r)
            self.assertEqual(r["step"], b["step"] + 3)
        finally:
            self.assertEqual(d.stop(), 0)


class Faults(unittest.TestCase):
    """Broken peers on the wire and telemetry receivers that stop reading harm neither
    the daemon nor its other clients."""

    def setUp(self):
        self.d = Daemon(dict(LOCKSTEP, run={"mode": "running", "rate": 0}))
        self.host, self.port = "127.0.0.1", int(self.d.endpoint.rsplit(":", 1)[1])

    def tearDown(self):
        self.assertEqual(self.d.stop(), 0)

    def serving(self):
        a = self.d.call(cmd="status")["step"]
        time.sleep(0.2)
        b = self.d.call(cmd="status")["step"]
        self.assertGreater(b, a)  # still stepping, still answering

    def test_broken_peers_on_the_wire(self):
        import socket
        peers = []
        for payload in (b"", b"\xff\x00\x00\x00\x00\x00\x00\x00\x01\x7f",  # greeting, cut
                        b"GET / HTTP/1.0\r\n\r\n", os.urandom(4096)):
            s = socket.create_connection((self.host, self.port))
            s.sendall(payload)
            peers.append(s)  # kept open, silent
        # A real ZMTP 3.0 peer that sends a frame with MORE set, then half of a second
        # frame, and stalls: a multipart message never finished.
        z = socket.create_connection((self.host, self.port))
        z.sendall(b"\xff" + b"\x00" * 8 + b"\x7f\x03\x00NULL" + b"\x00" * 16 + b"\x00" + b"\x00" * 31)
        z.sendall(b"\x04\x1c\x05READY\x0bSocket-Type\x00\x00\x00\x06DEALER")
        z.sendall(b"\x01\x03abc" + b"\x00\x40" + b"x" * 10)  # MORE frame, then 10 of 64 bytes
        peers.append(z)
        self.serving()
        for p in peers[:2]:
            p.close()  # vanish
        self.serving()
        for p in peers[2:]:
            p.close()
        self.serving()

    def test_telemetry_receivers_that_stop_reading(self):
        import socket
        import struct
        # A subscriber that joins the group and never reads, with a tiny buffer.
        dead = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        dead.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        dead.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        dead.bind(("", 7667))
        dead.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                        struct.pack("4s4s", socket.inet_aton("239.255.76.67"),
                                    socket.inet_aton("127.0.0.1")))
        # An LCM receiver stopped mid-run.
        frozen = Tap(prefix="T_", seconds=60)
        frozen.proc.send_signal(signal.SIGSTOP)
        live = Tap(prefix="T_", seconds=60)
        try:
            self.d.call(cmd="telemetry", frame_hz=60)
            self.serving()
            time.sleep(1.5)
            self.serving()
            mark = live.mark()
            live.wait_for("FLUX", since=mark, timeout=3)  # others still get telemetry
            st = self.d.call(cmd="status")
            self.assertTrue(st["ok"])
        finally:
            frozen.proc.send_signal(signal.SIGCONT)
            frozen.stop()
            live.stop()
            dead.close()


class Config(unittest.TestCase):
    def check(self, text, *expect, rc=2):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "bad.json")
            with open(path, "w") as f:
                f.write(text)
            p = subprocess.run([PHYSARUMD, "--check-config", path], capture_output=True, text=True)
            self.assertEqual(p.returncode, rc, p.stderr + p.stdout)
            for e in expect:
                self.assertIn(e, p.stderr + p.stdout)
            return p

    def test_errors_name_file_key_and_allowed(self):
        self.check('{"seed": 1, "sead": 2}', "bad.json", '"sead"', "allowed")
        self.check('{"params": {"SA": "wide"}}', "params.SA", "number")
        self.check('{"params": {"pID": 7}}', "params.pID", "[0, 1]")
        self.check('{"seed": 1, "seed": 2}', "duplicate", '"seed"')
        self.check('{"arena": {"image": "nowhere.png"}}', "arena.image", "nowhere.png")
        self.check('{"telemetry": {"frame_hz": 1001}}', "telemetry.frame_hz", "[0, 1000]")
        self.check('{"telemetry": {"frame_hz": 61}}', "telemetry.frame_hz", "max_frame_hz 60")
        self.check('{"commands": {"max_step": 1.5}}', "commands.max_step", "whole")
        self.check('{"run": {"mode": "sprint"}}', "run.mode")
        self.check('{"setup": [{"cmd": "add_blob", "x": 1, "y": 1, "n": 99999999}]}', "setup[0]")
        self.check('{"schedule": [{"cmd": "set", "name": "SA", "value": 1}]}', "schedule[0]", "step")
        self.check('{"seed": 1} trailing', "after the JSON")
        self.check('{"seed": ', "not valid JSON")
        # cJSON ends strings at a NUL: "seed\u0000evil" was read as "seed", and a raw NUL
        # hid the rest of the file
        self.check('{"seed\\u0000evil": 77}', "line 1", "NUL")
        self.check('{"setup": [{"cmd": "add_blob\\u0000zzz",\n "x": 1, "y": 1, "n": 1}]}', "NUL")
        self.check('{"seed": 5}\0{"seed": 6}', "NUL")
        self.check('{"seed": 3, "run": {"mode": "paused"}, "telemetry": {"prefix": "A\\\\u0000B_"}}',
                   "valid", rc=0)  # a backslash, then u0000: no NUL
        # One rule for the prefix, in the config and on the command line, the clients'
        # (phc_prefix_ok): --prefix took at most 20 characters and the config 31 of any
        # bytes, so a config could name channels no client would listen to.
        self.check('{"telemetry": {"prefix": "%s"}}' % ("P" * 31), "valid", rc=0)
        self.check('{"telemetry": {"prefix": "%s"}}' % ("P" * 32), "telemetry.prefix", "1 to 31")
        self.check('{"telemetry": {"prefix": "A\\u00e9"}}', "telemetry.prefix", "printable ASCII")
        default = os.path.join(SOURCE, "configs", "default.json")
        for prefix, rc, said in (("P" * 31, 0, "valid"), ("P" * 32, 2, "1 to 31"),
                                 ("A\tB", 2, "printable ASCII")):
            p = subprocess.run([PHYSARUMD, "--prefix", prefix, "--check-config", default],
                               capture_output=True, text=True)
            self.assertEqual(p.returncode, rc, p.stderr + p.stdout)
            self.assertIn(said, p.stderr + p.stdout)

    def test_valid_config_and_default(self):
        self.check(open(os.path.join(SOURCE, "configs", "default.json")).read(), "valid", rc=0)
        p = subprocess.run([PHYSARUMD, "--print-default-config"], capture_output=True, text=True)
        self.assertEqual(p.stdout, open(os.path.join(SOURCE, "configs", "default.json")).read())

    def test_schedule_applies_at_its_step(self):
        cfg = dict(LOCKSTEP, schedule=[{"step": 30, "cmd": "set", "name": "pID", "value": 0.2}])
        d = Daemon(cfg)
        try:
            d.call(cmd="step", n=29)
            self.assertEqual(d.call(cmd="get", name="pID")["value"], 0.02)
            d.call(cmd="step", n=2)
            self.assertEqual(d.call(cmd="get", name="pID")["value"], 0.2)
        finally:
            d.stop()

    def test_commands_at_a_scheduled_step_come_after_its_actions(self):
        """In lockstep, the commands a client sends at a scheduled step apply after the
        step's actions however soon they come: a client that answered the step's reply at
        once had its `set` overridden by the schedule's (RA 40), one that waited 0.3 s
        kept its own (RA 30), and the two runs' hashes differed."""
        cfg = dict(LOCKSTEP, schedule=[
            {"step": 5, "cmd": "set", "name": "RA", "value": 40},
            {"step": 5, "cmd": "irradiate", "shape": "rect", "x": 0, "y": 0, "w": 40,
             "h": 128, "weight": 0.5}])
        runs = []
        for delay in (0, 0.3):
            d = Daemon(cfg)
            try:
                self.assertEqual(d.call(cmd="step", n=5)["step"], 5)
                time.sleep(delay)
                self.assertTrue(d.call(cmd="set", name="RA", value=30)["ok"])
                self.assertTrue(d.call(cmd="attract", x=100, y=64)["ok"])
                ra = d.call(cmd="get", name="RA")["value"]
                runs.append((ra, d.call(cmd="step", n=1)["state_hash"]))
            finally:
                d.stop()
        self.assertEqual(runs[0][0], 30.0, "the client's set comes after the schedule's")
        self.assertEqual(runs[0], runs[1])


class Lifecycle(unittest.TestCase):
    def test_graceful_shutdown(self):
        tap = Tap()
        d = Daemon(LOCKSTEP)
        waiting = Client(d.endpoint, "waiter", zmq.Context())
        waiting.send_raw(msgpack.packb({"cmd": "step", "n": 100000}))
        time.sleep(0.2)
        self.assertEqual(d.stop(), 0)
        r = waiting.recv(5)
        # Its steps had begun: it says how many ran (refused changes nothing, and this
        # one changed something).
        self.assertEqual((r["ok"], r["error"]), (False, "interrupted"))
        self.assertGreater(r["steps_done"], 0)
        self.assertLess(r["steps_done"], 100000)
        self.assertEqual(r["step"], r["steps_done"])
        self.assertIn("stopped at step", d.log_text())
        tap.wait_for("STATUS")
        tap.stop()

    def test_no_thread_takes_a_stop_signal_by_handler(self):
        """SIGHUP, SIGINT and SIGTERM are blocked in every thread and taken by one thread
        with sigwait (server/daemon/sig.h): a handler interrupts the system call of the
        thread it runs on, and libzmq fails a reply's send with EINTR (the reply being
        sent as the daemon stopped could be dropped). Before, SIGINT and SIGTERM were
        caught by a handler in any thread."""
        wanted = (1 << (signal.SIGHUP - 1)) | (1 << (signal.SIGINT - 1)) | \
            (1 << (signal.SIGTERM - 1))
        d = Daemon({"run": {"mode": "running", "rate": 200}})
        try:
            self.assertTrue(d.call(cmd="status")["ok"])
            tasks = os.listdir(f"/proc/{d.proc.pid}/task")
            self.assertGreater(len(tasks), 3)  # the loop, libzmq's, the pool's, ...
            open_to = []  # the threads a stop signal may be delivered to
            for tid in tasks:
                with open(f"/proc/{d.proc.pid}/task/{tid}/status") as f:
                    blk = [int(l.split()[1], 16) for l in f if l.startswith("SigBlk:")][0]
                with open(f"/proc/{d.proc.pid}/task/{tid}/comm") as f:
                    name = f.read().strip()
                if blk & wanted != wanted:
                    open_to.append(name)
            # sigwait unblocks what it waits for while it waits: the one thread that does.
            self.assertEqual(open_to, ["signals"])
            # Without CURVE SIGHUP has nothing to reload: said once (a storm logged a
            # warning at every reload, 20 a second)
            for _ in range(30):
                d.proc.send_signal(signal.SIGHUP)
                time.sleep(0.01)
            self.assertTrue(d.call(cmd="status")["ok"])
            self.assertEqual(d.log_text().count("SIGHUP"), 1, d.log_text()[-500:])
            # Still stopped at once, idle or stepping: in under a second, exit 0.
            t0 = time.time()
            self.assertEqual(d.stop(), 0)
            self.assertLess(time.time() - t0, 1.0)
            self.assertIn("stopped at step", d.log_text())
        finally:
            if d.proc.poll() is None:
                d.proc.kill()
        paused = Daemon({"run": {"mode": "paused"}}, args=["--no-telemetry"])
        time.sleep(0.3)
        paused.proc.send_signal(signal.SIGINT)
        t0 = time.time()
        self.assertEqual(paused.proc.wait(5), 0)
        self.assertLess(time.time() - t0, 1.0, "a paused daemon took its SIGINT late")
        paused.client.close()

    def test_stop_signal_at_start_up_ends_it_at_once(self):
        """Before it serves, a SIGTERM does what its default action does (a long recovery
        or setup is cut short), as a supervisor expects."""
        cfg = {"arena": {"width": 2048, "height": 2048},
               "setup": [{"cmd": "add_blob", "x": 1024, "y": 1024, "n": 2000000}]}
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "c.json")
            with open(path, "w") as f:
                json.dump(cfg, f)
            p = subprocess.Popen([PHYSARUMD, "--config", path, "--no-telemetry",
                                  "--endpoint", next_endpoint()],
                                 stderr=subprocess.PIPE, text=True)
            time.sleep(0.05)
            p.send_signal(signal.SIGTERM)
            self.assertEqual(p.wait(5), -signal.SIGTERM, p.stderr.read())
            p.stderr.close()

    def test_idle_daemon_sleeps(self):
        """Idle, the daemon waits in poll: with telemetry off, and after `telemetry
        frame_hz 0`, it spun a core (2.9 s of CPU in 3 s), waiting for a frame or status
        time that never came."""
        tick = os.sysconf("SC_CLK_TCK")

        def cpu_s(pid):
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / tick  # utime, stime

        for args, req in ((["--no-telemetry"], None), ([], {"cmd": "telemetry", "frame_hz": 0})):
            with self.subTest(args=args, req=req):
                d = Daemon({"run": {"mode": "paused"}}, args=args)
                try:
                    if req:
                        self.assertTrue(d.call(**req)["ok"])
                    time.sleep(0.5)
                    before = cpu_s(d.proc.pid)
                    time.sleep(2.0)
                    used = cpu_s(d.proc.pid) - before
                    self.assertLess(used, 0.3, f"{used:.2f} s of CPU in 2 s idle")
                finally:
                    d.stop()

    def test_port_in_use_is_named(self):
        d = Daemon(LOCKSTEP)
        try:
            p = subprocess.run([PHYSARUMD, "--endpoint", d.endpoint, "--no-telemetry"],
                               capture_output=True, text=True, timeout=10)
            self.assertEqual(p.returncode, 1)
            self.assertIn(d.endpoint, p.stderr)
            self.assertIn("in use", p.stderr)
        finally:
            d.stop()

    def test_lcm_unavailable(self):
        # A namespace of its own without the multicast route: LCM cannot start there.
        inner = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "inner",
                 PHYSARUMD, "--endpoint", "tcp://127.0.0.1:7799", "--lcm-url", LCM_URL]
        p = subprocess.run(inner, capture_output=True, text=True, timeout=10)
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertIn("LCM could not start", p.stderr)
        self.assertIn("multicast route", p.stderr)
        # Configured to run without telemetry when LCM is missing, it serves commands.
        cfg = dict(LOCKSTEP, telemetry={"required": False})
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "c.json")
            with open(path, "w") as f:
                json.dump(cfg, f)
            script = ('ip link set lo up && (exec "$@" 2>log & echo $! > pid) && sleep 1 && '
                      "kill -TERM $(cat pid) && wait")
            p = subprocess.run(["unshare", "-n", "sh", "-c", script, "inner", PHYSARUMD,
                                "--config", path, "--endpoint", "tcp://127.0.0.1:7798"],
                               capture_output=True, text=True, timeout=20, cwd=tmp)
            log = open(os.path.join(tmp, "log")).read()
        self.assertIn("running without telemetry", log)
        self.assertIn("stopped at step", log)

    def test_bad_flags(self):
        for args, word in [(["--seed", "abc"], "--seed"), (["--rate", "-5"], "--rate"),
                           (["--mode", "fast"], "--mode"), (["--bogus"], "--bogus"),
                           (["--config"], "--config"),
                           (["--check-config", "a.json", "--config", "b.json"], "--check-config"),
                           (["--config", "a.json", "--config", "b.json"], "--config"),
                           # a forgotten value: the next flag was taken for it
                           (["--seed", "--no-telemetry"], "not the flag '--no-telemetry'"),
                           (["--data-dir", "--verbose"], "not the flag '--verbose'")]:
            p = subprocess.run([PHYSARUMD] + args, capture_output=True, text=True)
            self.assertEqual(p.returncode, 2, args)
            self.assertIn(word, p.stderr)

    def test_endpoints_libzmq_would_misread(self):
        """libzmq bound tcp://127.0.0.1:99999 on 34463, :-1 on 65535, :0 on a port of its
        choosing, and ignored a trailing space: each is refused, as a flag and in the
        config (and by --check-config), naming the port."""
        bad = ["tcp://127.0.0.1:99999", "tcp://127.0.0.1:-1", "tcp://127.0.0.1:0",
               "tcp://127.0.0.1:7730 ", "tcp://127.0.0.1", "udp://127.0.0.1:7730", "ipc://"]
        with tempfile.TemporaryDirectory() as tmp:
            for e in bad:
                with self.subTest(endpoint=e):
                    p = subprocess.run([PHYSARUMD, "--endpoint", e], capture_output=True,
                                       text=True, timeout=10)
                    self.assertEqual(p.returncode, 2, p.stderr)
                    self.assertIn("--endpoint", p.stderr)
                    path = os.path.join(tmp, "c.json")
                    with open(path, "w") as f:
                        json.dump({"commands": {"endpoint": e}}, f)
                    p = subprocess.run([PHYSARUMD, "--check-config", path], capture_output=True,
                                       text=True, timeout=10)
                    self.assertEqual(p.returncode, 2, p.stderr)
                    self.assertIn("commands.endpoint", p.stderr)


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[4:], verbosity=2)
