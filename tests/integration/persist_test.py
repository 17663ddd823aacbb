"""persist_test.py - worlds that survive, with the real daemon on real files (issue 12):

  crash      fsync always, 4 clients placing, moving, changing and removing stimuli and
             setting parameters while the model runs freely; SIGKILL at 10 random
             moments, a restart on the same directory each time. Every command that got
             an ok reply is in effect, and the recovered state hash equals that of a
             lockstep twin fed the same journal (parsed here from msgs/SNAPSHOT.md).
  roundtrip  save, then load or --restore: the same hash; 1,000 more steps with the
             same commands give the same hash, blob ids and lineage; --seed forks.
  damage     the journal cut at every byte of its last record (the start succeeds and
             drops only that record); a bit flipped in each section of a snapshot (it is
             refused, naming the section); durability figures in status.
  replay     a recorded run (with a clean restart in it) re-run offline with --replay:
             to a step (--until: the live hash there, its telemetry published, saved)
             and to its end (the live run's last hash); a directory in use refused.
  analysis   a free-running run whose blob analyses ran on their own thread
             (run.analysis_thread "always"), uncapped and capped, with commands, queries
             and a save among them: its replay, analysing on the stepping thread,
             publishes the same descriptors at the same steps.
  disk       a full disk (a small tmpfs, in the private mount namespace this test runs
             in): save fails with io_error, commands are refused with io_error, status
             and the log report it, the daemon keeps running, and nothing written
             before is damaged.
  load_no_journal  a load whose journal cannot be created (no inode left): refused, its
             snapshot removed, and a crash after it recovers the acknowledged state.
  snapshot_fails  room for records but not for a snapshot: no journal per failed
             generation, the journal closed at 4 generations' worth (commands refused,
             free-running unjournaled), a snapshot once there is room, then recovery.
  barrier    a barrier's join, steps across a generation and leave, then kill -9: the
             restart recovers the state, with no member left over.
  insist     SIGINT twice ends a stopping daemon at once (SIGTERM twice waits for the
             clean stop); the next start comes back at the acknowledged state.

usage: persist_test.py BUILD_DIR [PART...]   (run inside `unshare -m` for disk)
"""
import json
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib

import msgpack
import zmq

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness  # noqa: E402
from harness import Client  # noqa: E402

BUILD = sys.argv[1]
PARTS = sys.argv[2:] or ["crash", "roundtrip", "damage", "replay", "analysis", "hostile",
                          "disk", "load_no_journal", "barrier", "journal_cap",
                          "check_config", "schedule", "schedule_in_step", "replay_load",
                          "snapshot_fails", "gap", "insist"]
PHYSARUMD = os.path.join(BUILD, "server", "physarumd")
harness.setup(PHYSARUMD, os.path.join(BUILD, "tests", "lcm_tap"))
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("  FAIL", what, flush=True)
    return cond


# ---- the daemon -------------------------------------------------------------------------

RUNNING = []  # every daemon started, killed at the end whatever happened
_ids = [0]


def ask(client, timeout=20.0, **req):
    """One request and its own reply: a reply to an earlier request that timed out (its
    id shows it) is read and dropped, not taken for this one's."""
    _ids[0] += 1
    req["id"] = _ids[0]
    client.send_raw(msgpack.packb(req, use_bin_type=True))
    deadline = time.time() + timeout
    while True:
        rep = client.recv(timeout=max(0.01, deadline - time.time()))
        if rep.get("id") == req["id"]:
            return rep


class Run:
    """One physarumd process on a config (written to `where`), with its log."""

    def __init__(self, config, where, args=(), endpoint=None, expect_fail=False,
                 name="tester", telemetry=False):
        self.endpoint = endpoint or harness.next_endpoint()
        self.path = os.path.join(where, "config-%d.json" % random.randrange(1 << 30))
        with open(self.path, "w") as f:
            import json
            json.dump(config, f)
        self.logpath = self.path + ".log"
        self.log = open(self.logpath, "w+")
        tele = ["--lcm-url", harness.LCM_URL, "--prefix", "PT_"] if telemetry else \
            ["--no-telemetry"]
        self.proc = subprocess.Popen([PHYSARUMD, "--config", self.path, "--endpoint",
                                      self.endpoint] + tele + list(args), stderr=self.log)
        RUNNING.append(self.proc)
        self.client = None
        if expect_fail:
            self.proc.wait(20)
            return
        if expect_fail is None:  # started, not waited for: a replay, say
            return
        self.client = Client(self.endpoint, name)
        deadline = time.time() + 20
        while True:
            try:
                if ask(self.client, timeout=0.5, cmd="status")["ok"]:
                    break
            except TimeoutError:
                if self.proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("daemon did not start: " + self.text())

    def call(self, **req):
        return ask(self.client, **req)

    def text(self):
        self.log.flush()
        with open(self.logpath) as f:
            return f.read()

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()
        if self.client:
            self.client.close()

    def stop(self):
        """A clean stop: exit status 0 (under LeakSanitizer, no leak), else a failure."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(60)
        if self.client:
            self.client.close()
        check(self.proc.returncode == 0, "the daemon exited with %s: %s" %
              (self.proc.returncode, self.text()[-1500:]))
        return self.proc.returncode


def small(data_dir=None, fsync="always", mode="running", rate=2000, every=3000, extra=None):
    c = {"seed": 5, "arena": {"width": 64, "height": 64},
         "setup": [{"cmd": "add_blob", "x": 32, "y": 32, "n": 600}],
         "run": {"mode": mode, "rate": rate},
         "commands": {"max_stimuli_per_client": 64, "max_step": 1000000}}
    if data_dir:
        c["persistence"] = {"dir": data_dir, "fsync": fsync, "mark_s": 0.2,
                            "snapshot_every_s": 0, "snapshot_every_steps": every, "keep": 1000,
                            "save_interval_s": 0}
    if extra:
        for k, v in extra.items():
            c.setdefault(k, {}).update(v)
    return c


# ---- the formats of msgs/SNAPSHOT.md ------------------------------------------------------

JOURNAL_HEADER = 72
KINDS = {1: "command", 2: "release", 3: "mark", 4: "analysis"}


def read_journal(path):
    """Returns (header dict, [records], good bytes) of a journal, by the documented format."""
    data = open(path, "rb").read()
    assert data[:8] == b"PHYJRNL\n", path
    (ver, hbytes, gen, ticks, step, cfg, inst, prev, flags,
     crc) = struct.unpack_from("<IIQQQQQQII", data, 8)
    assert ver == 1 and hbytes == JOURNAL_HEADER and crc == zlib.crc32(data[:68]), path
    head = {"generation": gen, "base_ticks": ticks, "base_step": step, "continues": flags & 1,
            "prev_bytes": prev}
    out, at = [], JOURNAL_HEADER
    while at + 8 <= len(data):
        n, crc = struct.unpack_from("<II", data, at)
        body = data[at + 8:at + 8 + n]
        if len(body) != n or zlib.crc32(data[at:at + 4] + body) != crc:
            break
        kind, ticks, step, sched, cl = struct.unpack_from("<BQQIH", body, 0)
        client = body[23:23 + cl].decode()
        (dl,) = struct.unpack_from("<I", body, 23 + cl)
        payload = body[27 + cl:27 + cl + dl]
        assert len(payload) == dl
        out.append({"kind": KINDS[kind], "ticks": ticks, "step": step, "schedule": sched,
                    "client": client, "data": payload})
        at += 8 + n
    return head, out, at


def snapshot_sections(path):
    """[(tag, offset of its payload, length)] of a snapshot, by the documented format."""
    data = open(path, "rb").read()
    assert data[:8] == b"PHYSNAP\n"
    (nsec,) = struct.unpack_from("<I", data, 80)
    (size,) = struct.unpack_from("<Q", data, 84)
    assert size == len(data) and zlib.crc32(data[:92]) == struct.unpack_from("<I", data, 92)[0]
    out, at = [], 96
    for _ in range(nsec):
        tag = data[at:at + 4].decode()
        crc, n = struct.unpack_from("<IQ", data, at + 4)
        assert crc == zlib.crc32(data[at + 16:at + 16 + n], zlib.crc32(data[at + 8:at + 16],
                                                                       zlib.crc32(data[at:at + 4])))
        out.append((tag, at + 16, n))
        at += 16 + n
    assert at == len(data)
    return out


def reseal(data, changes, stimuli=None):
    """A snapshot's bytes with the payloads of some sections replaced ({tag: payload}) and
    every checksum made good again, as a hand-made file would have them."""
    data = bytearray(data)
    (nsec,) = struct.unpack_from("<I", data, 80)
    body, at = b"", 96
    for _ in range(nsec):
        tag = bytes(data[at:at + 4])
        (n,) = struct.unpack_from("<Q", data, at + 8)
        payload = changes.get(tag.decode(), bytes(data[at + 16:at + 16 + n]))
        ln = struct.pack("<Q", len(payload))
        body += tag + struct.pack("<I", zlib.crc32(payload, zlib.crc32(ln, zlib.crc32(tag))))
        body += ln + payload
        at += 16 + n
    head = data[:96]
    if stimuli is not None:
        struct.pack_into("<I", head, 76, stimuli)
    struct.pack_into("<Q", head, 84, 96 + len(body))
    struct.pack_into("<I", head, 92, zlib.crc32(bytes(head[:92])))
    return bytes(head) + body


def stimulus_copies(stim, copies):
    """A STIM payload holding `copies` copies of the first stimulus of `stim`, ids 1 up."""
    (nv,) = struct.unpack_from("<B", stim, 12 + 7)
    size = 8 + 40 + 16 * nv + 40 + 16
    (olen,) = struct.unpack_from("<H", stim, 12 + size)
    one = stim[12:12 + size + 2 + olen]
    return struct.pack("<III", 0, copies + 1, copies) + b"".join(
        struct.pack("<I", i + 1) + one[4:] for i in range(copies))


def generations(d):
    return sorted(int(m.group(1)) for m in
                  (re.match(r"journal-(\d{10})\.log$", f) for f in os.listdir(d)) if m)


# ---- the lockstep twin --------------------------------------------------------------------

def stimulus_ids(path):
    """The id base and the next id of a snapshot's stimuli (its STIM section)."""
    data = open(path, "rb").read()
    for tag, at, n in snapshot_sections(path):
        if tag == "STIM":
            return struct.unpack_from("<II", data, at)
    raise AssertionError("no STIM section in " + path)


