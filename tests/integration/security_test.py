#!/usr/bin/python3
"""security_test.py - who may command the blob, and the limits every client is held to.

The real physarumd over real ZeroMQ (CURVE with the daemon's own ZAP handler) and LCM
udpm, inside a private network namespace (netns_run.sh). Usage:
    security_test.py BUILD_DIR [TestName ...]
"""
import json
import os
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
import unittest
import warnings

import msgpack
import zmq
from zmq.utils.monitor import recv_monitor_message

import harness
from harness import Client, Daemon, Keys, Tap, read_key

warnings.simplefilter("ignore", ResourceWarning)

BUILD = sys.argv[1]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
CTL = os.path.join(BUILD, "clients", "physarum-ctl")
STEER = os.path.join(BUILD, "clients", "physarum-steer")
KEYGEN = os.path.join(BUILD, "clients", "physarum-keygen")
harness.setup(PHYSARUMD, os.path.join(BUILD, "tests", "lcm_tap"))

LOCKSTEP = {
    "seed": 5,
    "arena": {"width": 96, "height": 96},
    "setup": [{"cmd": "add_blob", "x": 48, "y": 48, "n": 800}],
    "run": {"mode": "lockstep"},
}


CURVE_CONFIG = dict(LOCKSTEP, curve={"secret_key_file": "server.key",
                                     "allowed_keys_file": "clients.pub"})


class KeyTool(unittest.TestCase):
    def test_keygen_writes_a_private_secret_and_never_overwrites(self):
        k = Keys("a")
        mode = stat.S_IMODE(os.stat(k.path["a"] + ".key").st_mode)
        self.assertEqual(mode, 0o600)
        self.assertNotEqual(k.public["a"], k.secret["a"])
        self.assertEqual(zmq.curve_public(k.secret["a"]), k.public["a"])
        p = subprocess.run([KEYGEN, k.path["a"]], capture_output=True, text=True)
        self.assertEqual(p.returncode, 1)
        self.assertIn("not overwriting", p.stderr)
        self.assertEqual(read_key(k.path["a"] + ".key"), k.secret["a"])
        self.assertEqual(subprocess.run([KEYGEN], capture_output=True).returncode, 2)


