"""identity_test.py - who is who (issue 11): reconnects under one name, names of any
identity, ownership by CURVE key, the client table under a flood of names, the instance
id and stimulus ids across restarts.

usage: identity_test.py BUILD_DIR   (inside tests/integration/netns_run.sh)
"""
import os
import sys
import tempfile
import time
import unittest
import warnings

import msgpack
import zmq

import harness
from harness import Client, Daemon

warnings.simplefilter("ignore", ResourceWarning)
BUILD = sys.argv[1]
harness.setup(os.path.join(BUILD, "server", "physarumd"))

LOCKSTEP = {"seed": 5, "arena": {"width": 96, "height": 96},
            "setup": [{"cmd": "add_blob", "x": 48, "y": 48, "n": 800}],
            "run": {"mode": "lockstep"}}


def raw_client(endpoint, identity, ctx, curve=None):
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    if curve:
        s.curve_serverkey, s.curve_publickey, s.curve_secretkey = curve
    s.setsockopt(zmq.ROUTING_ID, identity)
    s.connect(endpoint)
    return s


def call(sock, timeout=2.0, **req):
    sock.send(msgpack.packb(req))
    if not sock.poll(int(timeout * 1000)):
        raise TimeoutError("no reply within %g s" % timeout)
    return msgpack.unpackb(sock.recv())