class Twin:
    """A lockstep daemon with the same world, built from the same config, fed the journal
    record by record: each command sent, at its step, by a client of the same name. Its
    stimulus ids start from its own instance's base: ids in requests are translated, the
    k-th stimulus added live (ids go up by one from the first snapshot's next id) being
    the k-th added here."""

    def __init__(self, where):
        self.run = Run(small(mode="lockstep"), where, name="twin")
        self.clients = {}
        self.at = 0  # ticks reached
        self.done = {}  # generation: records applied
        self.live_next = None
        self.ids = {}  # live id: the twin's

    def client(self, name):
        if name not in self.clients:
            self.clients[name] = Client(self.run.endpoint, name)
        return self.clients[name]

    def step_to(self, ticks):
        assert ticks - self.at < 10 ** 7, (ticks, self.at)
        while self.at < ticks:
            n = min(ticks - self.at, 1000000)
            r = self.run.call(cmd="step", n=n)
            assert r["ok"], r
            self.at += n

    def feed(self, data_dir, upto):
        """Applies the records of generations below `upto` not applied yet."""
        for g in generations(data_dir):
            if g >= upto:
                break
            head, recs, _ = read_journal(os.path.join(data_dir, "journal-%010d.log" % g))
            if g not in self.done:
                self.step_to(head["base_ticks"])
            if self.live_next is None:
                self.live_next = stimulus_ids(os.path.join(data_dir, "snap-%010d.snap" % g))[1]
            for r in recs[self.done.get(g, 0):]:
                self.step_to(r["ticks"])
                if r["kind"] == "command":
                    req = msgpack.unpackb(r["data"], raw=False)
                    if req["cmd"] in ("pause", "resume", "lockstep", "rate"):
                        continue  # the twin steps as the journal says: it stays in lockstep
                    if "stimulus" in req:
                        req["stimulus"] = self.ids[req["stimulus"]]
                    rep = ask(self.client(r["client"]), **req)
                    assert rep["ok"], (r, rep)
                    if req["cmd"] in ("attract", "irradiate"):
                        self.ids[self.live_next] = rep["stimulus"]
                        self.live_next += 1
                elif r["kind"] == "release":
                    assert self.run.call(cmd="clear", owner=r["client"])["ok"]
            self.done[g] = len(recs)

    def hash(self):
        return self.run.call(cmd="status", hash=True)["state_hash"]

    def close(self):
        for c in self.clients.values():
            c.close()
        self.run.stop()


# ---- part 1: the crash test ---------------------------------------------------------------

PARAMS = {"w0": ("SA", 20, 120), "w1": ("RA", 10, 90), "w2": ("depT", 1, 9),
          "w3": ("attract_value", 1, 30)}


class Worker(threading.Thread):
    """A client that places, moves, changes and removes its stimuli and sets its own
    parameter, one request at a time, remembering what was acknowledged and the one
    request whose fate a kill left open."""

    def __init__(self, name, seed):
        super().__init__(daemon=True)
        self.name, self.rnd = name, random.Random(seed)
        self.acked = {}  # stimulus id: (x, y, value)
        self.param = None  # the last acknowledged value
        self.pending = None
        self.go = threading.Event()
        self.idle = threading.Event()
        self.quit = False
        self.endpoint = None
        self.oks = 0

    def op(self):
        r = self.rnd
        ids = sorted(self.acked)
        choice = r.random()
        if choice < 0.3 or not ids:
            x, y = r.randrange(2, 62), r.randrange(2, 62)
            return ("add", None, (x, y, 10.0)), {"cmd": "attract", "x": x, "y": y, "value": 10}
        sid = r.choice(ids)
        x, y, v = self.acked[sid]
        if choice < 0.5:
            nx, ny = r.randrange(2, 62), r.randrange(2, 62)
            return ("move", sid, (nx, ny, v)), {"cmd": "move", "stimulus": sid, "x": nx, "y": ny}
        if choice < 0.65:
            nv = float(r.randrange(1, 50))
            return ("change", sid, (x, y, nv)), {"cmd": "change", "stimulus": sid, "value": nv}
        if choice < 0.8:
            return ("remove", sid, None), {"cmd": "remove", "stimulus": sid}
        pname, lo, hi = PARAMS[self.name]
        val = float(r.randrange(lo, hi))
        return ("set", pname, val), {"cmd": "set", "name": pname, "value": val}

    def run(self):
        while not self.quit:
            self.idle.set()
            self.go.wait()
            self.idle.clear()
            if self.quit:
                break
            sock = Client(self.endpoint, self.name)
            while self.go.is_set() and self.pending is None:
                what, req = self.op()
                self.pending = what
                try:
                    rep = ask(sock, timeout=1.0, **req)
                except TimeoutError:
                    break  # killed, probably: its fate is open
                kind, key, val = what
                if rep["ok"]:
                    self.oks += 1
                    if kind == "add":
                        self.acked[rep["stimulus"]] = val
                    elif kind in ("move", "change"):
                        self.acked[key] = val
                    elif kind == "remove":
                        self.acked.pop(key, None)
                    else:
                        self.param = val
                self.pending = None
            sock.close()  # and with it any request still queued in ZeroMQ

    def reconcile(self, stimuli, params):
        """Checks the recovered state against what was acknowledged, then takes it."""
        mine = {s["stimulus"]: (s["geometry"][0], s["geometry"][1], s["value"])
                for s in stimuli if s["owner"] == self.name}
        kind, key, val = self.pending or (None, None, None)
        for sid, g in self.acked.items():
            if kind == "remove" and key == sid and sid not in mine:
                continue
            check(sid in mine, "%s: acknowledged stimulus %d is gone" % (self.name, sid))
            if sid in mine:
                allowed = [g] + ([val] if kind in ("move", "change") and key == sid else [])
                check(mine[sid] in allowed, "%s: stimulus %d is %s, acknowledged %s" %
                      (self.name, sid, mine[sid], g))
        extra = set(mine) - set(self.acked)
        check(len(extra) <= (1 if kind == "add" else 0),
              "%s: stimuli %s were never acknowledged" % (self.name, sorted(extra)))
        pname = PARAMS[self.name][0]
        if self.param is not None:
            allowed = [self.param] + ([val] if kind == "set" else [])
            check(params[pname] in allowed, "%s: %s is %s, acknowledged %s" %
                  (self.name, pname, params[pname], self.param))
        self.acked = mine
        self.param = params[pname] if self.param is not None or kind == "set" else None
        self.pending = None


def part_crash(tmp):
    print("crash: 4 clients, fsync always, SIGKILL at 10 random moments", flush=True)
    data = os.path.join(tmp, "crash")
    rnd = random.Random(12)
    cfg = small(data)
    endpoint = harness.next_endpoint()
    d = Run(cfg, tmp, endpoint=endpoint)
    workers = [Worker("w%d" % i, 100 + i) for i in range(4)]
    for w in workers:
        w.endpoint = endpoint
        w.start()
    twin = Twin(tmp)
    recoveries = []
    for k in range(10):
        for w in workers:
            w.go.set()
        time.sleep(rnd.uniform(0.3, 1.2))
        d.kill()
        for w in workers:
            w.go.clear()
        for w in workers:
            w.idle.wait(5)
        d = Run(cfg, tmp, endpoint=endpoint)
        m = re.search(r"resumed at step (\d+) with state hash ([0-9a-f]{16}), in ([0-9.]+) s",
                      d.text())
        if not check(m, "restart %d: no recovery line in the log: %s" % (k, d.text()[-2000:])):
            break
        step, state, secs = int(m.group(1)), m.group(2), float(m.group(3))
        recoveries.append(secs)
        d.call(cmd="pause")  # look while nothing changes
        stimuli = d.call(cmd="list")["stimuli"]
        params = d.call(cmd="get")["params"]
        for w in workers:
            w.reconcile(stimuli, params)
        newest = generations(data)[-1]
        twin.feed(data, newest)
        th = twin.hash()
        check(th == state, "restart %d: recovered hash %s at step %d, the twin's %s at step %d" %
              (k, state, step, th, twin.at))
        d.call(cmd="resume")
        print("  kill %d: resumed at step %d (%s), recovery %.3f s, twin agrees: %s" %
              (k, step, state, secs, th == state), flush=True)
    oks = sum(w.oks for w in workers)
    for w in workers:
        w.quit = True
        w.go.set()
    d.stop()
    twin.close()
    check(oks > 100, "only %d commands were acknowledged" % oks)
    print("crash: %d acknowledged commands, recovery %.3f s at most, %.3f s mean" %
          (oks, max(recoveries or [0]), sum(recoveries) / max(len(recoveries), 1)), flush=True)


# ---- part 2: round trips ------------------------------------------------------------------