class Curve(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.k = Keys("server", "alice", "bob", "mallory")
        cls.d = Daemon(CURVE_CONFIG, files=cls.k.files("alice", "bob"), curve=cls.k.curve("alice"))

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()

    def refused_count(self):
        return self.d.call(cmd="status")["clients_refused"]

    def wait_refused(self, before, timeout=5):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.refused_count() > before:
                return
            time.sleep(0.05)
        self.fail("the refusal was not counted")

    def test_unread_budget_follows_the_key(self):
        """One key on four connections (four routing ids) shares one unread-reply budget:
        frames asked for and never read are refused once the key's 4 MiB is unread, where
        four budgets of their own would take four times as many."""
        ctx = zmq.Context()
        socks = []
        for i in range(4):
            c = Client(self.d.endpoint, "bob-%d" % i, ctx, curve=self.k.curve("bob"))
            c.sock.setsockopt(zmq.RCVHWM, 1)
            c.sock.setsockopt(zmq.RCVBUF, 4096)
            socks.append(c)
        frame = msgpack.packb({"cmd": "frame"})  # 96x96: about 9 KB a reply
        for _ in range(300):
            for c in socks:
                c.send_raw(frame)
        time.sleep(1.5)
        replies = []
        for c in socks:
            while c.sock.poll(300):
                replies.append(msgpack.unpackb(c.sock.recv(), raw=False))
        ok = sum(1 for r in replies if r["ok"])
        refused = [r for r in replies if not r["ok"]]
        self.assertEqual(len(replies), 1200)
        self.assertTrue(refused and all(r["error"] == "limit_exceeded" for r in refused))
        self.assertIn("replies to this client are unread", refused[0]["message"])
        # 4 MiB of 9 KB replies is about 450, plus what each connection had in flight.
        self.assertLess(ok, 700, "the four connections had a budget each")
        for c in socks:
            c.close()

    def test_listed_keys_are_admitted(self):
        st = self.d.call(cmd="status")
        self.assertEqual(st["auth"], "curve")
        bob = Client(self.d.endpoint, "bob", zmq.Context(), curve=self.k.curve("bob"))
        self.assertTrue(bob.call(cmd="attract", x=10, y=10)["ok"])
        bob.close()

    def test_unlisted_key_is_refused_logged_and_counted(self):
        before = self.refused_count()
        m = Client(self.d.endpoint, "mallory", zmq.Context(), curve=self.k.curve("mallory"))
        m.send_raw(b"\x81\xa3cmd\xa5pause")
        with self.assertRaises(TimeoutError):
            m.recv(timeout=1.0)
        m.close()
        self.wait_refused(before)
        self.assertIn(self.k.public["mallory"].decode(), self.d.log_text())
        self.assertEqual(self.d.call(cmd="status")["mode"], "lockstep")  # the pause never ran

    def test_client_without_curve_is_refused_and_counted(self):
        before = self.refused_count()
        plain = Client(self.d.endpoint, "plain", zmq.Context())
        plain.send_raw(b"\x81\xa3cmd\xa5pause")
        with self.assertRaises(TimeoutError):
            plain.recv(timeout=1.0)
        plain.close()
        self.wait_refused(before)
        self.assertEqual(self.d.call(cmd="status")["mode"], "lockstep")

    def test_wrong_server_key_is_refused(self):
        before = self.refused_count()
        wrong = (self.k.public["bob"], self.k.public["alice"], self.k.secret["alice"])
        c = Client(self.d.endpoint, "confused", zmq.Context(), curve=wrong)
        c.send_raw(b"\x81\xa3cmd\xa6status")
        with self.assertRaises(TimeoutError):
            c.recv(timeout=1.0)
        c.close()
        self.wait_refused(before)

    def test_ctl_accepts_keys_and_says_when_refused(self):
        base = [CTL, "--endpoint", self.d.endpoint, "--timeout", "2",
                "--server-key", self.k.path["server"] + ".pub"]
        p = subprocess.run(base + ["--key", self.k.path["bob"] + ".key", "status"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 0, p.stderr)
        self.assertEqual(json.loads(p.stdout)["auth"], "curve")
        # The server key may also be given as the key itself.
        p = subprocess.run(base[:-1] + [self.k.public["server"].decode(), "--key",
                                        self.k.path["bob"] + ".key", "status"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 0, p.stderr)
        p = subprocess.run(base + ["--key", self.k.path["mallory"] + ".key", "status"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 1)
        self.assertIn("refused", p.stderr)
        # A wrong server key: said at once, not after the timeout (it used to be)
        t0 = time.time()
        p = subprocess.run([CTL, "--endpoint", self.d.endpoint, "--timeout", "20",
                            "--server-key", self.k.path["mallory"] + ".pub",
                            "--key", self.k.path["bob"] + ".key", "status"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertIn("refused", p.stderr)
        self.assertLess(time.time() - t0, 10)
        p = subprocess.run(base + ["status"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 2)
        self.assertIn("--key", p.stderr)
        # Without CURVE libzmq just fails the handshake; ctl says what the daemon wants.
        p = subprocess.run(base[:5] + ["status"], capture_output=True, text=True)
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertIn("CURVE", p.stderr)
        self.assertIn("--server-key", p.stderr)
        p = subprocess.run(base + ["--key", "/nonexistent.key", "status"],
                           capture_output=True, text=True)
        self.assertEqual(p.returncode, 2)
        self.assertIn("/nonexistent.key", p.stderr)

    def test_steer_says_why_it_is_refused(self):
        base = [STEER, "--endpoint", self.d.endpoint, "--lockstep", "--goal", "10,10",
                "--max-steps", "10", "--quiet"]
        p = subprocess.run(base + ["--server-key", self.k.path["server"] + ".pub", "--key",
                                   self.k.path["mallory"] + ".key"],
                           capture_output=True, text=True, timeout=30)
        self.assertEqual(p.returncode, 3, p.stderr)
        self.assertIn("refused this client's CURVE key", p.stderr)
        p = subprocess.run(base, capture_output=True, text=True, timeout=30)
        self.assertEqual(p.returncode, 3, p.stderr)
        self.assertIn("needs --server-key and --key", p.stderr)
        # An admitted key steers.
        p = subprocess.run(base + ["--server-key", self.k.path["server"] + ".pub", "--key",
                                   self.k.path["bob"] + ".key"],
                           capture_output=True, text=True, timeout=60)
        self.assertIn(p.returncode, (0, 1), p.stderr)
        self.assertNotEqual(json.loads(p.stdout.strip().splitlines()[-1])["result"], "error")


class KeyReload(unittest.TestCase):
    """SIGHUP reads curve.allowed_keys_file again, without a restart: a key taken out is
    refused at its next request and handshake, one put in is admitted, and a file that
    cannot be used keeps the keys as they were. Before, a key taken out was refused only
    after a restart, and SIGHUP killed the daemon."""

    def setUp(self):
        self.k = Keys("server", "alice", "bob", "carol")
        self.d = Daemon(CURVE_CONFIG, files=self.k.files("alice", "bob"),
                        curve=self.k.curve("alice"))
        self.pub = os.path.join(self.d.tmp.name, "clients.pub")

    def tearDown(self):
        self.d.stop()

    def hup(self, says):
        n = self.d.log_text().count("SIGHUP")
        os.kill(self.d.proc.pid, signal.SIGHUP)
        deadline = time.time() + 5
        while time.time() < deadline and self.d.log_text().count("SIGHUP") == n:
            time.sleep(0.05)
        self.assertIn(says, self.d.log_text().split("SIGHUP")[-1])

    def client(self, who):
        return Client(self.d.endpoint, who, zmq.Context(), curve=self.k.curve(who))

    def test_a_key_taken_out_is_refused_and_one_put_in_admitted(self):
        bob = self.client("bob")
        self.assertTrue(bob.call(cmd="attract", x=10, y=10)["ok"])
        instance = self.d.call(cmd="status")["instance"]
        with open(self.pub, "w") as f:
            f.write(self.k.files("alice", "carol")["clients.pub"])
        self.hup(": 2 client keys allowed (2 before)")
        r = bob.call(cmd="status")
        self.assertEqual((r["ok"], r["error"]), (False, "denied"))
        self.assertIn("no longer allowed", r["message"])
        r = bob.call(cmd="clear")
        self.assertEqual(r["error"], "denied")
        bob.close()
        again = self.client("bob")  # a new handshake with the key
        again.send_raw(msgpack.packb({"cmd": "status"}))
        with self.assertRaises(TimeoutError):
            again.recv(timeout=1.0)
        again.close()
        carol = self.client("carol")
        self.assertTrue(carol.call(cmd="attract", x=20, y=20)["ok"])
        st = self.d.call(cmd="status")
        self.assertEqual(st["instance"], instance, "the daemon restarted")
        self.assertEqual(st["stimuli"], 2, "bob's attractant stays (its owner is the key)")
        carol.close()

    def test_a_file_that_cannot_be_used_keeps_the_keys(self):
        bob = self.client("bob")
        for text, says in (("not a key\n", "line 1"), ("# no key at all\n", "lists no key"),
                           (open(self.k.path["server"] + ".key").read(), "secret key")):
            with open(self.pub, "w") as f:
                f.write(text)
            self.hup(": the 2 client keys stay")
            self.assertIn(says, self.d.log_text().split("SIGHUP")[-1])
            self.assertTrue(bob.call(cmd="status")["ok"])
            self.assertTrue(self.d.call(cmd="status")["ok"])
        os.unlink(self.pub)
        self.hup(": the 2 client keys stay")
        self.assertTrue(bob.call(cmd="status")["ok"])
        bob.close()

    def test_a_key_taken_out_stops_its_steps_and_leaves_the_barrier(self):
        """A revoked key's queued step and barrier membership were requests too: before,
        its step ran on to all its 100,000 steps (answered ok), and its membership held
        the other members for barrier_timeout_s (10 s)."""
        bob = self.client("bob")
        bob.send_raw(msgpack.packb({"cmd": "step", "n": 100000}))
        time.sleep(0.1)
        with open(self.pub, "w") as f:
            f.write(self.k.files("alice")["clients.pub"])
        self.hup(": 1 client keys allowed (2 before)")
        r = bob.recv(timeout=30)
        self.assertIn(r.get("error"), ("interrupted", "bad_state"), r)
        self.assertLess(r["steps_done"], 100000)
        self.assertIn("no longer allowed", r["message"])
        at = self.d.call(cmd="status")["step"]
        time.sleep(0.2)
        self.assertEqual(self.d.call(cmd="status")["step"], at, "the world stepped on for it")
        with open(self.pub, "w") as f:
            f.write(self.k.files("alice", "bob")["clients.pub"])
        self.hup(": 2 client keys allowed (1 before)")
        self.assertTrue(bob.call(cmd="barrier_join", quorum=2)["ok"])
        self.assertTrue(self.d.call(cmd="barrier_join")["ok"])
        with open(self.pub, "w") as f:
            f.write(self.k.files("alice")["clients.pub"])
        self.hup(": 1 client keys allowed (2 before)")
        self.assertIn("barrier: dropped k-" + self.k.public["bob"].decode(), self.d.log_text())
        t = time.time()
        self.assertTrue(self.d.call(timeout=3, cmd="barrier_step", n=1)["ok"])
        self.assertLess(time.time() - t, 2, "the revoked member held the barrier")
        self.assertTrue(self.d.call(cmd="barrier_leave")["ok"])
        bob.close()

    def test_a_revoked_keys_requests_neither_flood_status_nor_hide_refusals(self):
        """Each request of a revoked key was counted as a refused client: status was
        published at once for each (500 requests, about 500 STATUS multicasts), and past
        the first 20 the log held one refusal in 1,000, so an unlisted key's handshake
        after them was not logged."""
        bob = self.client("bob")
        self.assertTrue(bob.call(cmd="status")["ok"])
        with open(self.pub, "w") as f:
            f.write(self.k.files("alice")["clients.pub"])
        self.hup(": 1 client keys allowed (2 before)")
        tap = Tap(seconds=20)
        try:
            mark = tap.mark()
            for _ in range(500):
                self.assertEqual(bob.call(cmd="status")["error"], "denied")
            time.sleep(0.3)
            self.assertLess(len(tap.messages("STATUS", mark)), 10)
        finally:
            tap.stop()
        carol = self.client("carol")  # never listed
        carol.send_raw(msgpack.packb({"cmd": "status"}))
        deadline = time.time() + 5
        key = self.k.public["carol"].decode()
        while time.time() < deadline and key not in self.d.log_text():
            time.sleep(0.05)
        self.assertIn("unlisted CURVE key from", self.d.log_text())
        self.assertIn(key, self.d.log_text())
        carol.close()
        bob.close()

    def test_a_sighup_storm_loses_no_reply(self):
        """SIGHUP is taken by the loop, never by a handler: a handler's EINTR made libzmq
        fail the send of a reply, which was dropped ("reply dropped: Interrupted system
        call"), and a storm kept the loop from serving (10 requests in 6 s)."""
        bob = self.client("bob")
        storm = subprocess.Popen([sys.executable, "-c", "import os, sys\nwhile True: "
                                  "os.kill(int(sys.argv[1]), 1)", str(self.d.proc.pid)])
        try:
            calls, deadline = 0, time.time() + 3
            while time.time() < deadline:
                self.assertTrue(bob.call(timeout=2, cmd="status")["ok"])
                calls += 1
        finally:
            storm.kill()
            storm.wait()
        self.assertGreater(calls, 100, "the storm starved the loop")
        self.assertNotIn("reply dropped", self.d.log_text())
        self.assertLess(self.d.log_text().count("SIGHUP"), 200, "a log line per signal")
        bob.close()


def sighup_blocked(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(l.startswith("SigBlk:") and int(l.split()[1], 16) & 1 for l in f)
    except OSError:
        return False


class KeyReloadAtStart(unittest.TestCase):
    """A SIGHUP before the loop runs (start-up: the config, persistence) waits for it;
    before, its default action killed the daemon."""

    def test_sighup_during_start_up(self):
        k = Keys("server", "alice")
        tmp = tempfile.TemporaryDirectory()
        # A start-up long enough (about 0.25 s: two million particles) to be hit.
        config = dict(CURVE_CONFIG, arena={"width": 2048, "height": 2048},
                      setup=[{"cmd": "add_blob", "x": 1024, "y": 1024, "n": 2000000}])
        for name, text in dict(k.files("alice"), **{"config.json": json.dumps(config)}).items():
            with open(os.path.join(tmp.name, name), "w") as f:
                f.write(text)
            os.chmod(os.path.join(tmp.name, name), 0o600)
        log = open(os.path.join(tmp.name, "log"), "w+")
        endpoint = harness.next_endpoint()
        proc = subprocess.Popen([PHYSARUMD, "--endpoint", endpoint, "--config",
                                 os.path.join(tmp.name, "config.json"), "--lcm-url",
                                 harness.LCM_URL], stderr=log)
        try:
            # Past exec (a signal before main cannot be blocked): SIGHUP blocked, or 0.1 s.
            deadline = time.time() + 0.1
            while time.time() < deadline and not sighup_blocked(proc.pid):
                time.sleep(0.001)
            for _ in range(300):
                if proc.poll() is not None:
                    break
                proc.send_signal(signal.SIGHUP)
                time.sleep(0.002)
            self.assertIsNone(proc.poll(), "SIGHUP killed the daemon at start-up")
            c = Client(endpoint, "a", zmq.Context(), curve=k.curve("alice"))
            self.assertTrue(c.call(cmd="status")["ok"])
            c.close()
        finally:
            if proc.poll() is None:
                proc.terminate()
            self.assertEqual(proc.wait(10), 0)


def silent_connection(port, src="127.0.0.1"):
    """A TCP connection that never sends a byte: under CURVE, a peer with no key."""
    s = socket.socket()
    s.bind((src, 0))
    s.connect(("127.0.0.1", port))
    s.setblocking(False)
    return s


class Handshakes(unittest.TestCase):
    """What peers without a listed key can make of the handshake and the connection caps."""

    def setUp(self):
        self.k = Keys("server", "alice", "bob")
        self.d = Daemon(dict(CURVE_CONFIG, commands={"max_connections_per_address": 8}),
                        files=self.k.files("alice", "bob"), curve=self.k.curve("alice"))
        self.port = int(self.d.endpoint.rsplit(":", 1)[1])

    def tearDown(self):
        self.d.stop()

    def one_shot(self, timeout):
        """A listed client's new connection and one request: how long its reply took."""
        c = Client(self.d.endpoint, None, zmq.Context(), curve=self.k.curve("alice"))
        t = time.time()
        c.send_raw(msgpack.packb({"cmd": "status"}))
        try:
            c.recv(timeout=timeout)
            return time.time() - t
        except TimeoutError:
            return float("inf")
        finally:
            c.close()

    def test_refused_handshakes_do_not_flood_status(self):
        """Each refused handshake published a STATUS at once: a bare connect and close is
        one, and two local peers made 5,663 multicasts a second (1 a second idle)."""
        tap = Tap(seconds=20)
        try:
            mark, t0 = tap.mark(), time.time()
            before = self.d.call(cmd="status")["clients_refused"]
            for _ in range(1500):
                socket.create_connection(("127.0.0.1", self.port)).close()
            deadline = time.time() + 5
            while self.d.call(cmd="status")["clients_refused"] < before + 1200:
                self.assertLess(time.time(), deadline, "the refusals were not counted")
                time.sleep(0.05)
            time.sleep(0.3)
            # the regular one a second and at most one a second for the refusals (before:
            # 342 here, however fast it went)
            took = time.time() - t0
            self.assertLessEqual(len(tap.messages("STATUS", mark)), 2 * took + 4,
                                 f"in {took:.1f} s")
        finally:
            tap.stop()

    def test_connections_that_never_speak_cannot_hold_the_slots(self):
        """Connections that never send (no key needed), each replaced before it was 5 s
        old and opened again at once when refused, held every slot of their address: a
        listed client's new connection was refused for as long as that went on (0 of 3
        answered in 10 s, 64 slots), and a listed controller that had spoken and was idle
        was the one closed to make room (143 times in 36 s)."""
        ctl = Client(self.d.endpoint, "controller", zmq.Context(), curve=self.k.curve("bob"))
        mon = ctl.sock.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        self.assertTrue(ctl.call(cmd="status")["ok"])
        stop, slots = threading.Event(), []

        def attack():
            while not stop.is_set():
                now = time.time()
                for i, (t0, s) in enumerate(slots):
                    try:
                        gone = s.recv(1) == b""
                    except BlockingIOError:
                        gone = False
                    except OSError:
                        gone = True
                    if gone or now - t0 > 4.0:
                        s.close()
                        try:
                            slots[i] = (now, silent_connection(self.port))
                        except OSError:
                            slots[i] = (0, silent_connection(self.port))
                time.sleep(0.002)

        for i in range(8):
            slots.append((time.time() - 0.5 * i, silent_connection(self.port)))
        thread = threading.Thread(target=attack, daemon=True)
        thread.start()
        try:
            time.sleep(5.5)  # past the 5 s of silence that made room before
            waits = [self.one_shot(3) for _ in range(5)]
            self.assertLess(max(waits), 1.0, "a listed client was kept out: %s" % waits)
            drops = 0
            while mon.poll(0):
                drops += recv_monitor_message(mon)["event"] == zmq.EVENT_DISCONNECTED
            self.assertEqual(drops, 0, "the idle listed controller was closed for them")
            self.assertTrue(ctl.call(timeout=2, cmd="status")["ok"])
        finally:
            stop.set()
            thread.join(5)
            for _, s in slots:
                s.close()
            ctl.close()
        self.assertIn("no request yet at a connection cap", self.d.log_text())

    def test_a_revoked_key_cannot_hold_the_slots(self):
        """A key taken out keeps the connections it had open (each request answered
        denied), and one request every second or so on each kept them from ever being
        the silent ones: 62 of them held their address's slots, a listed client's new
        connection waited up to 4.9 s, and idle listed controllers were closed instead."""
        bobs = []
        for _ in range(7):  # with the tester's, every slot of 127.0.0.1 (8)
            b = Client(self.d.endpoint, None, zmq.Context(), curve=self.k.curve("bob"))
            self.assertTrue(b.call(cmd="status")["ok"])
            bobs.append(b)
        with open(os.path.join(self.d.tmp.name, "clients.pub"), "w") as f:
            f.write(self.k.files("alice")["clients.pub"])
        n = self.d.log_text().count("SIGHUP")
        os.kill(self.d.proc.pid, signal.SIGHUP)
        deadline = time.time() + 5
        while self.d.log_text().count("SIGHUP") == n:
            self.assertLess(time.time(), deadline, "the SIGHUP was not taken")
            time.sleep(0.05)
        for b in bobs:
            self.assertEqual(b.call(cmd="status")["error"], "denied")
        waits, next_keep = [], 0
        end = time.time() + 7  # past the 5 s of silence after which one made room before
        while time.time() < end:
            if time.time() >= next_keep:  # no one is ever silent for 5 s
                for b in bobs:
                    b.send_raw(msgpack.packb({"cmd": "status"}))
                self.assertTrue(self.d.call(cmd="status")["ok"])
                for b in bobs:
                    try:
                        b.recv(timeout=1)
                    except TimeoutError:
                        pass
                next_keep = time.time() + 1
            if time.time() > end - 2:
                waits.append(self.one_shot(2))
            time.sleep(0.1)
        for b in bobs:
            b.close()
        self.assertTrue(waits)
        self.assertLess(max(waits), 1.0, "a revoked key's connections kept a listed client out")
        self.assertIn("a revoked key at a connection cap", self.d.log_text())


class Exposure(unittest.TestCase):
    """Beyond loopback without CURVE the daemon warns loudly; with CURVE it does not.
    (All interfaces of this private namespace are loopback only.)"""

    def test_warns_when_exposed_without_curve(self):
        d = Daemon(LOCKSTEP, endpoint="tcp://0.0.0.0:7791", files={})
        try:
            self.assertIn("WARN the command endpoint tcp://0.0.0.0:7791 is not loopback",
                          d.log_text())
        finally:
            d.stop()
        d = Daemon(LOCKSTEP)
        try:
            self.assertNotIn("not loopback", d.log_text())
        finally:
            d.stop()
        k = Keys("server", "alice")
        d = Daemon(CURVE_CONFIG, endpoint="tcp://0.0.0.0:7792", files=k.files("alice"),
                   curve=k.curve("alice"))
        try:
            self.assertNotIn("not loopback", d.log_text())
            self.assertIn("CURVE on: 1 client keys allowed, server public key "
                          + k.public["server"].decode(), d.log_text())
        finally:
            d.stop()

    def test_decided_by_what_binds_not_by_spelling(self):
        """The daemon binds `bind`; the test connects to `host` on the same port."""
        cases = [("tcp://*:7793", "127.0.0.1", "it binds every interface"),
                 ("tcp://0:7794", "127.0.0.1", "it binds every interface"),  # 0.0.0.0
                 ("tcp://lo:7795", "127.0.0.1", None),  # the loopback interface
                 ("tcp://127.0.0.2:7796", "127.0.0.2", None),
                 ("tcp://2130706433:7797", "127.0.0.1", None),  # 127.0.0.1, as a number
                 ("tcp://[::ffff:127.0.0.1]:7798", "127.0.0.1", None)]
        for bind, host, why in cases:
            port = bind.rsplit(":", 1)[1]
            d = Daemon(LOCKSTEP, endpoint=f"tcp://{host}:{port}", args=["--endpoint", bind])
            try:
                log = d.log_text()
                self.assertIn(f"commands on {bind}", log)
                if why:
                    self.assertIn(f"WARN the command endpoint {bind} is not loopback ({why})",
                                  log)
                else:
                    self.assertNotIn("not loopback", log, bind)
            finally:
                d.stop()
        # What does not bind never gets as far as a warning: libzmq looks up no names.
        p = subprocess.run([PHYSARUMD, "--endpoint", "tcp://localhost:7799", "--no-telemetry"],
                           capture_output=True, text=True, timeout=10)
        self.assertEqual(p.returncode, 1, p.stderr)
        self.assertIn("tcp://localhost:7799", p.stderr)


class CurveConfig(unittest.TestCase):
    def check(self, curve, files, *expect, modes=None):
        with tempfile.TemporaryDirectory() as tmp:
            for name, text in files.items():
                with open(os.path.join(tmp, name), "w") as f:
                    f.write(text)
                os.chmod(os.path.join(tmp, name), (modes or {}).get(name, 0o600))
            path = os.path.join(tmp, "c.json")
            with open(path, "w") as f:
                json.dump(dict(LOCKSTEP, curve=curve), f)
            p = subprocess.run([PHYSARUMD, "--check-config", path], capture_output=True, text=True)
        self.assertEqual(p.returncode, 2, p.stdout + p.stderr)
        for e in expect:
            self.assertIn(e, p.stderr)

    def test_bad_curve_configs_are_named(self):
        k = Keys("server", "alice")
        f = k.files("alice")
        self.check({"allowed_keys_file": "clients.pub"}, f, "curve.secret_key_file", "missing")
        self.check({"secret_key_file": "nope.key", "allowed_keys_file": "clients.pub"}, f,
                   "curve.secret_key_file", "nope.key")
        self.check({"secret_key_file": "server.key"}, f, "curve", "allowed_keys")
        self.check({"secret_key_file": "/dev/zero", "allowed_keys_file": "clients.pub"}, f,
                   "curve.secret_key_file", "/dev/zero", "not a regular file")  # no hang
        self.check({"secret_key_file": "server.key", "allowed_keys": ["short"]}, f,
                   "curve.allowed_keys", "entry 0")
        self.check({"secret_key_file": "server.key", "allowed_keys_file": "clients.pub"},
                   dict(f, **{"clients.pub": "# two keys\n" + "~" * 40 + "\n"}),
                   "curve.allowed_keys_file", "line 2")
        self.check({"secret_key_file": "server.key", "allowed_keys": [k.public["alice"].decode()],
                    "extra": 1}, f, "unknown key", "extra")

    def test_secret_keys_others_may_read_are_refused(self):
        k = Keys("server", "alice")
        ok = {"secret_key_file": "server.key", "allowed_keys_file": "clients.pub"}
        for mode in (0o644, 0o640, 0o604, 0o620):
            self.check(ok, k.files("alice"), "curve.secret_key_file", "server.key",
                       f"mode {mode:04o}: the secret key is", "by group/others; chmod 600",
                       modes={"server.key": mode})

    def test_a_public_key_given_as_the_secret_is_refused(self):
        k = Keys("server", "alice")
        f = k.files("alice")
        pub = open(k.path["server"] + ".pub").read()
        ok = {"secret_key_file": "server.key", "allowed_keys_file": "clients.pub"}
        # physarum-keygen's NAME.pub, under any name: its comment says what it holds.
        self.check(ok, dict(f, **{"server.key": pub}), "curve.secret_key_file", "server.key",
                   "holds a public key", "its comment says so")
        self.check(dict(ok, secret_key_file="server.pub"), dict(f, **{"server.pub": pub}),
                   "curve.secret_key_file", "server.pub", "holds a public key")
        # The bare key of server.pub, beside it; and a secret whose public key (derived
        # with zmq_curve_public) is not the server.pub beside it.
        bare = k.public["server"].decode() + "\n"
        self.check(ok, dict(f, **{"server.key": bare, "server.pub": pub}),
                   "curve.secret_key_file", "server.key", "holds a public key (the one in")
        self.check(ok, dict(f, **{"server.key": open(k.path["alice"] + ".key").read(),
                                  "server.pub": pub}),
                   "curve.secret_key_file", "is not the secret key of", "server.pub")
        # A client's public key as the daemon's secret.
        self.check(ok, dict(f, **{"server.key": k.public["alice"].decode() + "\n"}),
                   "curve.secret_key_file", "allowed client key")


class Limits(unittest.TestCase):
    """Each configurable limit refuses with limit_exceeded and changes nothing."""

    @classmethod
    def setUpClass(cls):
        cls.d = Daemon(dict(LOCKSTEP, commands={
            "max_stimuli": 6, "max_stimuli_per_client": 3, "max_step": 500,
            "max_particles": 1000, "max_message_bytes": 2048, "max_frame_hz": 10,
            "max_frame_bytes": 8192}, telemetry={"frame_hz": 2, "frame_max_bytes": 4096}))

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()

    def refused(self, client, field, **req):
        before = self.d.call(cmd="status", hash=True)
        r = client.call(**req)
        self.assertFalse(r["ok"], r)
        self.assertEqual(r["error"], "limit_exceeded", r)
        self.assertEqual(r.get("field"), field, r)
        after = self.d.call(cmd="status", hash=True)
        self.assertEqual(before["state_hash"], after["state_hash"])
        self.assertEqual(before["stimuli"], after["stimuli"])
        return r

    def test_stimuli_per_client_and_in_total(self):
        a = Client(self.d.endpoint, "ann", zmq.Context())
        b = Client(self.d.endpoint, "ben", zmq.Context())
        c = Client(self.d.endpoint, "cat", zmq.Context())
        try:
            for i in range(3):
                self.assertTrue(a.call(cmd="attract", x=10 + i, y=10)["ok"])
            r = self.refused(a, "", cmd="irradiate", x=1, y=1, w=4, h=4)
            self.assertIn("max_stimuli_per_client", r["message"])
            for i in range(3):  # another client is not held to ann's count
                self.assertTrue(b.call(cmd="attract", x=20 + i, y=10)["ok"])
            r = self.refused(c, "", cmd="attract", x=30, y=30)  # six in total
            self.assertIn("6", r["message"])
        finally:
            self.d.call(cmd="clear")
            for s in (a, b, c):
                s.close()

    def test_lockstep_n_particles_and_message_size(self):
        self.assertEqual(self.d.call(cmd="step", n=501)["error"], "limit_exceeded")  # max_step is a configured limit
        self.assertTrue(self.d.call(cmd="step", n=500)["ok"])
        self.refused(self.d.client, "n", cmd="add_blob", x=20, y=20, n=300)
        self.d.client.send_raw(b"\x82\xa3cmd\xa6status\xa3pad\xda\x09\x00" + b"x" * 2304)
        r = self.d.client.recv()
        self.assertEqual(r["error"], "limit_exceeded")
        self.assertIn("max_message_bytes", r["message"])

    def test_flux_frame_rate_and_size(self):
        tap = Tap(prefix="T_", seconds=30)
        try:
            self.refused(self.d.client, "frame_hz", cmd="telemetry", frame_hz=11)
            self.refused(self.d.client, "frame_max_bytes", cmd="telemetry", frame_max_bytes=9000)
            r = self.d.call(cmd="frame")  # 96x96 = 9216 bytes > 8192
            self.assertEqual((r["error"], r["field"]), ("limit_exceeded", "downsample"))
            self.assertTrue(self.d.call(cmd="frame", downsample=2)["ok"])
            # Within the limits the new rate and size apply to the published frames.
            r = self.d.call(cmd="telemetry", frame_hz=10, frame_max_bytes=8192, frame_downsample=0)
            self.assertTrue(r["ok"], r)
            self.assertEqual((r["frame_hz"], r["frame_max_bytes"]), (10, 8192))
            mark = tap.mark()
            time.sleep(2.0)
            frames = tap.messages("FLUX", mark)
            self.assertGreaterEqual(len(frames), 12)
            self.assertLessEqual(len(frames), 24)
            self.assertEqual(frames[-1]["downsample"], 2)  # 96/2 fits 8192 bytes, 96/1 not
        finally:
            self.d.call(cmd="telemetry", frame_hz=2, frame_max_bytes=4096)
            tap.stop()

    def test_config_must_respect_its_limits(self):
        for telemetry, key in [({"frame_hz": 20}, "telemetry.frame_hz"),
                               ({"frame_max_bytes": 9000}, "telemetry.frame_max_bytes")]:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "c.json")
                with open(path, "w") as f:
                    json.dump(dict(LOCKSTEP, telemetry=telemetry,
                                   commands={"max_frame_hz": 10, "max_frame_bytes": 8192}), f)
                p = subprocess.run([PHYSARUMD, "--check-config", path], capture_output=True,
                                   text=True)
            self.assertEqual(p.returncode, 2)
            self.assertIn(key, p.stderr)


class Release(unittest.TestCase):
    """A crashed controller's stimuli are removed, when the config asks for it."""

    def count_owned(self, d, owner):
        return sum(1 for s in d.call(cmd="list")["stimuli"] if s["owner"] == owner)

    def wait_owned(self, d, owner, n, timeout=5):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.count_owned(d, owner) == n:
                return
            time.sleep(0.05)
        self.fail(f"{owner} still has {self.count_owned(d, owner)} stimuli, not {n}")

    def test_on_disconnect(self):
        tap = Tap(prefix="T_", seconds=30)
        d = Daemon(dict(LOCKSTEP, commands={"release_on_disconnect": True}))
        try:
            c = Client(d.endpoint, "crashy", zmq.Context())
            for i in range(3):
                self.assertTrue(c.call(cmd="irradiate", x=i, y=0, w=5, h=5)["ok"])
            self.assertTrue(d.call(cmd="attract", x=50, y=50)["ok"])
            self.assertEqual(self.count_owned(d, "crashy"), 3)
            c.close()
            self.wait_owned(d, "crashy", 0)
            self.assertEqual(self.count_owned(d, "tester"), 1)  # still connected: kept
            self.assertEqual(d.call(cmd="status")["stimuli_released"], 3)
            ev = tap.wait_for("EVENTS", lambda m: m["command"] == "release")
            self.assertEqual(ev["client"], "crashy")
            self.assertIn("disconnected", d.log_text())
        finally:
            d.stop()
            tap.stop()

    def test_the_next_client_on_a_reused_descriptor_keeps_its_stimuli(self):
        # The kernel gives a closed connection's descriptor number to the next one; the
        # daemon must release the client that left, never the one that just arrived,
        # even while another client keeps its request loop busy.
        d = Daemon(dict(LOCKSTEP, run={"mode": "running"},
                        commands={"release_on_disconnect": True, "max_stimuli": 256,
                                  "max_stimuli_per_client": 256}))
        busy = threading.Event()

        def flood():
            f = Client(d.endpoint, "flooder", zmq.Context())
            while not busy.is_set():
                for _ in range(50):
                    f.send_raw(msgpack.packb({"cmd": "status"}))
                for _ in range(50):
                    f.recv()
            f.close()

        flooder = threading.Thread(target=flood)
        flooder.start()
        stayers, ctx = [], zmq.Context()
        try:
            for i in range(40):
                leaver = Client(d.endpoint, f"leaver{i}", ctx)
                self.assertTrue(leaver.call(cmd="attract", x=5, y=5)["ok"])
                leaver.close()
                stayers.append(Client(d.endpoint, f"stayer{i}", ctx))
                self.assertTrue(stayers[-1].call(cmd="attract", x=9, y=9)["ok"])
            for i in range(40):
                self.wait_owned(d, f"leaver{i}", 0)
            time.sleep(0.3)
            owners = [s["owner"] for s in d.call(cmd="list")["stimuli"]]
            self.assertEqual(sorted(owners), sorted(f"stayer{i}" for i in range(40)))
            self.assertEqual(d.call(cmd="status")["stimuli_released"], 40)
        finally:
            busy.set()
            flooder.join()
            for c in stayers:
                c.close()
            d.stop()

    def test_after_silence(self):
        d = Daemon(dict(LOCKSTEP, commands={"release_after_s": 1.0}))
        try:
            quiet = Client(d.endpoint, "quiet", zmq.Context())
            self.assertTrue(quiet.call(cmd="attract", x=5, y=5)["ok"])
            self.assertTrue(d.call(cmd="attract", x=50, y=50)["ok"])
            for _ in range(8):  # the tester keeps talking; quiet does not
                time.sleep(0.25)
                d.call(cmd="status")
            self.assertEqual(self.count_owned(d, "quiet"), 0)
            self.assertEqual(self.count_owned(d, "tester"), 1)
            quiet.close()
        finally:
            d.stop()

    def test_off_by_default(self):
        d = Daemon(LOCKSTEP)
        try:
            c = Client(d.endpoint, "leaver", zmq.Context())
            self.assertTrue(c.call(cmd="attract", x=5, y=5)["ok"])
            c.close()
            time.sleep(0.5)
            self.assertEqual(self.count_owned(d, "leaver"), 1)
        finally:
            d.stop()


if __name__ == "__main__":
    unittest.main(argv=[sys.argv[0]] + sys.argv[2:], verbosity=2, warnings="ignore")