class Names(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.d = Daemon(LOCKSTEP)

    @classmethod
    def tearDownClass(cls):
        cls.d.stop()

    def test_200_reconnects_under_one_name_are_all_answered(self):
        ctx = zmq.Context()
        slow = 0
        for i in range(200):
            s = raw_client(self.d.endpoint, b"reconnector", ctx)
            t = time.time()
            r = call(s, timeout=1.0, cmd="status", id=i)
            self.assertEqual((r["ok"], r["id"]), (True, i))
            slow = max(slow, time.time() - t)
            s.close()
        print(f"200 reconnects under one name: slowest reply {slow * 1000:.1f} ms")

    def test_second_live_socket_takes_the_name(self):
        """The older connection is closed, so that its client learns (libzmq's handover
        left it open and unread: its requests went unanswered for ever)."""
        ctx = zmq.Context()
        a = raw_client(self.d.endpoint, b"twin", ctx)
        self.assertTrue(call(a, cmd="status")["ok"])
        mon = a.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        b = raw_client(self.d.endpoint, b"twin", ctx)
        self.assertTrue(call(b, cmd="status")["ok"])  # the newest takes over
        self.assertTrue(mon.poll(2000), "the older connection was left open")
        a.disable_monitor()
        a.close(), b.close()

    def test_distinct_identities_give_distinct_owners(self):
        ctx = zmq.Context()
        ids = [b"\x01" * 39 + b"A", b"\x01" * 39 + b"B", "ameba-\u00e9".encode(), b"c-01", b"\x01",
               b"config", b"x" * 200]
        owners = []
        for ident in ids:
            s = raw_client(self.d.endpoint, ident, ctx)
            r = call(s, cmd="attract", x=10, y=10)
            self.assertTrue(r["ok"], r)
            owners.append([x["owner"] for x in call(s, cmd="list")["stimuli"]
                           if x["stimulus"] == r["stimulus"]][0])
            s.close()
        self.assertEqual(len(set(owners)), len(owners), owners)
        self.assertEqual(owners[2], "ameba-\u00e9")  # printable UTF-8 is kept
        self.assertNotIn("config", owners)
        self.assertEqual(owners[4], "c-01")
        self.assertEqual(owners[3], "c-" + b"c-01".hex())
        self.d.call(cmd="clear")

    def test_invisible_characters_give_hex_names(self):
        """A name must look like no other: one with characters that print as nothing or
        as space, or reorder the text, is given in hex, as unprintable ones are."""
        ctx = zmq.Context()
        hidden = ["ctl\u200b-host", "a\u202eb", "a\u00a0b", "\u2028", "x\ufeff", "\U000e0041",
                  "\u0301x", "a\ufe0fb", "a\U0010fffdb", "a\ufffeb", "a\u2800b", "\u0591x"]
        kept = ["ameba-\u00e9", "\u65e5\u672c", "e\u0301", "\U0001f9a0"]  # accents after a letter
        for name in hidden + kept:
            with self.subTest(name=ascii(name)):
                s = raw_client(self.d.endpoint, name.encode(), ctx)
                r = call(s, cmd="attract", x=10, y=10)
                self.assertTrue(r["ok"], r)
                owner = [x["owner"] for x in call(s, cmd="list")["stimuli"]
                         if x["stimulus"] == r["stimulus"]][0]
                s.close()
                want = name if name in kept else "c-" + name.encode().hex()
                self.assertEqual(owner, want)
        self.d.call(cmd="clear")

    def test_instance_in_every_reply_and_status(self):
        st = self.d.call(cmd="status")
        self.assertRegex(st["instance"], "^[0-9a-f]{16}$")
        self.assertEqual(self.d.call(cmd="nonsense")["instance"], st["instance"])


class Restarts(unittest.TestCase):
    def test_new_instance_and_ids_never_reused(self):
        d = Daemon(LOCKSTEP)
        first = d.call(cmd="status")["instance"]
        old = d.call(cmd="attract", x=10, y=10)["stimulus"]
        endpoint = d.endpoint
        d.stop()
        d = Daemon(LOCKSTEP, endpoint=endpoint)
        try:
            self.assertNotEqual(d.call(cmd="status")["instance"], first)
            new = d.call(cmd="attract", x=20, y=20)["stimulus"]
            self.assertNotEqual(new, old)
            r = d.call(cmd="move", stimulus=old, x=30, y=30)
            self.assertEqual((r["ok"], r["error"], r["field"]), (False, "not_found", "stimulus"))
            self.assertIn("before a restart", r["message"])
        finally:
            d.stop()


class Flood(unittest.TestCase):
    def test_4100_names_do_not_evict_a_live_client(self):
        d = Daemon(dict(LOCKSTEP, commands={"release_on_disconnect": True}))
        try:
            ctx = zmq.Context()
            live = raw_client(d.endpoint, b"live", ctx)
            self.assertTrue(call(live, cmd="attract", x=10, y=10)["ok"])
            for i in range(4100):
                s = raw_client(d.endpoint, b"flood%d" % i, ctx)
                call(s, cmd="status")
                s.close()
            owners = [x["owner"] for x in d.call(cmd="list")["stimuli"]]
            self.assertIn("live", owners)
            self.assertEqual(d.call(cmd="status")["stimuli_released"], 0)
        finally:
            d.stop()


class StimulusArea(unittest.TestCase):
    """The cells stimuli cover bound what each step costs (every attractant is projected,
    every light painted): 256 full-lattice attractants of one client, within
    max_stimuli_per_client, made a step of the default 240x240 world take 11.4 ms
    against 0.15."""

    def test_budgets_per_client_and_in_all(self):
        cfg = dict(LOCKSTEP, commands={"max_stimulus_lattices": 3,
                                       "max_stimulus_lattices_per_client": 1.5})
        d = Daemon(cfg)
        try:
            ctx = zmq.Context()
            a, b, c = (raw_client(d.endpoint, n, ctx) for n in (b"a", b"b", b"c"))
            whole = dict(cmd="irradiate", shape="rect", x=0, y=0, w=96, h=96, weight=0.5)
            first = call(a, **whole)
            self.assertTrue(first["ok"], first)
            half = call(a, cmd="attract", x=48, y=24, radius=380)  # clipped: the lattice
            self.assertFalse(half["ok"], half)
            self.assertEqual(half["error"], "limit_exceeded", half)
            self.assertIn("max_stimulus_lattices_per_client", half["message"])
            self.assertTrue(call(a, cmd="irradiate", shape="rect", x=0, y=0, w=96, h=48,
                                 weight=0.5)["ok"])  # 1.5 lattices: a's share, exactly
            # growing one of a's past the share is refused too, and changes nothing
            small = call(a, cmd="attract", x=10, y=10)
            self.assertFalse(small["ok"], small)
            h0 = d.call(cmd="status", hash=True)["state_hash"]
            r = call(a, cmd="change", stimulus=first["stimulus"] + 1, h=96)
            self.assertEqual(r.get("error"), "limit_exceeded", r)
            self.assertEqual(d.call(cmd="status", hash=True)["state_hash"], h0)
            # b takes the rest of the total; c, with none of its own, is refused by it
            self.assertTrue(call(b, **whole)["ok"])
            self.assertTrue(call(b, cmd="irradiate", shape="rect", x=0, y=0, w=96, h=48,
                                 weight=0.5)["ok"])
            r = call(c, cmd="attract", x=48, y=48, radius=2)
            self.assertEqual(r.get("error"), "limit_exceeded", r)
            self.assertIn("max_stimulus_lattices", r["message"])
            # what a frees is anyone's again
            self.assertTrue(call(a, cmd="remove", stimulus=first["stimulus"])["ok"])
            self.assertTrue(call(c, cmd="attract", x=48, y=48, radius=2)["ok"])
            for s in (a, b, c):
                s.close()
        finally:
            d.stop()


class CurveOwnership(unittest.TestCase):
    def test_owner_and_limits_follow_the_key(self):
        server_pub, server_sec = zmq.curve_keypair()
        alice_pub, alice_sec = zmq.curve_keypair()
        cfg = dict(LOCKSTEP, curve={"secret_key_file": "server.key",
                                    "allowed_keys": [alice_pub.decode()]},
                   commands={"max_stimuli_per_client": 3})
        d = Daemon(cfg, files={"server.key": server_sec.decode() + "\n"},
                   curve=(server_pub, alice_pub, alice_sec))
        try:
            ctx = zmq.Context()
            keys = (server_pub, alice_pub, alice_sec)
            placed = 0
            for i in range(6):  # six names, one key: three stimuli at most
                s = raw_client(d.endpoint, b"name%d" % i, ctx, curve=keys)
                r = call(s, cmd="attract", x=10 + i, y=10)
                placed += r["ok"]
                if not r["ok"]:
                    self.assertEqual(r["error"], "limit_exceeded")
                s.close()
            self.assertEqual(placed, 3)
            owners = {x["owner"] for x in d.call(cmd="list")["stimuli"]}
            self.assertEqual(owners, {"k-" + alice_pub.decode()})
        finally:
            d.stop()

    def curve_daemon(self, *names):
        k = harness.Keys("server", *names)
        cfg = dict(LOCKSTEP, curve={"secret_key_file": "server.key",
                                    "allowed_keys_file": "clients.pub"})
        return k, Daemon(cfg, files=k.files(*names), curve=k.curve(names[-1]))

    def test_a_routing_id_in_use_is_never_taken_over(self):
        """With CURVE the routing id is still the client's choice, and libzmq's handover
        gave it to the newest connection: bob, under alice's, took over her connection
        and got the barrier_step reply owed to her, even one bob never sent a request
        on. Under CURVE there is no handover now: a newcomer under a routing id in use is
        never read, and closed for sending no request (within 5 s); alice keeps her
        connection and every reply."""
        k, d = self.curve_daemon("alice", "bob", "carol")
        ctx = zmq.Context()
        try:
            alice = raw_client(d.endpoint, b"ctl-host-42", ctx, curve=k.curve("alice"))
            self.assertTrue(call(alice, cmd="barrier_join", quorum=2)["ok"])
            alice.send(msgpack.packb({"cmd": "barrier_step", "n": 1, "id": "alice's"}))
            time.sleep(0.2)
            mute = raw_client(d.endpoint, b"ctl-host-42", ctx, curve=k.curve("bob"))
            mon = mute.get_monitor_socket(zmq.EVENT_DISCONNECTED)
            asks = raw_client(d.endpoint, b"ctl-host-42", ctx, curve=k.curve("bob"))
            with self.assertRaises(TimeoutError):  # never read: no reply at all
                call(asks, timeout=1.0, cmd="status")
            carol = Client(d.endpoint, "carol", curve=k.curve("carol"))
            self.assertTrue(carol.call(cmd="barrier_join", quorum=2)["ok"])
            self.assertEqual(carol.call(cmd="barrier_step", n=1)["step"], 1)
            self.assertTrue(alice.poll(3000), "alice's barrier_step was not answered")
            r = msgpack.unpackb(alice.recv())
            self.assertEqual((r["ok"], r["id"], r["step"]), (True, "alice's", 1), r)
            self.assertFalse(mute.poll(300), "a connection that never asked got a reply")
            self.assertFalse(asks.poll(0))
            self.assertTrue(call(alice, cmd="status")["ok"])
            self.assertTrue(mon.poll(10000), "the mute newcomer was never closed")
            self.assertIn("no request in 5 s", d.log_text())
            mute.disable_monitor()
            carol.close()
            for sock in (alice, mute, asks):
                sock.close()
        finally:
            d.stop()
            ctx.destroy(linger=0)

    def test_a_controller_reconnecting_under_its_routing_id_is_answered(self):
        """Without handover, a new connection under a routing id is read once the older
        is gone: a restarted controller (its old connection closed) is answered at once
        (or, when libzmq took the newer in before it let go of the older, after the
        newer is closed for sending nothing read and connects again), and one whose old
        connection lingers (here: still open, never read again) is
        answered after it reconnects, the newcomer being closed for sending nothing read
        (REQUEST_WITHIN_S) and the lingering one by TCP keepalive once its peer has gone
        (here it is closed by hand)."""
        k, d = self.curve_daemon("alice", "bob")
        ctx = zmq.Context()
        try:
            slow, retried = 0, 0
            for i in range(50):
                s = raw_client(d.endpoint, b"steer-host-7", ctx, curve=k.curve("alice"))
                t = time.time()
                while True:  # libzmq may attach the newer before it has let go of the older
                    try:
                        r = call(s, timeout=1.0, cmd="status", id=i)
                        break
                    except TimeoutError:
                        retried += 1
                        self.assertLess(time.time() - t, 12, "a reconnect never answered")
                self.assertEqual((r["ok"], r["id"]), (True, i))
                slow = max(slow, time.time() - t)
                s.close()
            print(f"50 CURVE reconnects under one routing id: slowest {slow * 1000:.1f} ms, "
                  f"{retried} retries")
            old = raw_client(d.endpoint, b"steer-host-8", ctx, curve=k.curve("alice"))
            self.assertTrue(call(old, cmd="status")["ok"])
            new = raw_client(d.endpoint, b"steer-host-8", ctx, curve=k.curve("alice"))
            with self.assertRaises(TimeoutError):  # the older has the routing id
                call(new, timeout=0.5, cmd="status")
            old.close()  # as keepalive would, for a peer that has gone
            t0 = time.time()
            while True:  # a client's retries, as after any lost request
                try:
                    self.assertTrue(call(new, timeout=1.0, cmd="status")["ok"])
                    break
                except TimeoutError:
                    self.assertLess(time.time() - t0, 14, "the newer was never answered")
            print(f"the newer answered {time.time() - t0:.1f} s after the older closed")
            new.close()
        finally:
            d.stop()
            ctx.destroy(linger=0)

    def test_an_ipc_client_quiet_past_the_first_request_time_is_answered(self):
        """Closing a connection checked that its descriptor was still its own by the TCP
        peer's address, so an ipc:// connection was marked shut and never closed: a
        client quiet for the first 5 s (its connection "closed" for sending no request)
        had every later request dropped, unanswered, for good."""
        tmp = tempfile.TemporaryDirectory()
        k = harness.Keys("server", "alice")
        cfg = dict(LOCKSTEP, curve={"secret_key_file": "server.key",
                                    "allowed_keys_file": "clients.pub"})
        d = Daemon(cfg, files=k.files("alice"), curve=k.curve("alice"),
                   endpoint="ipc://" + os.path.join(tmp.name, "cmd"))
        ctx = zmq.Context()
        try:
            quiet = raw_client(d.endpoint, b"quiet", ctx, curve=k.curve("alice"))
            time.sleep(6.5)  # past the 5 s in which a first request must come
            deadline = time.time() + 5
            while True:  # its libzmq connects again once closed; retried as after a loss
                try:
                    self.assertTrue(call(quiet, timeout=1.0, cmd="status")["ok"])
                    break
                except TimeoutError:
                    self.assertLess(time.time(), deadline, "the quiet ipc:// client was cut off")
            self.assertIn("no request in 5 s", d.log_text())
            quiet.close()
        finally:
            d.stop()
            ctx.destroy(linger=0)
            tmp.cleanup()

    def test_a_key_stays_while_any_of_its_connections_does(self):
        """With CURVE a client is a key, over all its connections: a one-shot
        physarum-ctl under the controller's key, leaving, released the controller's
        stimuli (release_on_disconnect) and dropped it from the barrier, its barrier_step
        never answered."""
        k = harness.Keys("server", "alice", "bob")
        cfg = dict(LOCKSTEP, curve={"secret_key_file": "server.key",
                                    "allowed_keys_file": "clients.pub"},
                   commands={"release_on_disconnect": True})
        d = Daemon(cfg, files=k.files("alice", "bob"), curve=k.curve("bob"))
        try:
            steer = Client(d.endpoint, "steer-host-1", curve=k.curve("alice"))
            self.assertTrue(steer.call(cmd="attract", x=10, y=10)["ok"])
            self.assertTrue(steer.call(cmd="barrier_join", quorum=2)["ok"])
            steer.send_raw(msgpack.packb({"cmd": "barrier_step", "n": 1, "id": "mine"}))
            ctl = Client(d.endpoint, "ctl-host-2", curve=k.curve("alice"))
            self.assertTrue(ctl.call(cmd="status")["ok"])
            ctl.close()
            time.sleep(0.3)  # its DISCONNECTED event is served
            st = d.call(cmd="status")
            self.assertEqual((st["stimuli"], st["stimuli_released"], st["barrier_members"]),
                             (1, 0, 1), st)
            bob = Client(d.endpoint, "bob", curve=k.curve("bob"))
            self.assertTrue(bob.call(cmd="barrier_join", quorum=2)["ok"])
            bob.send_raw(msgpack.packb({"cmd": "barrier_step", "n": 1}))
            r = steer.recv(timeout=3)
            self.assertEqual((r["ok"], r["id"], r["step"]), (True, "mine", 1), r)
            self.assertEqual(bob.recv(timeout=3)["step"], 1)
            steer.close()  # the key's last connection: now it has left
            deadline = time.time() + 3
            while d.call(cmd="status")["stimuli"] and time.time() < deadline:
                time.sleep(0.05)
            st = d.call(cmd="status")
            self.assertEqual((st["stimuli"], st["stimuli_released"], st["barrier_members"]),
                             (0, 1, 1), st)
            bob.close()
        finally:
            d.stop()


if __name__ == "__main__":
    unittest.main(argv=sys.argv[:1], verbosity=2)