def drive(d, steps=1000):
    """The same commands at the same steps; returns the hash and the blobs after."""
    done = 0
    for at, req in [(100, {"cmd": "attract", "x": 10, "y": 50, "value": 20}),
                    (400, {"cmd": "set", "name": "RA", "value": 30}),
                    (steps - 1, "cut"), (steps, None)]:
        r = d.call(cmd="step", n=at - done)
        assert r["ok"], r
        done = at
        if req == "cut":  # through the largest blob: a split, lineage
            big = max(r["blobs"], key=lambda b: b["count"])
            x0, x1 = big["x0"], big["x1"]
            req = {"cmd": "remove_particles", "x": (x0 + x1) // 2 - 4, "y": 0, "w": 9, "h": 64}
            if x1 - x0 < big["y1"] - big["y0"]:
                y0, y1 = big["y0"], big["y1"]
                req = {"cmd": "remove_particles", "x": 0, "y": (y0 + y1) // 2 - 4, "w": 64, "h": 9}
        if req:
            assert d.call(**req)["ok"], req
    blobs = [(b["id"], b["parent"], b["count"], tuple(b["absorbed"]), b["born"],
              b["lineage_step"]) for b in r["blobs"]]
    return r["state_hash"], blobs


def part_roundtrip(tmp):
    print("roundtrip: save, load, --restore, fork", flush=True)
    data = os.path.join(tmp, "rt")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=300)["ok"]
    assert d.call(cmd="attract", x=50, y=20)["ok"]
    saved = d.call(cmd="save", name="rt")
    check(saved["ok"] and saved["name"] == "rt" and saved["snapshot_step"] == 300, saved)
    h0 = d.call(cmd="status", hash=True)["state_hash"]
    check(saved["state_hash"] == h0, "save replied hash %s, status says %s" %
          (saved.get("state_hash"), h0))
    a = drive(d)
    check(any(b[1] or b[3] for b in a[1]) or len(a[1]) > 1,
          "the run should give blobs lineage: %s" % (a[1],))
    loaded = d.call(cmd="load", name="rt")
    check(loaded["ok"] and loaded["state_hash"] == h0, loaded)
    check(d.call(cmd="status", hash=True)["state_hash"] == h0, "load: another hash")
    b = drive(d)
    check(a == b, "after load: %s, first run: %s" % (b, a))
    listed = d.call(cmd="snapshots")
    check(listed["ok"] and any(s["name"] == "rt" and not s["automatic"] and s["valid"]
                               for s in listed["snapshots"]), listed)
    d.stop()
    path = os.path.join(data, "saved", "rt.snap")
    r = Run(small(mode="lockstep"), tmp, ["--restore", path, "--ignore-config-hash"])
    check(r.call(cmd="status", hash=True)["state_hash"] == h0, "--restore: another hash")
    c = drive(r)
    check(c == a, "after --restore: %s, first run: %s" % (c, a))
    r.stop()
    # same config, same hash: no override needed; a different --seed forks the future
    r = Run(cfg, tmp, ["--restore", path, "--data-dir", os.path.join(tmp, "fork"), "--seed", "77"])
    f = drive(r)
    check(f[0] != a[0], "--seed 77 should fork the future")
    r.stop()
    # a snapshot of another config is refused without the override
    r = Run(small(mode="lockstep", rate=7), tmp, ["--restore", path], expect_fail=True)
    check(r.proc.returncode == 2 and "config" in r.text(), "another config: " + r.text()[-500:])
    print("roundtrip: same hash and blobs after load and --restore (%d blobs)" % len(a[1]),
          flush=True)


# ---- part 3: damage -----------------------------------------------------------------------

def part_damage(tmp):
    print("damage: a journal cut everywhere in its last record, bit flips in each section",
          flush=True)
    data = os.path.join(tmp, "dmg")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=200)["ok"]
    assert d.call(cmd="attract", x=5, y=5)["ok"]
    st = d.call(cmd="status", hash=True)
    before = st["state_hash"]
    check(st["durable_step"] == 200 and st["journal_bytes"] > 0 and st["last_snapshot"],
          "status under always: %s" % st)
    last = d.call(cmd="attract", x=9, y=9)
    assert last["ok"]
    after = d.call(cmd="status", hash=True)["state_hash"]
    saved = d.call(cmd="save", name="s")
    d.kill()
    g = generations(data)[-1]
    jpath = os.path.join(data, "journal-%010d.log" % g)
    _, recs, size = read_journal(jpath)
    start = size - (8 + len(recs[-1]["data"]) + 27 + len(recs[-1]["client"]))
    check(recs[-1]["kind"] == "command" and os.path.getsize(jpath) == size, "the last record")
    ok = 0
    for cut in range(start, size + 1):
        copy = os.path.join(tmp, "cut")
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(data, copy)
        with open(os.path.join(copy, os.path.basename(jpath)), "r+b") as f:
            f.truncate(cut)
        r = Run(cfg, tmp, ["--data-dir", copy])
        h = r.call(cmd="status", hash=True)["state_hash"]
        want = after if cut == size else before
        good = h == want and (cut in (start, size) or
                              "%d bytes dropped" % (cut - start) in r.text())
        ok += good
        check(good, "cut at %d of %d..%d: hash %s, wanted %s" % (cut, start, size, h, want))
        r.stop()
    print("  journal: %d cuts of its last record, each start dropped only it" % ok, flush=True)
    middle_damage(tmp, cfg, data, jpath, size)
    unreachable_load(tmp)
    # a bit flipped in each section: refused, the section named
    snap = os.path.join(data, "saved", "s.snap")
    check(saved["ok"], saved)
    for tag, at, n in snapshot_sections(snap):
        bad = os.path.join(tmp, "flipped.snap")
        raw = bytearray(open(snap, "rb").read())
        raw[at + n // 2] ^= 0x08
        open(bad, "wb").write(bytes(raw))
        r = Run(cfg, tmp, ["--restore", bad], expect_fail=True)
        text = r.text()
        check(r.proc.returncode == 2 and ("section %s" % tag) in text and "checksum" in text,
              "flip in %s: rc %s, %s" % (tag, r.proc.returncode, text[-300:]))
    print("  snapshot: a flip in each of %d sections refused, naming it" %
          len(snapshot_sections(snap)), flush=True)
    # everysec: the background sync brings the durable step along within about a second
    data2 = os.path.join(tmp, "every")
    r = Run(small(data2, fsync="everysec", rate=500), tmp)
    time.sleep(2.5)
    st = r.call(cmd="status")
    check(st["durable_step"] > 0 and st["step"] - st["durable_step"] <= 1000,
          "everysec: durable step %d at step %d" % (st["durable_step"], st["step"]))
    r.stop()


def refused_start(tmp, cfg, copy, says):
    """A start on copy that must fail naming `says`, leaving every file as it was."""
    files = {f: open(os.path.join(copy, f), "rb").read() for f in os.listdir(copy)
             if f.endswith((".log", ".snap"))}
    r = Run(cfg, tmp, ["--data-dir", copy], expect_fail=None)
    try:
        r.proc.wait(20)
    except subprocess.TimeoutExpired:  # it started
        r.kill()
    text = r.text()
    same = files == {f: open(os.path.join(copy, f), "rb").read() for f in os.listdir(copy)
                     if f.endswith((".log", ".snap"))}
    check(r.proc.returncode not in (0, None) and all(w in text for w in says) and same,
          "rc %s, files unchanged: %s, %s" % (r.proc.returncode, same, text[-400:]))


def middle_damage(tmp, cfg, data, jpath, size):
    """Damage followed by a whole record, however far on, is refused, never cut: 2 MiB of
    zeros, then 16 KiB of random bytes, between records (past the 1 MiB the search once
    looked through, both were cut as a torn tail); cut with --recover-truncate."""
    _, recs, _ = read_journal(jpath)
    first = JOURNAL_HEADER + sum(8 + 27 + len(r["client"]) + len(r["data"]) for r in recs[:1])
    raw = open(jpath, "rb").read()
    rnd = random.Random(4)
    for hole in (b"\0" * (2 << 20), bytes(rnd.getrandbits(8) for _ in range(16384))):
        copy = os.path.join(tmp, "middle")
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(data, copy)
        with open(os.path.join(copy, os.path.basename(jpath)), "wb") as f:
            f.write(raw[:first] + hole + raw[first:size])
        refused_start(tmp, cfg, copy, ["offset %d: a damaged record" % first,
                                       os.path.basename(jpath), "--recover-truncate"])
        r = Run(cfg, tmp, ["--data-dir", copy, "--recover-truncate"])
        check("%d bytes dropped" % (len(hole) + size - first) in r.text(), r.text()[-300:])
        r.stop()
    print("  journal: damage in its middle (2 MiB of zeros, 16 KiB of noise) refused",
          flush=True)


def unreachable_load(tmp):
    """A load begins generation 2; its snapshot damaged, no chain reaches the state after
    it: the start is refused, naming the journal (it came back to the state before the
    load, and wrote a generation over the loss); --recover-truncate accepts the loss."""
    data = os.path.join(tmp, "loadchain")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=10)["ok"] and d.call(cmd="save", name="s")["ok"]
    assert d.call(cmd="step", n=10)["ok"] and d.call(cmd="load", name="s")["ok"]
    assert d.call(cmd="attract", x=20, y=20)["ok"] and d.call(cmd="step", n=7)["ok"]
    d.kill()
    g = generations(data)[-1]
    snap = os.path.join(data, "snap-%010d.snap" % g)
    raw = bytearray(open(snap, "rb").read())
    raw[len(raw) // 2] ^= 0xff
    open(snap, "wb").write(bytes(raw))
    refused_start(tmp, cfg, data, ["journal-%010d.log" % g, "begun by a load, a restore or "
                                   "a failed journal", "losing", "--recover-truncate"])
    r = Run(cfg, tmp, ["--data-dir", data, "--recover-truncate"])
    st = r.call(cmd="status")
    check(st["step"] == 20 and "accepted (--recover-truncate)" in r.text(),
          "accepted: step %s, %s" % (st["step"], r.text()[-300:]))
    r.stop()
    print("  a load's generation out of reach: refused", flush=True)


# ---- part 5: replay ------------------------------------------------------------------------

def flip_middle(path):
    """Damages a snapshot: a byte flipped in its middle (its checksums refuse it)."""
    with open(path, "r+b") as f:
        f.seek(os.path.getsize(path) // 2)
        b = f.read(1)
        f.seek(-1, 1)
        f.write(bytes([b[0] ^ 0xFF]))


def part_gap(tmp):
    # A crash between a snapshot's rename and its journal's creation (here: a start killed
    # at once, its empty journal removed), a start after it, acknowledged commands, then
    # the next snapshot damaged: recovery took the snapshot before, found no journal of
    # its own, and lost every later journal without a word. Now the journal the start
    # began from that snapshot carries the chain on (it continues from its ticks), and a
    # journal missing between two others ends the chain, refused unless
    # --recover-truncate, naming it.
    print("gap: a snapshot without its journal, then the next snapshot damaged", flush=True)
    data = os.path.join(tmp, "gap")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=50)["ok"] and d.call(cmd="attract", x=10, y=10)["ok"]
    d.kill()
    d = Run(cfg, tmp)
    d.kill()
    g = generations(data)[-1]
    journal = os.path.join(data, "journal-%010d.log" % g)
    check(read_journal(journal)[1] == [], "the killed start journaled nothing")
    os.unlink(journal)
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=77)["ok"] and d.call(cmd="set", name="SA", value=33)["ok"]
    assert d.call(cmd="attract", x=30, y=20)["ok"]
    want = d.call(cmd="status", hash=True)
    d.kill()
    check(generations(data)[-1] == g + 1, "the start after the crash began generation %d" % (g + 1))
    both = os.path.join(tmp, "gap-both")
    shutil.copytree(data, both)
    flip_middle(os.path.join(data, "snap-%010d.snap" % (g + 1)))
    comes_back(cfg, tmp, want, "recovered across the missing journal")
    # both snapshots damaged: the chain from the one before meets the missing journal
    flip_middle(os.path.join(both, "snap-%010d.snap" % (g + 1)))
    flip_middle(os.path.join(both, "snap-%010d.snap" % g))
    refused_start(tmp, cfg, both, ["journal-%010d.log is missing" % g, "--recover-truncate",
                                   "1 later journals (from generation %d)" % (g + 1)])
    # the same with the journal before the gap torn at its end: it was cut as the last,
    # and the journals after the gap passed over without a word
    torn = os.path.join(tmp, "gap-torn")
    shutil.copytree(both, torn)
    j1 = os.path.join(torn, "journal-%010d.log" % (g - 1))
    os.truncate(j1, os.path.getsize(j1) - 3)
    refused_start(tmp, cfg, torn, ["journal-%010d.log is missing" % g, "--recover-truncate"])
    r = Run(cfg, tmp, ["--data-dir", both, "--recover-truncate"])
    check(r.call(cmd="status")["step"] == 50 and "is missing" in r.text(),
          "--recover-truncate accepts the loss, and says so: %s" % r.text()[-300:])
    r.stop()
    # a replay of it stops at the gap too, and must not pass for the whole recording's
    # (it exited 0)
    r = Run(cfg, tmp, ["--replay", both, "--rate", "0"], expect_fail=True)
    check(r.proc.returncode == 1 and "is missing" in r.text() and
          "did not reach the recording's end" in r.text(),
          "a replay stopped at a gap: rc %s, %s" % (r.proc.returncode, r.text()[-300:]))
    print("gap: recovered across a missing journal, refused at a gap", flush=True)
    gap_empty_journal(tmp)
    gap_empty_first(tmp)


def part_insist(tmp):
    """A SIGINT again while the daemon stops ends it at once (Ctrl-C twice, as Redis):
    before, it did nothing, and a large world's stop ran its last snapshot whatever the
    operator pressed. Nothing acknowledged is lost: the next start replays the journal.
    A second SIGTERM still waits for the clean stop."""
    print("insist: SIGINT twice ends a stopping daemon at once, losing nothing", flush=True)
    for twice, want_rc in ((signal.SIGINT, -signal.SIGINT), (signal.SIGTERM, 0)):
        data = os.path.join(tmp, "insist-%d" % twice)
        cfg = small(data, mode="lockstep", every=1000000,
                    extra={"arena": {"width": 1024, "height": 1024}})
        d = Run(cfg, tmp)
        assert d.call(cmd="step", n=40)["ok"] and d.call(cmd="attract", x=300, y=200)["ok"]
        want = d.call(cmd="status", hash=True)
        # Again and again while it stops (its last snapshot is of 1024 x 1024): signals
        # sent at once are one to the kernel, which keeps one pending of each.
        t0 = time.time()
        while d.proc.poll() is None and time.time() < t0 + 30:
            d.proc.send_signal(twice)
            time.sleep(0.005)
        rc = d.proc.wait(30)
        d.client.close()
        said = "SIGINT again while stopping" in d.text()
        check(rc == want_rc and said == (twice == signal.SIGINT),
              "%s twice: rc %s (want %s), said %s: %s" %
              (signal.Signals(twice).name, rc, want_rc, said, d.text()[-400:]))
        comes_back(cfg, tmp, want, "after %s twice" % signal.Signals(twice).name)
    print("insist: ended at once by SIGINT twice, clean after SIGTERM twice", flush=True)


def comes_back(cfg, tmp, want, what):
    """A start on cfg's data directory must come back at want's step and hash."""
    r, got = recovered_status(cfg, tmp)
    check(got is not None and (got["step"], got["state_hash"]) ==
          (want["step"], want["state_hash"]), "%s: %s, acknowledged step %s hash %s: %s" %
          (what, got and (got["step"], got["state_hash"]), want["step"], want["state_hash"],
           r.text()[-300:]))
    r.stop()


def gap_empty_first(tmp):
    # A crash while a start wrote its journal's header (its snapshot already on disk)
    # leaves a snapshot whose own journal is empty; the next start continues it. With the
    # snapshot after that damaged, the chain from the first met the empty journal first
    # and was refused as a bad header, even under --recover-truncate. Now it reads on.
    data = os.path.join(tmp, "gap-empty-first")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=30)["ok"]
    d.kill()
    d = Run(cfg, tmp)
    d.kill()
    g = generations(data)[-1]
    os.truncate(os.path.join(data, "journal-%010d.log" % g), 10)
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=40)["ok"] and d.call(cmd="attract", x=20, y=20)["ok"]
    want = d.call(cmd="status", hash=True)
    d.kill()
    check(generations(data)[-1] == g + 1, "the start after the crash began generation %d" % (g + 1))
    flip_middle(os.path.join(data, "snap-%010d.snap" % (g + 1)))
    comes_back(cfg, tmp, want, "recovered across an empty first journal")


def gap_empty_journal(tmp):
    # A crash while a background rotation wrote its journal's header (the journal is made
    # before its snapshot) leaves a journal too short for a header; the start after it
    # begins the next generation from its own snapshot. That snapshot damaged, the chain
    # from the one before met the empty journal and ended there, accepted: the later
    # journal's acknowledged steps and commands were dropped without a word (step 50 for
    # 127). Now it reads on, and the journal the start began continues the empty one:
    # everything acknowledged comes back.
    data = os.path.join(tmp, "gap-empty")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=50)["ok"] and d.call(cmd="attract", x=10, y=10)["ok"]
    d.kill()
    g = generations(data)[-1]
    with open(os.path.join(data, "journal-%010d.log" % (g + 1)), "wb") as f:
        f.write(b"\0" * 10)
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=77)["ok"] and d.call(cmd="set", name="SA", value=33)["ok"]
    assert d.call(cmd="attract", x=30, y=20)["ok"]
    want = d.call(cmd="status", hash=True)
    d.kill()
    last = generations(data)[-1]
    check(last == g + 2, "the start after the crash began generation %d (%d)" % (g + 2, last))
    flip_middle(os.path.join(data, "snap-%010d.snap" % last))
    comes_back(cfg, tmp, want, "recovered across the empty journal")
    print("gap: an empty journal in the middle of the chain passes over nothing", flush=True)


def part_replay(tmp):
    print("replay: a recorded run re-run offline, to a step and to its end", flush=True)
    data = os.path.join(tmp, "rec")
    cfg = small(data, mode="lockstep", every=300)
    d = Run(cfg, tmp)
    hashes = {}
    for k in range(6):
        r = d.call(cmd="step", n=97)
        assert d.call(cmd="attract", x=5 + 9 * k, y=40)["ok"]
        assert d.call(cmd="set", name="SA", value=40 + 5 * k)["ok"]
        # --until stops after what was journaled at its step: these commands included
        hashes[r["step"]] = d.call(cmd="status", hash=True)["state_hash"]
        if k == 2:  # a clean restart in the middle: the chain goes on across it
            check(d.stop() == 0, "a clean stop")
            d = Run(cfg, tmp)
    r = d.call(cmd="step", n=50)
    final = r["state_hash"]
    check(d.stop() == 0, "a clean stop")
    until = sorted(hashes)[3]
    tap = harness.Tap(prefix="PT_", seconds=60)
    r = Run(cfg, tmp, ["--replay", data, "--until", str(until), "--rate", "2000"],
            expect_fail=True, telemetry=True)
    m = re.search(r"replay ended at step (\d+) with state hash ([0-9a-f]{16})", r.text())
    check(r.proc.returncode == 0 and m and int(m.group(1)) == until and
          m.group(2) == hashes[until], "replay --until %d: rc %s, %s (live: %s)" %
          (until, r.proc.returncode, m and m.groups(), hashes[until]))
    blobs = tap.messages("BLOBS")
    check(len(blobs) >= until // 10 - 2 and len(tap.messages("STATUS")) > 0,
          "replay publishes telemetry: %d BLOBS" % len(blobs))
    tap.stop()
    saved = os.path.join(data, "saved", "replay-%d.snap" % until)
    check(os.path.exists(saved), "--until saves " + saved)
    if os.path.exists(saved):
        q = Run(cfg, tmp, ["--restore", saved, "--data-dir", os.path.join(tmp, "after")])
        check(q.call(cmd="status", hash=True)["state_hash"] == hashes[until],
              "the saved replay restores the same hash")
        q.stop()
    r = Run(cfg, tmp, ["--replay", data, "--rate", "0"], expect_fail=True)
    m = re.search(r"replay ended at step (\d+) with state hash ([0-9a-f]{16})", r.text())
    check(r.proc.returncode == 0 and m and m.group(2) == final,
          "replay to the end: %s, live %s" % (m and m.groups(), final))
    # Signals in a replay (server/daemon/sig.h): SIGHUP does nothing (it ended the replay
    # before: its default action), and SIGTERM between two steps 2 s apart ends it within
    # a second, with its log line
    r = Run(cfg, tmp, ["--replay", data, "--rate", "0.5"], expect_fail=None)
    deadline = time.time() + 10
    while time.time() < deadline and "replaying" not in r.text():
        time.sleep(0.05)
    for _ in range(20):
        r.proc.send_signal(signal.SIGHUP)
        time.sleep(0.01)
    time.sleep(0.3)
    check(r.proc.poll() is None, "SIGHUP ended a replay: rc %s" % r.proc.returncode)
    r.proc.send_signal(signal.SIGTERM)
    t0 = time.time()
    r.proc.wait(10)
    check(r.proc.returncode == 0 and time.time() - t0 < 1.0 and
          "replay ended at step" in r.text(), "SIGTERM in a slow replay: rc %s in %.2f s, %s"
          % (r.proc.returncode, time.time() - t0, r.text()[-300:]))
    # and a second daemon cannot take a directory in use
    d = Run(cfg, tmp)
    other = Run(cfg, tmp, expect_fail=True)
    check(other.proc.returncode == 2 and "in use" in other.text(), "a directory in use: " +
          other.text()[-300:])
    d.stop()
    print("replay: the same hashes as live, at a step and at the end", flush=True)


def part_replay_load(tmp):
    """A load begins a generation from the loaded snapshot, with a journal that does not
    continue the one before. --replay stopped there, exit 0, and logged the state before
    the load as the run's end (\"its snapshot unusable\", of a snapshot recovery uses).
    Now the replay loads that snapshot where the live run did and goes on."""
    print("replay_load: a recorded run with a load in it, re-run offline", flush=True)
    data = os.path.join(tmp, "recload")
    cfg = small(data, mode="lockstep", every=300)
    d = Run(cfg, tmp)
    check(d.call(cmd="step", n=30)["ok"] and d.call(cmd="save", name="a")["ok"], "save a")
    check(d.call(cmd="step", n=20)["ok"] and d.call(cmd="attract", x=20, y=20)["ok"],
          "steps and an attractant after the save")
    check(d.call(cmd="load", name="a")["ok"], "load a")
    check(d.call(cmd="set", name="SA", value=35)["ok"] and d.call(cmd="step", n=15)["ok"] and
          d.call(cmd="attract", x=30, y=12)["ok"], "commands after the load")
    r = d.call(cmd="step", n=7)
    final, step = r["state_hash"], r["step"]
    check(d.stop() == 0, "a clean stop")
    r = Run(cfg, tmp, ["--replay", data, "--rate", "0"], expect_fail=True)
    m = re.search(r"replay ended at step (\d+) with state hash ([0-9a-f]{16})", r.text())
    check(r.proc.returncode == 0 and m and int(m.group(1)) == step and m.group(2) == final,
          "replay across a load: rc %s, %s, live step %d hash %s; %s" %
          (r.proc.returncode, m and m.groups(), step, final, r.text()[-400:]))
    print("replay_load: the replay ends at the live run's state", flush=True)


def part_analysis(tmp):
    print("analysis: blob analyses on their own thread replay with the same descriptors",
          flush=True)
    for hz in (0, 60):  # uncapped: each due step waits for the last; capped: skipped
        data = os.path.join(tmp, "an-%d" % hz)
        # Large enough (about 2 ms an analysis) that queries and particle changes often
        # come while one is under way.
        cfg = small(data, rate=2000, extra={"run": {"analysis_thread": "always"},
                                            "arena": {"width": 400, "height": 400},
                                            "telemetry": {"blobs_every": 10, "blobs_hz": hz}})
        cfg["setup"] = [{"cmd": "add_blob", "x": 200, "y": 200, "n": 40000}]
        tap = harness.Tap(prefix="PT_", seconds=30)
        d = Run(cfg, tmp, telemetry=True)
        for k in range(60):  # commands between analyses, and queries that wait for one
            time.sleep(0.02)
            if k % 3 == 0:
                check(d.call(cmd="add_blob", x=40 + 5 * k, y=60, n=50)["ok"], "add_blob")
            elif k % 3 == 1:
                check(d.call(cmd="attract", x=8 + 5 * k, y=12)["ok"], "attract")
            else:
                b = d.call(cmd="blobs")
                check(b["ok"] and b["blobs_step"] == b["step"], "blobs: %s" % b)
        # At least 40 analyses published before the stop, however slow the build: under
        # ASan, in a CI run, the fixed time above gave 39 and 32.
        deadline = time.time() + 20
        while len(tap.messages("BLOBS")) < 45 and time.time() < deadline:
            time.sleep(0.05)
        check(d.call(cmd="save", name="mid")["ok"], "save while analysing")
        time.sleep(0.3)
        check(d.stop() == 0, "a clean stop")
        live = {m["step"]: m for m in tap.messages("BLOBS")}
        tap.stop()
        steps = sorted(live)
        check(len(steps) >= 40 and all(s % 10 == 0 for s in steps),
              "hz %d: %d BLOBS, at multiples of blobs_every: %s" %
              (hz, len(steps), [s for s in steps if s % 10][:5]))
        gaps = [b - a for a, b in zip(steps, steps[1:])]
        if not hz:  # every due step analysed and published: none skipped while one ran
            check(gaps and max(gaps) == 10, "uncapped gaps %s" % sorted(set(gaps))[-3:])
        # the particles a BLOBS message counts are those of the step it describes
        odd = [s for s in steps if live[s]["particles"] !=
               live[s]["strays"] + sum(b["count"] for b in live[s]["blobs"])]
        check(not odd, "hz %d: BLOBS whose particles are not its blobs' and strays' at %s" %
              (hz, odd[:5]))
        tap = harness.Tap(prefix="PT_", seconds=60)
        r = Run(cfg, tmp, ["--replay", data, "--rate", "4000"], expect_fail=True,
                telemetry=True)
        again = {m["step"]: m for m in tap.messages("BLOBS")}
        tap.stop()
        check(r.proc.returncode == 0, "replay: %s" % r.text()[-500:])
        both = [s for s in steps if s in again]
        differ = [s for s in both if (live[s]["blobs"], live[s]["strays"], live[s]["particles"])
                  != (again[s]["blobs"], again[s]["strays"], again[s]["particles"])]
        missing = [s for s in again if s % 10 == 0 and s not in live and s <= steps[-1]]
        check(len(both) >= 0.9 * len(steps) and not differ,
              "hz %d: %d live BLOBS, %d replayed, %d compared, %d differ (first %s)" %
              (hz, len(steps), len(again), len(both), len(differ), differ[:1]))
        if not hz:  # replayed analyses the live run did not publish
            check(not missing, "hz 0: analysed but never published live: %s" % missing[:5])
        print("analysis: blobs_hz %d: %d live analyses from the thread, %d replayed inline, "
              "%d differ, %d unpublished" % (hz, len(steps), len(both), len(differ),
                                            len(missing)), flush=True)


# ---- part 6: hostile files ----------------------------------------------------------------

def part_hostile(tmp):
    print("hostile: snapshots over the limits, planted links, open directories", flush=True)
    data = os.path.join(tmp, "hs")
    d = Run(small(data, mode="lockstep"), tmp)
    for k in range(3):
        assert d.call(cmd="attract", x=10 + 10 * k, y=10)["ok"]
    check(d.call(cmd="save", name="three")["ok"], "save three")
    d.stop()
    snap = os.path.join(data, "saved", "three.snap")
    # a snapshot holding more stimuli than this config's max_stimuli is refused at once,
    # by --restore and by load, changing nothing
    tight = small(mode="lockstep", extra={"commands": {"max_stimuli": 2}})
    r = Run(tight, tmp, ["--restore", snap, "--ignore-config-hash"], expect_fail=True)
    check(r.proc.returncode == 2 and "3 stimuli, more than this config's max_stimuli (2)"
          in r.text(), "--restore over max_stimuli: rc %s, %s" % (r.proc.returncode,
                                                                 r.text()[-300:]))
    data2 = os.path.join(tmp, "hs2")
    cfg2 = small(data2, mode="lockstep", extra={"commands": {"max_stimuli": 2}})
    d = Run(cfg2, tmp)
    shutil.copy(snap, os.path.join(data2, "saved", "three.snap"))
    h0 = d.call(cmd="status", hash=True)["state_hash"]
    r = d.call(cmd="load", name="three", ignore_config_hash=True)
    check(not r["ok"] and r["error"] == "limit_exceeded" and "max_stimuli" in r["message"],
          "load over max_stimuli: %s" % r)
    check(d.call(cmd="status", hash=True)["state_hash"] == h0, "a refused load changed the state")
    few = small(mode="lockstep", extra={"commands": {"max_particles": 500}})
    few["setup"][0]["n"] = 100
    r = Run(few, tmp, ["--restore", snap, "--ignore-config-hash"], expect_fail=True)
    check(r.proc.returncode == 2 and "600 particles, more than this config's max_particles "
          "(500)" in r.text(), "--restore over max_particles: %s" % r.text()[-300:])
    # a link planted where a save writes its temporary: the save writes its own file, and
    # what the link points at is untouched
    victim = os.path.join(tmp, "victim")
    with open(victim, "w") as f:
        f.write("precious\n")
    os.symlink(victim, os.path.join(data2, "saved", "planted.snap.tmp"))
    r = d.call(cmd="save", name="planted")
    check(r["ok"], "save next to a planted link: %s" % r)
    check(open(victim).read() == "precious\n", "the save wrote through a planted link")
    check(not os.path.islink(os.path.join(data2, "saved", "planted.snap")),
          "the saved snapshot is a file of its own")
    # the same for the next generation's journal, planted before a rotation
    gens = sorted(f for f in os.listdir(data2) if f.startswith("journal-"))
    nxt = int(gens[-1][8:18]) + 1
    os.symlink(victim, os.path.join(data2, "journal-%010d.log" % nxt))
    assert d.call(cmd="step", n=3100)["ok"]  # past snapshot_every_steps: a new generation
    time.sleep(0.5)
    check(open(victim).read() == "precious\n", "the journal wrote through a planted link")
    st = d.call(cmd="status")
    check(st["ok"], "the daemon still serves: %s" % st)
    d.stop()
    # a data directory other users may write to is refused, naming the remedy
    for mode, who in ((0o777, "every user"), (0o770, "its group")):
        os.chmod(data2, mode)
        r = Run(cfg2, tmp, expect_fail=True)
        check(r.proc.returncode == 2 and ("writable by %s (mode %04o)" % (who, mode)) in r.text()
              and "chmod go-w" in r.text(), "mode %o: %s" % (mode, r.text()[-300:]))
    os.chmod(data2, 0o700)
    # --replay: not of a directory a daemon is writing, not past the recording's end,
    # and not over max_saved
    d = Run(cfg2, tmp)
    step = d.call(cmd="step", n=20)["step"]
    r = Run(cfg2, tmp, ["--replay", data2, "--rate", "0"], expect_fail=True)
    check(r.proc.returncode == 2 and "in use by a running physarumd" in r.text(),
          "--replay of a directory in use: %s" % r.text()[-300:])
    d.stop()
    r = Run(cfg2, tmp, ["--replay", data2, "--rate", "0", "--until",
                                str(step + 1000)], expect_fail=True)
    check(r.proc.returncode == 1 and ("the recording ends at step %d, before --until %d"
                                      % (step, step + 1000)) in r.text() and
          not os.path.exists(os.path.join(data2, "saved", "replay-%d.snap" % (step + 1000))),
          "--until past the end: rc %s, %s" % (r.proc.returncode, r.text()[-300:]))
    full = small(data2, mode="lockstep", extra={"commands": {"max_stimuli": 2},
                                                "persistence": {"max_saved": 2}})  # 2 saved
    r = Run(full, tmp, ["--replay", data2, "--rate", "0", "--until", "5"], expect_fail=True)
    check(r.proc.returncode == 2 and "max_saved" in r.text(),
          "--until over max_saved: rc %s, %s" % (r.proc.returncode, r.text()[-300:]))
    part_hostile_more(tmp, data2, cfg2)
    print("hostile: limits, links, open directories and replays refused", flush=True)


def part_hostile_more(tmp, data2, cfg2):
    # a section's own count is checked before anything is built: 100,000 full-lattice
    # attractants under a header saying 1 (before, 200,000 took 3.4 GB and 17 s first)
    d = Run(small(os.path.join(tmp, "hs3"), mode="lockstep"), tmp)
    assert d.call(cmd="attract", x=32, y=32, radius=200)["ok"]
    check(d.call(cmd="save", name="one")["ok"], "save one")
    d.stop()
    one = os.path.join(tmp, "hs3", "saved", "one.snap")
    raw = open(one, "rb").read()
    stim = [raw[a:a + n] for tag, a, n in snapshot_sections(one) if tag == "STIM"][0]
    many = os.path.join(tmp, "many.snap")
    open(many, "wb").write(reseal(raw, {"STIM": stimulus_copies(stim, 100000)}, stimuli=1))
    t0 = time.time()
    r = Run(small(mode="lockstep"), tmp, ["--restore", many, "--ignore-config-hash"],
            expect_fail=True)
    took = time.time() - t0
    check(r.proc.returncode == 2 and "100000 stimuli, the header says 1" in r.text()
          and took < 2, "STIM's count over the header's: rc %s in %.1f s, %s" %
          (r.proc.returncode, took, r.text()[-300:]))
    # and a snapshot whose stimuli cover more than the config allows
    r = Run(small(mode="lockstep", extra={"commands": {"max_stimulus_lattices": 0.5}}), tmp,
            ["--restore", one, "--ignore-config-hash"], expect_fail=True)
    check(r.proc.returncode == 2 and "the stimuli cover 4096 cells, overlaps counted; this "
          "config allows 2048" in r.text(), "stimuli over max_stimulus_lattices: %s" %
          r.text()[-300:])
    # an arena larger than the config's is refused, naming both, and so is a thin one of
    # no more cells, whose bordered grids are larger
    big = small(os.path.join(tmp, "hs4"), mode="lockstep", extra={"arena": {"width": 96}})
    thin = small(os.path.join(tmp, "hs5"), mode="lockstep",
                 extra={"arena": {"width": 16, "height": 256}})
    thin["setup"] = [{"cmd": "add_blob", "x": 8, "y": 128, "n": 100}]
    for cfg, name, text in (
            (big, "big", "its 96x64 arena has more cells than this config's (64x64)"),
            (thin, "thin", "its 16x256 arena, with the 33-cell border every grid has on "
             "each side, takes more memory than this config's (64x64)")):
        d = Run(cfg, tmp)
        check(d.call(cmd="save", name=name)["ok"], "save " + name)
        d.stop()
        snap = os.path.join(cfg["persistence"]["dir"], "saved", name + ".snap")
        r = Run(small(mode="lockstep"), tmp, ["--restore", snap, "--ignore-config-hash"],
                expect_fail=True)
        check(r.proc.returncode == 2 and text in r.text(),
              "a %s arena: %s" % (name, r.text()[-300:]))
    # a data directory that is another user's link; a FIFO for a lock; a replay of a
    # directory others may write to, or with a planted saved/ link
    link = os.path.join(tmp, "theirs")
    os.symlink(data2, link)
    os.lchown(link, 65534, 65534)
    r = Run(small(link, mode="lockstep"), tmp, expect_fail=True)
    check(r.proc.returncode == 2 and "is a symbolic link of uid 65534" in r.text(),
          "another user's link as the data directory: %s" % r.text()[-300:])
    lock = os.path.join(data2, "lock")
    os.unlink(lock)
    os.mkfifo(lock)
    t0 = time.time()
    r = Run(cfg2, tmp, expect_fail=True)
    check(r.proc.returncode == 2 and "lock\" is not a regular file" in r.text(),
          "a FIFO for the lock, daemon: %s" % r.text()[-300:])
    r = Run(cfg2, tmp, ["--replay", data2, "--rate", "0"], expect_fail=True)
    check(r.proc.returncode == 2 and "lock\" is not a regular file" in r.text() and
          time.time() - t0 < 10, "a FIFO for the lock, replay: %s" % r.text()[-300:])
    os.unlink(lock)
    os.chmod(data2, 0o777)
    r = Run(cfg2, tmp, ["--replay", data2, "--rate", "0"], expect_fail=True)
    check(r.proc.returncode == 2 and "writable by every user" in r.text(),
          "--replay of a directory others may write: %s" % r.text()[-300:])
    os.chmod(data2, 0o700)
    # a replay makes the lock it holds when there is none: no daemon starts beside it
    r = Run(cfg2, tmp, ["--replay", data2, "--rate", "50"], expect_fail=None)
    time.sleep(1.0)
    other = Run(cfg2, tmp, expect_fail=True)
    check(other.proc.returncode == 2 and "in use by another physarumd" in other.text(),
          "a daemon beside a replay without a lock: %s" % other.text()[-300:])
    # interrupted before --until: exit 1, nothing saved
    r.proc.send_signal(signal.SIGTERM)
    r.proc.wait(20)
    q = Run(cfg2, tmp, ["--replay", data2, "--rate", "50", "--until", "100000"],
            expect_fail=None)
    time.sleep(1.0)
    q.proc.send_signal(signal.SIGINT)
    q.proc.wait(20)
    check(q.proc.returncode == 1 and "interrupted at step" in q.text() and not
          os.path.exists(os.path.join(data2, "saved", "replay-100000.snap")),
          "an interrupted --until: rc %s, %s" % (q.proc.returncode, q.text()[-300:]))
    part_far_journal(tmp)


def mark_record(ticks, step):
    """A journal MARK record at ticks, sealed as msgs/SNAPSHOT.md says."""
    body = struct.pack("<BQQIH", 3, ticks, step, 0, 0) + struct.pack("<I", 0)
    n = struct.pack("<I", len(body))
    return n + struct.pack("<I", zlib.crc32(n + body)) + body


def part_far_journal(tmp):
    # A journal whose last record lies 50 million steps on: recovery says so at once, then
    # how far it got every 5 s, and SIGTERM ends it (before, not a word: the daemon just
    # never came up)
    data = os.path.join(tmp, "far")
    cfg = small(data, mode="lockstep")
    d = Run(cfg, tmp)
    assert d.call(cmd="step", n=100)["ok"]
    d.stop()
    last = sorted(f for f in os.listdir(data) if f.startswith("journal-"))[-1]
    path = os.path.join(data, last)
    head, recs, good = read_journal(path)
    at = recs[-1]["ticks"] if recs else head["base_ticks"]
    with open(path, "r+b") as f:
        f.truncate(good)
        f.seek(good)
        f.write(mark_record(at + 50000000, 0))
    r = Run(cfg, tmp, expect_fail=None)
    deadline = time.time() + 15
    while time.time() < deadline and "recovery: tick" not in r.text():
        time.sleep(0.2)
    said = r.text()
    r.proc.send_signal(signal.SIGTERM)
    t0 = time.time()
    r.proc.wait(10)
    far, base = at + 50000000, head["base_ticks"]
    check("over %d steps (tick %d to %d)" % (far - base, base, far) in said and
          "recovery: tick" in said and "steps/s, about" in said and time.time() - t0 < 5,
          "a journal 50 million steps long: %s" % said[-600:])


# ---- part 4: a full disk ------------------------------------------------------------------

def tmpfs(mnt, options):
    """Mounts a tmpfs at mnt (made here) with options; False, a failure noted, if it cannot."""
    os.makedirs(mnt, exist_ok=True)
    if subprocess.call(["mount", "-t", "tmpfs", "-o", options, "tmpfs", mnt]) != 0:
        check(False, "cannot mount a tmpfs (run inside unshare -m, as root)")
        return False
    return True


def part_disk(tmp):
    print("disk: a 3 MiB tmpfs filled up", flush=True)
    mnt = os.path.join(tmp, "disk")
    if not tmpfs(mnt, "size=3m"):
        return
    try:
        data = os.path.join(mnt, "data")
        cfg = small(data, mode="lockstep", extra={"commands": {
            "max_message_bytes": 4096, "max_stimuli_per_client": 1000,
            "max_stimulus_lattices": 4096, "max_stimulus_lattices_per_client": 4096}})
        tap = harness.Tap(prefix="PT_", seconds=60)
        d = Run(cfg, tmp, telemetry=True)
        assert d.call(cmd="step", n=50)["ok"]
        assert d.call(cmd="attract", x=20, y=20)["ok"]
        good = d.call(cmd="save", name="before")
        check(good["ok"], good)
        h_ok = d.call(cmd="status", hash=True)["state_hash"]
        fill_but(mnt, 0)
        r = d.call(cmd="save", name="after")
        check(not r["ok"] and r["error"] == "io_error", "save on a full disk: %s" % r)
        check(not os.path.exists(os.path.join(data, "saved", "after.snap")) and
              not os.path.exists(os.path.join(data, "saved", "after.snap.tmp")),
              "a failed save left a file behind")
        refused, oks = None, 0
        poly = [[1 + i % 60, 1 + (i * 7) % 60] for i in range(64)]
        for i in range(400):
            r = d.call(cmd="irradiate", shape="polygon", points=poly, weight=0.5)
            if not r["ok"]:
                refused = r
                break
            oks += 1
            h_ok = d.call(cmd="status", hash=True)["state_hash"]
        check(refused and refused["error"] == "io_error" and "journal" in refused["message"],
              "commands on a full disk: %s after %d" % (refused, oks))
        st = d.call(cmd="status", hash=True)
        check(st["ok"] and st["persistence_error"], "status reports the error: %s" % st)
        check("persistence:" in d.text(), "the log reports the error")
        try:
            m = tap.wait_for("STATUS", lambda m: m["persistence_error"] != "", timeout=5)
            check(m["durable_step"] == 50 and m["last_snapshot"].startswith("snap-"),
                  "STATUS: %s" % m)
        except AssertionError as e:
            check(False, "STATUS reports the journal's error: %s" % e)
        tap.stop()
        r = d.call(cmd="step", n=10)  # its marker could not be made durable either
        check(not r["ok"] and r["error"] == "io_error", "a step on a full disk: %s" % r)
        for q in ("status", "list", "blobs", "get"):
            check(d.call(cmd=q)["ok"], "the daemon keeps serving %s" % q)
        h_last = d.call(cmd="status", hash=True)["state_hash"]
        check(h_last == h_ok, "refused commands changed the state")
        # room again: commands are taken again, and the error is gone
        os.unlink(os.path.join(mnt, "fill"))
        r = d.call(cmd="set", name="SA", value=33)
        check(r["ok"], "a command once the disk has room: %s" % r)
        st = d.call(cmd="status", hash=True)
        check(st["persistence_error"] == "", "the error stays: %s" % st["persistence_error"])
        h_last = st["state_hash"]
        d.kill()
        # nothing written before is damaged: the saved snapshot reads, and the directory
        # recovers to the last acknowledged state
        snapshot_sections(os.path.join(data, "saved", "before.snap"))
        r = Run(cfg, tmp)
        h = r.call(cmd="status", hash=True)["state_hash"]
        check(h == h_last, "recovered after the full disk: %s, last acknowledged %s" %
              (h, h_last))
        r.stop()
        print("disk: save refused with io_error, commands refused after %d, recovered" % oks,
              flush=True)
    finally:
        subprocess.call(["umount", mnt])


def fill_but(mnt, room):
    """Fills the tmpfs at mnt but for `room` bytes; returns the filler's path."""
    fill = os.path.join(mnt, "fill")
    with open(fill, "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError:
            pass
    os.truncate(fill, max(0, os.path.getsize(fill) - room))
    return fill


def journals(data):
    return sorted(n for n in os.listdir(data) if n.startswith("journal-"))


def journals_past_snapshots(data):
    """The journals of generations newer than the newest snapshot on disk."""
    snaps = [int(n[5:15]) for n in os.listdir(data) if re.fullmatch(r"snap-\d{10}\.snap", n)]
    newest = max(snaps, default=0)
    return [n for n in journals(data) if int(n[8:18]) > newest]


def part_snapshot_fails(tmp):
    """Room for the journal's records but not for a snapshot (600 KB of world, 300 KB
    free): each generation begun while snapshots failed added a journal continuing the one
    before, and none went, so files and the replay grew for as long as that lasted. Now
    the snapshot after a failed one is written first (no journal without it), and once the
    journal holds 4 generations' worth (steps here) it takes no commands, free-running no
    records; a snapshot written later begins afresh, and nothing acknowledged is lost."""
    print("snapshot_fails: room for records, not for a snapshot", flush=True)
    mnt = os.path.join(tmp, "snapfail")
    if not tmpfs(mnt, "size=4m"):
        return
    try:
        big = {"arena": {"width": 256, "height": 256}, "commands": {"max_message_bytes": 4096},
               "persistence": {"keep": 2}}
        data = os.path.join(mnt, "lockstep")
        cfg = small(data, mode="lockstep", every=100, extra=big)
        d = Run(cfg, tmp)
        check(d.call(cmd="step", n=10)["ok"], "a first step")
        fill = fill_but(mnt, 300 << 10)
        live, refused = None, None
        for _ in range(30):  # 1,500 steps: 15 generations' worth
            r = d.call(cmd="step", n=50)
            if not r["ok"]:
                refused = r
                break
            live = d.call(cmd="status", hash=True)
            r = d.call(cmd="set", name="SA", value=20 + len(journals(data)))
            if not r["ok"]:
                refused = r
                break
            live = d.call(cmd="status", hash=True)
        files = journals_past_snapshots(data)
        check(len(files) <= 1, "journals while snapshots fail: %s of %s" %
              (files, sorted(os.listdir(data))))
        check(refused is not None and refused["error"] == "io_error" and
              refused["message"].startswith("journal closed") and
              "No space left" in refused["message"],
              "a step once the journal holds 4 generations' worth: %s" % refused)
        check(live is not None and 500 <= live["step"] <= 600,
              "the journal closed at step %s, 4 x 100 steps after the failed snapshot's"
              % (live and live["step"]))
        st = d.call(cmd="status", hash=True)
        check(st["persistence_error"].startswith("journal closed") and
              "No space left" in st["persistence_error"] and
              st["state_hash"] == live["state_hash"],
              "status: %s" % st["persistence_error"])
        for q in ("status", "list", "blobs", "get"):
            check(d.call(cmd=q)["ok"], "the daemon keeps serving %s" % q)
        # killed, and started again on the full disk: it serves the recovered world and
        # refuses what the journal would take (the start failed, no room for its snapshot)
        d.kill()
        d, up = recovered_status(cfg, tmp)
        check(up is not None and (up["step"], up["state_hash"]) ==
              (live["step"], live["state_hash"]) and "No space left" in up["persistence_error"],
              "a restart on the full disk: %s, acknowledged %s: %s" %
              (up and (up["step"], up["state_hash"], up["persistence_error"]),
               (live["step"], live["state_hash"]), d.text()[-300:]))
        if up is None:
            os.unlink(fill)
            d = Run(cfg, tmp)
        else:
            r = d.call(cmd="step", n=1)
            check(not r["ok"] and r["error"] == "io_error" and "No space left" in r["message"],
                  "a step after a restart on the full disk: %s" % r)
            check(d.call(cmd="status", hash=True)["state_hash"] == live["state_hash"],
                  "the refused step changed nothing")
            os.unlink(fill)
        deadline = time.time() + 15
        while time.time() < deadline and d.call(cmd="status")["persistence_error"]:
            time.sleep(0.2)
        check(d.call(cmd="status")["persistence_error"] == "", "no snapshot once there is room")
        check(d.call(cmd="step", n=7)["ok"] and d.call(cmd="attract", x=40, y=40)["ok"],
              "commands once a snapshot was written")
        live = d.call(cmd="status", hash=True)
        d.kill()
        r, up = recovered_status(cfg, tmp)
        check(up is not None and up["state_hash"] == live["state_hash"] and
              up["step"] == live["step"],
              "recovered %s, acknowledged %s" % (up and (up["step"], up["state_hash"]),
                                                 (live["step"], live["state_hash"])))
        if up is not None:
            r.stop()
        print("snapshot_fails: lockstep: %d journals, closed at step %d" %
              (len(files), live["step"]), flush=True)
    finally:
        subprocess.call(["umount", mnt])
    if not tmpfs(mnt, "size=4m"):
        return
    try:
        part_snapshot_fails_running(tmp, mnt, big)
    finally:
        subprocess.call(["umount", mnt])


def part_snapshot_fails_running(tmp, mnt, big):
    """Free-running, the closed journal takes no record: its size stays while the model
    steps on, and recovery after a later snapshot comes back past it."""
    data = os.path.join(mnt, "running")
    cfg = small(data, mode="running", rate=2000, every=500, extra=big)
    d = Run(cfg, tmp)
    time.sleep(0.5)  # the first generations' snapshots
    fill = fill_but(mnt, 300 << 10)
    deadline = time.time() + 20
    while time.time() < deadline and not d.call(cmd="status")["persistence_error"].startswith("journal"):
        time.sleep(0.1)
    # The last records' sync (everysec: at most a second after them; under the
    # sanitizers 0.5 s was once not enough, and the durable step moved on from 2710 to
    # the last record's 2962 during the check below): until it stays for 1.2 s.
    a = d.call(cmd="status")
    while time.time() < deadline:
        time.sleep(1.2)
        was, a = a, d.call(cmd="status")
        if a["durable_step"] == was["durable_step"]:
            break
    time.sleep(1.5)
    b = d.call(cmd="status")
    check(a["persistence_error"].startswith("journal closed"), "closed: %s" % a["persistence_error"])
    check(b["step"] > a["step"] + 1000 and b["journal_bytes"] == a["journal_bytes"] and
          b["durable_step"] == a["durable_step"],
          "free-running with a closed journal: steps %d -> %d, journal %d -> %d bytes, "
          "durable step %d -> %d" % (a["step"], b["step"], a["journal_bytes"],
                                     b["journal_bytes"], a["durable_step"], b["durable_step"]))
    check(not d.call(cmd="attract", x=9, y=9)["ok"], "a command into a closed journal")
    check(len(journals_past_snapshots(data)) <= 1, "journals: %s" % sorted(os.listdir(data)))
    os.unlink(fill)
    deadline = time.time() + 15
    while time.time() < deadline and d.call(cmd="status")["persistence_error"]:
        time.sleep(0.2)
    healed = d.call(cmd="status")
    check(healed["persistence_error"] == "" and healed["durable_step"] > b["step"],
          "a snapshot once there is room: %s" % healed)
    check(d.call(cmd="attract", x=9, y=9)["ok"], "a command once a snapshot was written")
    d.kill()
    silent_gap(tmp, cfg, data, a["durable_step"], b["step"])
    r, up = recovered_status(cfg, tmp)
    check(up is not None and up["step"] >= healed["durable_step"],
          "recovered at %s, durable %s" % (up and up["step"], healed["durable_step"]))
    if up is not None:
        r.stop()
    print("snapshot_fails: running: closed at step %d, %d steps later the journal the same"
          % (a["step"], b["step"] - a["step"]), flush=True)
    # A clean stop after the journal went silent: with room again, its last snapshot keeps
    # the world to the step it stopped at (it came back at the journal's last record).
    data = os.path.join(mnt, "stop")
    cfg = small(data, mode="running", rate=2000, every=500, extra=big)
    d = Run(cfg, tmp)
    time.sleep(0.5)
    fill = fill_but(mnt, 300 << 10)
    deadline = time.time() + 20
    while time.time() < deadline and not d.call(cmd="status")["persistence_error"].startswith("journal"):
        time.sleep(0.1)
    time.sleep(0.5)
    os.unlink(fill)
    d.stop()
    m = re.findall(r"stopped at step (\d+), state hash ([0-9a-f]+)", d.text())
    r, up = recovered_status(cfg, tmp)
    got = re.findall(r"resumed at step (\d+) with state hash ([0-9a-f]+)", r.text())
    check(m and got and got[-1] == m[-1],
          "a clean stop after a silent journal: stopped at %s, resumed at %s" %
          (m and m[-1], got and got[-1]))
    if up is not None:
        r.stop()


def silent_gap(tmp, cfg, data, closed_at, silent_to):
    """The snapshot that ended a silent stretch damaged (in a copy): no chain reaches past
    the stretch, whose journal ends where it closed (closed_at) and the next, not
    continuing it, begins where the snapshot was written. The start is refused at once,
    and --recover-truncate comes back where the journal closed. Before, recovery fell back
    to the snapshot before, replayed every step of the stretch (as long as the outage
    lasted: 8 s silent, 12 s to the refusal) up to the damaged snapshot, then refused, or,
    under --recover-truncate, went on from that unrecorded state past silent_to."""
    copy = os.path.join(tmp, "silent-gap")
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns("lock"))
    snap = os.path.join(copy, "snap-%010d.snap" % max(
        int(n[5:15]) for n in os.listdir(copy) if re.fullmatch(r"snap-\d{10}\.snap", n)))
    raw = bytearray(open(snap, "rb").read())
    raw[len(raw) // 2] ^= 0xff
    open(snap, "wb").write(bytes(raw))
    refused_start(tmp, cfg, copy, ["begun by a load, a restore or a failed journal", "losing",
                                   "--recover-truncate"])
    r = Run(cfg, tmp, ["--data-dir", copy, "--recover-truncate"])
    m = re.search(r"resumed at step (\d+)", r.text())
    check(m and int(m.group(1)) == closed_at,
          "a silent stretch's snapshot damaged, --recover-truncate resumed at %s: the journal "
          "closed at %d, the stretch ran past %d" % (m and m.group(1), closed_at, silent_to))
    r.stop()
    shutil.rmtree(copy, ignore_errors=True)


def part_load_no_journal(tmp):
    """A load whose snapshot is written but whose journal cannot be made (a tmpfs with one
    inode left): the load is refused and the world put back, and the snapshot it wrote
    must go too. It stayed: the restart took it, the newest snapshot, and came back at the
    refused load's world, losing every acknowledged command and step after it."""
    print("load_no_journal: a load whose journal cannot be created", flush=True)
    mnt = os.path.join(tmp, "inodes")
    if not tmpfs(mnt, "size=16m,nr_inodes=64"):
        return
    try:
        data = os.path.join(mnt, "data")
        cfg = small(data, mode="lockstep")
        d = Run(cfg, tmp)
        check(d.call(cmd="step", n=20)["ok"] and d.call(cmd="save", name="x")["ok"], "save x")
        check(d.call(cmd="step", n=20)["ok"] and d.call(cmd="attract", x=10, y=10)["ok"],
              "step, attract")
        n = 0
        while True:  # every inode but one: the load's snapshot takes it
            try:
                open(os.path.join(mnt, "f%d" % n), "w").close()
                n += 1
            except OSError:
                break
        os.unlink(os.path.join(mnt, "f0"))
        r = d.call(cmd="load", name="x")
        check(not r["ok"] and r["error"] == "io_error" and "journal" in r["message"],
              "a load without room for its journal: %s" % r)
        check(not os.path.exists(os.path.join(data, "snap-0000000002.snap")),
              "the refused load left its snapshot: %s" % sorted(os.listdir(data)))
        check(d.call(cmd="set", name="SA", value=33)["ok"] and
              d.call(cmd="step", n=5)["ok"], "commands after the refused load")
        live = d.call(cmd="status", hash=True)
        d.kill()
        for k in range(1, n):
            os.unlink(os.path.join(mnt, "f%d" % k))
        r = Run(cfg, tmp)
        got = r.call(cmd="status", hash=True)
        check(got["step"] == live["step"] and got["state_hash"] == live["state_hash"],
              "after a refused load: recovered step %s hash %s, acknowledged step %s hash %s"
              % (got["step"], got["state_hash"], live["step"], live["state_hash"]))
        r.stop()
    finally:
        subprocess.call(["umount", mnt])


def part_barrier(tmp):
    """The barrier is a thing of connections, like queued steps: its membership is in no
    snapshot, and its requests were journaled. A barrier_leave after a generation began
    (its join before it) was refused on replay, so the directory could not be recovered
    after a kill -9 without --recover-truncate; a join replayed made a member that no
    client was behind, holding every other client's step up."""
    print("barrier: join, steps across a generation, leave; kill -9", flush=True)
    data = os.path.join(tmp, "barrier")
    cfg = small(data, mode="lockstep", every=10)
    d = Run(cfg, tmp)
    check(d.call(cmd="barrier_join")["ok"], "barrier_join")
    r = d.call(cmd="barrier_step", n=15, commands=[{"cmd": "attract", "x": 9, "y": 9}])
    check(r["ok"], "barrier_step: %s" % r)
    check(d.call(cmd="barrier_leave")["ok"], "barrier_leave")
    check(d.call(cmd="set", name="SA", value=33)["ok"], "set")
    check(d.call(cmd="barrier_join")["ok"], "barrier_join again")
    live = d.call(cmd="status", hash=True)
    d.kill()
    r, up = recovered_status(cfg, tmp, name="other")
    check(up is not None and up["state_hash"] == live["state_hash"],
          "recovered after a barrier across generations: %s; %s" %
          (up and up["state_hash"], r.text()[-400:]))
    if up is not None:
        check(up["barrier_members"] == 0, "a member no client is behind: %s" % up)
        st = r.call(cmd="step", n=2)
        check(st["ok"], "another client's step after the restart: %s" % st)
        r.stop()


def part_journal_cap(tmp):
    """A flood of journaled commands (no-op sets with 60 KB ids, paused) against a 1 MiB
    max_journal_mib: a rotation waits for the snapshot before it, and the journal reached
    3.9 MB behind the writer; now the loop waits for the writer at twice the cap."""
    print("journal_cap: 2,400 commands of 60 KB against max_journal_mib 1", flush=True)
    data = os.path.join(tmp, "cap")
    cfg = small(data, mode="paused", extra={"persistence": {"max_journal_mib": 1, "keep": 2}})
    r = Run(cfg, tmp)
    try:
        import msgpack
        pk = msgpack.packb({"cmd": "set", "name": "SA", "value": 90, "id": "x" * 60000})
        peak = 0
        for _ in range(300):
            for _ in range(8):
                r.client.send_raw(pk)
            for _ in range(8):
                check(r.client.recv(timeout=20)["ok"], "a no-op set refused")
            peak = max(peak, r.call(cmd="status")["journal_bytes"])
        print(f"journal_cap: the largest journal seen {peak} bytes", flush=True)
        check(peak <= 2 * (1 << 20) + 16 * 61000,
              f"the journal reached {peak} bytes, against a cap of 1 MiB")
    finally:
        r.stop()


def check_config(path, *args):
    p = subprocess.run([PHYSARUMD, "--check-config", path] + list(args), capture_output=True,
                       text=True, timeout=60)
    return p.returncode, p.stdout + p.stderr


def listing(d):
    return sorted((n, os.stat(os.path.join(d, n)).st_mtime_ns, os.stat(os.path.join(d, n)).st_size)
                  for n in os.listdir(d))


def part_check_config(tmp):
    """--check-config looks at the data directory too, changing nothing in it: whether a
    daemon could persist there, and whether its newest snapshot is of this config."""
    base = os.path.join(tmp, "checkcfg")
    os.mkdir(base, 0o700)
    data = os.path.join(base, "data")
    path = os.path.join(base, "c.json")
    with open(path, "w") as f:
        json.dump(small(data), f)
    rc, out = check_config(path)
    check(rc == 0 and "will make it" in out and not os.path.exists(data),
          "absent data dir: valid, to be made, and not made: %d %s" % (rc, out))
    with open(os.path.join(base, "deep.json"), "w") as f:
        json.dump(small(os.path.join(base, "no", "data")), f)
    rc, out = check_config(os.path.join(base, "deep.json"))
    check(rc == 2 and "its parent" in out and base + "/no" in out,
          "absent parent: refused naming it: %d %s" % (rc, out))
    os.mkdir(data, 0o700)
    os.chmod(data, 0o777)
    rc, out = check_config(path)
    check(rc == 2 and "writable by every user" in out, "mode 0777 refused: %d %s" % (rc, out))
    os.chmod(data, 0o700)
    r = Run(small(data), base)
    rc, out = check_config(r.path)
    check(rc == 0 and "of this config" in out and "in use by a running physarumd" in out,
          "beside its daemon: valid, the directory in use: %d %s" % (rc, out))
    r.stop()
    before = listing(data)
    rc, out = check_config(r.path)
    check(rc == 0 and "of this config" in out and "in use" not in out,
          "after it: valid: %d %s" % (rc, out))
    other = small(data)
    other["seed"] = 6
    with open(path, "w") as f:
        json.dump(other, f)
    rc, out = check_config(path)
    check(rc == 2 and "of another config" in out and "--ignore-config-hash" in out,
          "another config: refused: %d %s" % (rc, out))
    rc, out = check_config(path, "--ignore-config-hash")
    check(rc == 0 and "of another config" in out, "--ignore-config-hash: valid: %d %s" % (rc, out))
    check(listing(data) == before, "the checks changed nothing in the data directory")
    with open(path, "w") as f:
        json.dump(small(data), f)
    # what the start refuses, the check refuses: a lock that is no regular file of its
    # own, a saved/ that check_dir refuses, journals without a snapshot (each was valid)
    lock, saved = os.path.join(data, "lock"), os.path.join(data, "saved")
    os.rename(lock, lock + ".away")
    for make, says in [(os.mkfifo, "not a regular file"), (os.mkdir, "not a regular file"),
                       (lambda p: os.symlink(lock + ".away", p), "symbolic links")]:
        make(lock)
        rc, out = check_config(path)
        check(rc == 2 and says in out, "a lock like that (%s) refused: %d %s" % (says, rc, out))
        os.rmdir(lock) if os.path.isdir(lock) and not os.path.islink(lock) else os.unlink(lock)
    os.rename(lock + ".away", lock)
    os.chmod(saved, 0o777)
    rc, out = check_config(path)
    check(rc == 2 and "saved\" is writable by every user" in out,
          "saved/ mode 0777 refused: %d %s" % (rc, out))
    os.chmod(saved, 0o700)
    snaps = [n for n in os.listdir(data) if n.startswith("snap-")]
    for n in snaps:
        os.rename(os.path.join(data, n), os.path.join(base, n))
    rc, out = check_config(path)
    check(rc == 2 and "but no snapshot" in out, "journals alone refused: %d %s" % (rc, out))
    for n in snaps:
        os.rename(os.path.join(base, n), os.path.join(data, n))
    rc, out = check_config(path)
    check(rc == 0, "put back: valid again: %d %s" % (rc, out))


def part_schedule(tmp):
    """A lockstep world at a scheduled reset's step runs it between steps (the loop's
    paused schedule): a restart replays it there. Before, the replay ran it only at a
    record whose schedule index was past the world's, and the reset takes the index back:
    the mark after it said step 0 where the replay was at step 3, and the start was
    refused as another run."""
    data = os.path.join(tmp, "sched")
    cfg = small(data, mode="lockstep")
    cfg["schedule"] = [{"step": 0, "cmd": "attract", "x": 20, "y": 20},
                       {"step": 3, "cmd": "reset"}]
    d = Run(cfg, tmp)
    check(d.call(cmd="step", n=3)["ok"], "step 3")
    deadline = time.time() + 5
    while d.call(cmd="status")["step"] != 0 and time.time() < deadline:
        time.sleep(0.05)  # the reset runs in the loop, after the step's reply
    check(d.call(cmd="set", name="RA", value=30)["ok"], "set after the scheduled reset")
    check(d.call(cmd="step", n=2)["ok"], "step 2 more")
    live = d.call(cmd="status", hash=True)
    d.stop()
    r = Run(cfg, tmp, expect_fail=None)
    deadline = time.time() + 20
    up = None
    r.client = Client(r.endpoint, "tester")
    while up is None and time.time() < deadline and r.proc.poll() is None:
        try:
            up = ask(r.client, timeout=0.5, cmd="status", hash=True)
        except TimeoutError:
            pass
    check(up is not None and up["step"] == live["step"] == 2 and
          up["state_hash"] == live["state_hash"],
          "a scheduled reset recovered: live %s, recovered %s: %s" %
          (live.get("state_hash"), up and up.get("state_hash"), r.text()[-600:]))
    r.stop()


def recovered_status(cfg, tmp, name="tester"):
    """Starts a daemon on cfg's data directory and returns it and its first status (with
    the hash, asked as client `name`), or None if it did not come up."""
    r = Run(cfg, tmp, expect_fail=None)
    r.client = Client(r.endpoint, name)
    deadline, up = time.time() + 20, None
    while up is None and time.time() < deadline and r.proc.poll() is None:
        try:
            up = ask(r.client, timeout=0.5, cmd="status", hash=True)
        except TimeoutError:
            pass
    return r, up


def part_schedule_in_step(tmp):
    """A scheduled reset due inside a lockstep request (a `step` of 20 over the reset's
    step 10; a barrier round at it) answers the request: the world waits at step 0 for a
    request, as after any reset, and a kill -9 right after the reply comes back at that
    state. Before, the new world took one step more that nothing asked for and no record
    covered: the reply said step 0, the world was at 1, the restart came back at 0, and
    the next `step` gave two hashes (the twin's and the recovered world's)."""
    for how in ("step", "barrier"):
        print("schedule_in_step: a scheduled reset inside a %s; kill -9" % how, flush=True)
        data = os.path.join(tmp, "sched-" + how)
        cfg = small(data, mode="lockstep")
        cfg["schedule"] = [{"step": 10, "cmd": "reset"}]
        d = Run(cfg, tmp)
        if how == "step":
            rep = d.call(cmd="step", n=20)
        else:
            check(d.call(cmd="barrier_join")["ok"], "barrier_join")
            check(d.call(cmd="barrier_step", n=10)["ok"], "barrier_step to 10")
            rep = d.call(cmd="barrier_step", n=5,
                         commands=[{"cmd": "set", "name": "RA", "value": 30}])
        live = d.call(cmd="status", hash=True)
        check(rep["step"] == live["step"] == 0,
              "%s: the reset's reply says step %s, the world is at %s" %
              (how, rep.get("step"), live["step"]))
        d.kill()
        r, up = recovered_status(cfg, tmp)
        check(up is not None and (up["step"], up["state_hash"]) ==
              (live["step"], live["state_hash"]),
              "%s: killed after a scheduled reset: live %s, recovered %s: %s" %
              (how, live, up, r.text()[-600:]))
        r.stop()

def main():
    tmp = tempfile.mkdtemp(prefix="persist_test-")
    try:
        for part in PARTS:
            t0 = time.time()
            globals()["part_" + part](tmp)
            print("%s: %.1f s" % (part, time.time() - t0), flush=True)
    finally:
        for p in RUNNING:
            if p.poll() is None:
                p.kill()
                p.wait()
        if os.environ.get("KEEP"):
            print("kept", tmp)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    if failures:
        print("%d failures" % len(failures))
        sys.exit(1)
    print("all passed")


if __name__ == "__main__":
    main()
